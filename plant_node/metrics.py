"""Control-phase figures of thesis sec. 5.2 (Table 5.6 criteria, eqs 5.10-5.11).

tau_r: the thesis's Figure 5.15, which defines it, is missing from the text. We use the
time from a roll-rate command step until the true roll rate p has covered 63.2 % of the
commanded change (the time constant of a first-order response), measured on the first
step of the control phase; the other steps are reported too.
"""

from __future__ import annotations

import math

import numpy as np

TAU_FRACTION = 1.0 - math.exp(-1.0)  # 0.632

# Table 5.6.
REQUIREMENTS = {"tau_r_s_max": 1.0, "p_max_dps_min": 30.0, "beta_max_deg_max": 2.0}


def roll_step_times(t_s: np.ndarray, p_com: np.ndarray, mask: np.ndarray) -> list[int]:
    """Indices inside `mask` where the roll-rate command changes."""
    idx = np.flatnonzero(mask)
    if idx.size < 2:
        return []
    changes = np.flatnonzero(np.diff(p_com[idx]) != 0) + 1
    return [int(idx[c]) for c in changes]


def time_constant_s(t_s, p, p_com, step_index: int) -> float | None:
    """Time for p to cover 63.2 % of the command change at `step_index`; None if it never does."""
    before = p_com[step_index - 1]
    after = p_com[step_index]
    change = after - before
    start_value = p[step_index]
    progress = (p[step_index:] - start_value) / change
    reached = np.flatnonzero(progress >= TAU_FRACTION)
    # Only until the command changes again.
    next_change = np.flatnonzero(p_com[step_index:] != after)
    limit = next_change[0] if next_change.size else progress.size
    reached = reached[reached < limit]
    if reached.size == 0:
        return None
    return float(t_s[step_index + reached[0]] - t_s[step_index])


def control_metrics(trace, from_s: float | None = None) -> dict:
    """The Table 5.6 performance figures and the CE/CRE of one run's control phase; with
    `from_s`, of its part from then on (after the aircraft changed): tau_r is then the first
    roll-rate step after `from_s`."""
    mask = trace.phase == 2
    if from_s is not None:
        mask = mask & (trace.t_s >= from_s)
    if not mask.any():
        raise ValueError("the run has no control phase; metrics need t >= validation_end_s"
                         + ("" if from_s is None else f" and t >= {from_s:g} s"))  # fmt: skip
    t, dt = trace.t_s, trace.dt_s
    p = trace.x[:, 1]
    steps = roll_step_times(t, trace.p_com, mask)
    taus = [time_constant_s(t, p, trace.p_com, i) for i in steps]
    delta_deg = np.degrees(trace.delta[mask])
    rate_deg = np.degrees(trace.delta_rate[mask])
    ce = np.sum(np.abs(delta_deg), axis=0) * dt
    cre = np.sum(np.abs(rate_deg), axis=0) * dt
    metrics = {
        "tau_r_s": taus[0] if taus else None,
        "tau_r_definition": "time from the first roll-rate command step until true p covers 63.2 % of the change",
        "tau_r_steps_s": taus,
        "p_max_dps": float(np.degrees(np.max(np.abs(p[mask])))),
        "beta_max_deg": float(np.degrees(np.max(np.abs(trace.x[mask, 0])))),
        "ce_deg_s": {"da": float(ce[0]), "dr": float(ce[1])},
        "cre_deg": {"da": float(cre[0]), "dr": float(cre[1])},
    }
    metrics["meets"] = {
        "tau_r": metrics["tau_r_s"] is not None and metrics["tau_r_s"] <= REQUIREMENTS["tau_r_s_max"],
        "p_max": metrics["p_max_dps"] >= REQUIREMENTS["p_max_dps_min"],
        "beta": metrics["beta_max_deg"] <= REQUIREMENTS["beta_max_deg_max"],
    }
    return metrics
