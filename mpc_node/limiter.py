"""The last guard on a command: amplitude and per-period rate limits, applied exactly.

The QP's bounds already keep the combined command (MPC + integral) inside the limits
up to solver tolerance; this limiter makes them exact. It only ever moves a command
towards the allowed window, never away, so it can reduce a violation but not create
one. The window is taken around the previous command as the plant applies it, i.e.
saturated at the amplitude limit (plant_node/plant.py saturates every command), which
keeps the window non-empty even after an open-loop command beyond the limits.
"""

from __future__ import annotations

import numpy as np

# A correction larger than this counts as the limiter acting; smaller ones are the
# interior-point solver's own tolerance (Clarabel's bounds hold to about 1e-8 relative).
ACT_TOLERANCE_RAD = 1e-9


def limit_command(command, previous, amplitude_limit, step_limit) -> tuple[np.ndarray, bool]:
    """(limited command, acted): |u| <= amplitude_limit and |u - sat(previous)| <= step_limit."""
    command = np.asarray(command, dtype=float)
    amplitude_limit = np.asarray(amplitude_limit, dtype=float)
    step_limit = np.asarray(step_limit, dtype=float)
    if np.any(amplitude_limit <= 0) or np.any(step_limit <= 0):
        raise ValueError(
            f"amplitude_limit = {amplitude_limit.tolist()}, step_limit = {step_limit.tolist()}: all must be > 0"
        )
    applied = np.clip(np.asarray(previous, dtype=float), -amplitude_limit, amplitude_limit)
    lo = np.maximum(-amplitude_limit, applied - step_limit)
    hi = np.minimum(amplitude_limit, applied + step_limit)
    limited = np.clip(command, lo, hi)
    acted = bool(np.any(np.abs(limited - command) > ACT_TOLERANCE_RAD))
    return limited, acted


def limit_values(command, previous, amplitude_limit, step_limit) -> tuple[list[float], bool]:
    """`limit_command` on lists of finite floats whose limits are known > 0: the controller's
    own path. Per element it does what numpy's clip, maximum and minimum do (the same IEEE
    results, tests/test_mpc_limiter.py) without numpy's per-call cost, which on two elements
    is most of the work. Unlike numpy's, these pass no NaN on: keep them to finite inputs."""
    limited, acted = [], False
    for u, prev, a, s in zip(command, previous, amplitude_limit, step_limit):
        applied = _clip(prev, -a, a)
        lo = _larger(-a, applied - s)
        hi = _smaller(a, applied + s)
        v = _clip(u, lo, hi)
        acted = acted or abs(v - u) > ACT_TOLERANCE_RAD
        limited.append(v)
    return limited, acted


def _larger(a: float, b: float) -> float:
    return a if a >= b else b  # np.maximum


def _smaller(a: float, b: float) -> float:
    return a if a <= b else b  # np.minimum


def _clip(x: float, lo: float, hi: float) -> float:
    x = x if x > lo else lo  # np.clip: min(max(x, lo), hi)
    return x if x < hi else hi
