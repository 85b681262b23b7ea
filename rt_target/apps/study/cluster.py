"""The study's work units on an existing Dask cluster (`rt-target study --cluster ADDRESS`).

A study of hundreds of seeds, or a sweep, outgrows one machine's cores. The units are the
process pool's (rt_target/apps/study/runner.py: `run_unit`), each a pure function of its
arguments, so a cluster returns the same results bit for bit; only where they run changes.
Dask's client hands out a concurrent.futures executor, the interface the pool already has
(tools/cluster_bench.py measures Dask against Ray and the pool: the choice is in
docs/study.md).

Every worker must run the same code as this process: the workers are asked for the
fingerprint of their rt_target, plant_node, mpc_node and dmdc_node sources first, and a
cluster with another version is refused in one line.
"""

from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

from rt_target.core.errors import UsageError

PACKAGES = ("rt_target", "plant_node", "mpc_node", "dmdc_node")
CONNECT_TIMEOUT_S = 20


def code_fingerprint() -> str:
    """A hash of the Python sources of the packages a work unit runs."""
    import importlib

    digest = hashlib.sha256()
    for name in PACKAGES:
        root = Path(importlib.import_module(name).__file__).parent
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@contextlib.contextmanager
def cluster_executor(address: str):
    """A concurrent.futures executor on the Dask scheduler at `address` (tcp://HOST:PORT),
    and the number of worker threads it has."""
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--cluster needs Dask's distributed package: pip install 'rt-target[cluster]'") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--cluster {address}: no Dask scheduler answered ({exc}); start one with `dask scheduler` "
                         "and workers with `dask worker ADDRESS`") from None  # fmt: skip
    try:
        mine = code_fingerprint()
        theirs = client.run(code_fingerprint)
        if not theirs:
            raise UsageError(f"--cluster {address}: the scheduler has no workers")
        other = sorted(w for w, f in theirs.items() if f != mine)
        if other:
            raise UsageError(f"--cluster {address}: worker {other[0]} runs other code than this rt-target "
                             f"({theirs[other[0]]} against {mine}); install the same version on every worker")  # fmt: skip
        threads = sum(client.nthreads().values())
        with client.get_executor(pure=False) as executor:
            yield executor, threads
    finally:
        client.close()


TIMING_KEYS = ("wall_s", "realtime_ratio")  # how long a unit took: the one thing a cluster changes


def without_timing(obj):
    """A study's results with every wall-clock figure left out (keys ending in TIMING_KEYS),
    for comparing where they ran: the rest is equal bit for bit."""
    if isinstance(obj, dict):
        return {k: without_timing(v) for k, v in obj.items() if not str(k).endswith(TIMING_KEYS)}
    if isinstance(obj, (list, tuple)):
        return type(obj)(without_timing(v) for v in obj)
    return obj
