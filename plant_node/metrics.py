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

# A sustained oscillation of the roll rate about its command (`sustained_oscillation`):
# at least this many swings of p - p_com across the band, each within this long of the last.
OSCILLATION_HALF_CYCLES = 6
OSCILLATION_GAP_S = 5.0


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


def sustained_oscillation(t_s, p, p_com, mask) -> dict | None:
    """The roll rate swinging about its command and not settling, or None.

    The criterion: the error e = p - p_com, within `mask`, moving from beyond -A to beyond
    +A or back is one swing (a half-cycle), A the larger of Table 5.6's 30 deg/s and the
    largest step of the command. Where e changes side at a step of the command, the step
    did it: no swing (a response to a command never is one), though the error kept
    swinging. At least OSCILLATION_HALF_CYCLES swings, each change of side within
    OSCILLATION_GAP_S of the one before, are a sustained oscillation: reported from its
    first swing to its last, with how many, the largest |e| between them and the median
    time from swing to swing (half its period). A response that overshoots its command by
    less than A, or swings across it a few times and settles, is none."""
    idx = np.flatnonzero(mask)
    if idx.size < 2:
        return None
    error = np.degrees(p[idx] - p_com[idx])
    command = p_com[idx]
    steps = np.abs(np.diff(command))
    band = max(REQUIREMENTS["p_max_dps_min"], float(np.degrees(steps.max())) if steps.size else 0.0)
    side = np.where(error > band, 1, np.where(error < -band, -1, 0))
    changed = np.zeros(idx.size, bool)
    changed[1:] = steps != 0
    flips, state = [], 0  # (index, a swing): every change of side, the command's own steps not swings
    for i in np.flatnonzero(side != 0):
        if side[i] != state:
            if state != 0:
                flips.append((i, not changed[i]))
            state = side[i]
    t = t_s[idx]
    best, run = [], []
    for k, (i, swing) in enumerate(flips):  # runs of flips each within the gap of the last
        if run and t[i] - t[flips[k - 1][0]] > OSCILLATION_GAP_S:
            run = []
        if swing:
            run.append(i)
            best = max(best, run, key=len)
    if len(best) < OSCILLATION_HALF_CYCLES:
        return None
    times = t[best]
    half_period = float(np.median(np.diff(times)))  # a swing straddling a command step is not counted
    largest = float(np.max(np.abs(error[best[0] : best[-1] + 1])))
    first, end = 0, len(best)
    return {
        "from_s": float(times[first]), "to_s": float(times[end - 1]), "half_cycles": end - first,
        "band_dps": band, "largest_error_dps": largest, "period_s": 2 * half_period,
        "criterion": f"at least {OSCILLATION_HALF_CYCLES} swings of p - p_com from beyond -{band:g} to beyond "
                     f"+{band:g} deg/s or back, each within {OSCILLATION_GAP_S:g} s of the last; a command step "
                     "is no swing",
        "why": f"a sustained oscillation of p about its command from {times[first]:.1f} s to {times[end - 1]:.1f} s: "
               f"{end - first} swings across +-{band:g} deg/s of it, the largest error {largest:.0f} deg/s, "
               f"a cycle every {2 * half_period:.1f} s",
    }  # fmt: skip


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
        "sustained_oscillation": sustained_oscillation(t, p, trace.p_com, mask),
    }
    metrics["meets"] = {
        "tau_r": metrics["tau_r_s"] is not None and metrics["tau_r_s"] <= REQUIREMENTS["tau_r_s_max"],
        "p_max": metrics["p_max_dps"] >= REQUIREMENTS["p_max_dps_min"],
        "beta": metrics["beta_max_deg"] <= REQUIREMENTS["beta_max_deg_max"],
    }
    return metrics
