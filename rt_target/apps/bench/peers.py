"""Peers of our pieces, measured in the same run as ours on the same inputs: what the
pieces would cost done another way, and whether they agree.

- DMDc fit: dmdc_node's `Dmdc`, PyDMD's `DMDc` (full rank) and numpy's least squares of
  X' on [X; U], on the same snapshots (a 4-state, 2-input system, 250 snapshots: the
  default scenario's 25 s of training at 10 Hz); the largest difference of A and B.
- Transport floor: a raw AF_UNIX datagram socket between two processes, the same message
  bytes at the same rate as the zenoh figure, the receiver blocking on recv.
- The MPC's QP: `qp_peers` in rt_target/apps/bench/qp_peers.py (the solvers on the MPC's
  own QPs).

Peers the runtime does not use (PyDMD, OSQP) are in the `bench` extra
(pip install 'rt-target[bench]'); a peer not installed is reported as such, not skipped
silently.
"""

from __future__ import annotations

import multiprocessing
import os
import socket
import struct
import time

import numpy as np

from dmdc_node.dmdc import Dmdc
from rt_target.apps.bench.dmdc import synthetic_snapshots
from rt_target.apps.bench.timing import call_stats_us, time_calls

NOT_INSTALLED = "not installed (pip install 'rt-target[bench]')"


def _pydmd_fit(X, U):
    from pydmd import DMDc

    model = DMDc(svd_rank=-1, svd_rank_omega=-1)
    model.fit(X, U)
    basis = model.basis
    return basis @ model.operator.as_numpy_array @ basis.conj().T, model.B


def _lstsq_fit(X, U):
    n = X.shape[0]
    omega = np.vstack([X[:, :-1], U])
    G = np.linalg.lstsq(omega.T, X[:, 1:].T, rcond=None)[0].T
    return G[:, :n], G[:, n:]


def _ours(X, U):
    fitted = Dmdc().fit(X, U)
    return fitted.A, fitted.B


def dmdc_peers(budget_s: float, n: int = 4, m: int = 250) -> dict:
    """Each fit's call time (us: median, p99, max) and its largest difference from ours."""
    X, U = synthetic_snapshots(n, m, seed=7)
    A, B = _ours(X, U)
    out = {"states": n, "snapshots": m}
    for name, fit in (("ours", _ours), ("pydmd", _pydmd_fit), ("numpy_lstsq", _lstsq_fit)):
        try:
            A_peer, B_peer = fit(X, U)
        except ImportError:
            out[name] = {"error": NOT_INSTALLED}
            continue
        out[name] = {**call_stats_us(time_calls(lambda: fit(X, U), budget_s, min_calls=5)),
                     "max_abs_diff": float(max(np.abs(A_peer - A).max(), np.abs(B_peer - B).max()))}  # fmt: skip
    return out


def _pin_fifo(cpu: int, priority: int) -> None:
    try:
        os.sched_setaffinity(0, {cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        pass  # unprivileged: the floor is then measured at normal priority, and says so


def _datagram_sender(sock: socket.socket, sizes: dict, count: int, period_ns: int) -> None:
    _pin_fifo(1, 80)  # as the transport benchmark's sender: the plant's CPU and priority
    next_ns = time.monotonic_ns() + 50_000_000
    for size, nbytes in sizes.items():
        pad = b"\0" * max(0, nbytes - 8)
        for _ in range(count):
            while time.monotonic_ns() < next_ns:
                time.sleep(max(0.0, (next_ns - time.monotonic_ns() - 100_000) / 1e9))
            sock.send(struct.pack("<q", time.monotonic_ns()) + pad)
            next_ns += period_ns
    sock.send(b"")


def unix_datagram_floor(sizes: dict[str, int], count: int = 2000, rate_hz: float = 1000.0) -> dict:
    """One-way latency (us) of an AF_UNIX datagram between two processes, per message size."""
    receiver, sender = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    child = multiprocessing.get_context("fork").Process(
        target=_datagram_sender, args=(sender, sizes, count, int(1e9 / rate_hz)), daemon=True)  # fmt: skip
    privileged = os.geteuid() == 0
    child.start()
    _pin_fifo(0, 70)  # the MPC's CPU and priority
    out = {}
    try:
        for size in sizes:
            delays = np.empty(count)
            for i in range(count):
                data = receiver.recv(65536)
                delays[i] = (time.monotonic_ns() - struct.unpack_from("<q", data)[0]) / 1e3
            out[size] = {"bytes": sizes[size], "p50": float(np.median(delays)), "p99": float(np.percentile(delays, 99)),
                         "max": float(delays.max())}  # fmt: skip
        receiver.recv(65536)
    finally:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            os.sched_setaffinity(0, range(os.cpu_count() or 1))
        except (OSError, AttributeError):
            pass
        child.join(5)
        receiver.close()
        sender.close()
    out["realtime"] = privileged
    return out
