"""The environment of a process the runtime starts (a node, a re-run node, a benchmark's child)."""

from __future__ import annotations

import os
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]  # where rt_target and the task packages are


def child_env(**extra: str) -> dict[str, str]:
    """This process's environment, with the repository on PYTHONPATH (the child imports the
    same code, installed or not) and one BLAS thread: the matrices are small, and idle BLAS
    worker threads spin."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPOSITORY) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    env.update(extra)
    return env
