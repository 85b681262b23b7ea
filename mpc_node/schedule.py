"""How the 0.1 s model and the 100 Hz task fit together: re-plan every task period.

Every 10 ms the task solves the full MPC problem with the 0.1 s model and horizon,
from the latest measurement, and applies only the first move; 10 ms later it re-plans.
The first move is what the actuators must do before the next re-plan, so its bound is
rate_limit * task_period (10 ms); the later moves of the plan are 0.1 s apart and
bounded by rate_limit * Ts. Hence the commands that reach the plant at 100 Hz satisfy
|u_j - u_(j-1)| <= rate_limit * 0.01 s exactly, in real time, and the plan's tail
still has the actuators' full authority over each 0.1 s model step.
With a task period equal to Ts this is the textbook 10 Hz MPC. docs/mpc.md compares
the alternatives (a 10 Hz MPC with ramped commands, a ramped first move).
"""

from __future__ import annotations

import numpy as np


def move_limits(rate_limits_rad_s, task_period_s: float, ts_s: float, control_horizon: int) -> np.ndarray:
    """(M, nu) bounds on |du_(k+j)|: row 0 rate * task_period, rows 1.. rate * Ts."""
    rate = np.asarray(rate_limits_rad_s, dtype=float)
    if not (task_period_s > 0 and ts_s > 0):
        raise ValueError(f"task_period_s = {task_period_s}, ts_s = {ts_s}: both must be > 0")
    if np.any(rate <= 0):
        raise ValueError(f"rate_limits_rad_s = {rate.tolist()}: every rate limit must be > 0")
    limits = np.tile(rate * ts_s, (control_horizon, 1))
    limits[0] = rate * task_period_s
    return limits
