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
