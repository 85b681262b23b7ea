"""The study of a scenario whose aircraft changes in flight ([change]): each controller's
Table 5.6 figures after the change, and the adaptive model beside the aircraft's own
linearisation before and after it.

The batch MPC ("robust": IV DMDc + Kalman, the model discovered at the end of training)
flies the changed aircraft on the old model; the adaptive one ("adaptive") re-estimates it
online and republishes it every second; the classical law has fixed gains. The reference
the adaptive model is held against is the project's own linearisation of the changed
aircraft at trim (plant_node/linearize.py); the DMDc never sees it.
"""

from __future__ import annotations

import numpy as np

from plant_node.aircraft import AircraftParams
from plant_node.linearize import trim_linearization
from rt_target.apps.study import figures as fig_tools
from rt_target.apps.study import tables
from rt_target.apps.study.cases import case_key
from rt_target.core.linear_model import LinearModel
from rt_target.core.modes import label_modes
from plant_node.metrics import REQUIREMENTS

COLUMNS = (("classic", None), ("mpc", "robust"), ("mpc", "adaptive"))
# The Table 5.6 rows after the change: (label, metrics key, requirement, whether a value meets it).
CRITERIA = (
    ("τ_r, first roll after it [s]", "tau_r_s", "<= 1", lambda v: v <= REQUIREMENTS["tau_r_s_max"]),
    ("τ_r, the last roll-rate step [s]", "tau_r_last_s", "<= 1", lambda v: v <= REQUIREMENTS["tau_r_s_max"]),
    ("\\|p\\|max [°/s]", "p_max_dps", ">= 30", lambda v: v >= REQUIREMENTS["p_max_dps_min"]),
    ("\\|β\\|max [°]", "beta_max_deg", "<= 2", lambda v: v <= REQUIREMENTS["beta_max_deg_max"]),
)
# What the figure and the tracking table follow: (label, unit, value of a continuous model).
QUANTITIES = (
    ("roll mode λ", "1/s", lambda a, b: label_modes(np.linalg.eigvals(a))["roll"].real),
    ("Dutch roll Re λ", "1/s", lambda a, b: label_modes(np.linalg.eigvals(a))["dutch_roll"].real),
    ("Dutch roll Im λ", "rad/s", lambda a, b: abs(label_modes(np.linalg.eigvals(a))["dutch_roll"].imag)),
    ("roll power ∂ṗ/∂δa", "1/s²", lambda a, b: b[1, 0]),
)


def change_in(raw: dict) -> dict | None:
    """The [change] the study's cases flew (every case flies the same), or None."""
    for seed in raw["seeds"]:
        for case in seed["cases"].values():
            change = case["data"].get("change")
            if change:
                return change
    return None


def linearisations(change: dict) -> tuple[LinearModel, LinearModel]:
    """The aircraft's continuous linearisation at trim before and after the change."""
    before = AircraftParams()
    after = before.changed(change.get("airspeed_m_s"), change.get("aileron_effectiveness", 1.0))
    return trim_linearization(before), trim_linearization(after)


def _values(model: LinearModel) -> list[float]:
    return [float(f(model.A, model.B)) for _, _, f in QUANTITIES]


def _history(adaptive: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """(publication times [s], each model's QUANTITIES) of one run's adaptive models."""
    history = (adaptive or {}).get("history") or []
    if not history or "A_d" not in history[0]:
        return None
    dt_s = adaptive["dt_s"]
    t = np.array([h["tick"] for h in history], dtype=float) * adaptive["tick_s"]
    values = [_values(LinearModel(np.array(h["A_d"]), np.array(h["B_d"]), dt_s).to_continuous()) for h in history]
    return t, np.array(values)


def _identifications(raw: dict, noise: str, method_key: str):
    """Each seed's identification report of the MPC case of `method_key`."""
    key = case_key(noise, "mpc", method_key)
    for s in raw["seeds"]:
        if s["noise"] == noise and key in s["cases"]:
            yield s["cases"][key]["data"].get("identification") or {}


def _runs(raw: dict, noise: str):
    """Each seed's adaptive history (`_history`), None where it has none."""
    for ident in _identifications(raw, noise, "adaptive"):
        yield _history(ident.get("adaptive"))


def tracking_figure(raw: dict, noises):
    """The adaptive model's eigenvalues and roll power over the flight, each noise case a
    column, with the linearisation before and after the change as lines."""
    change = change_in(raw)
    if change is None:
        return None
    before, after = (_values(m) for m in linearisations(change))
    fig, axes = fig_tools._figure((4.0 * len(noises), 9.0), len(QUANTITIES), len(noises), sharex=True, squeeze=False)
    drawn = False
    for col, noise in enumerate(noises):
        runs = [h for h in _runs(raw, noise) if h is not None]
        if not runs:
            continue
        drawn = True
        length = min(len(t) for t, _ in runs)
        t = runs[0][0][:length]
        stack = np.array([v[:length] for _, v in runs])
        for row, (label, unit, _) in enumerate(QUANTITIES):
            ax = axes[row][col]
            fig_tools._band(ax, t, stack[:, :, row], fig_tools.COLORS["adaptive"], "adaptive model (mean over seeds)")
            ax.axhline(before[row], color="0.5", ls="--", lw=1.0, label="linearisation before the change")
            ax.axhline(after[row], color="k", ls="--", lw=1.0, label="linearisation after the change")
            ax.axvline(change["at_s"], color="tab:red", ls=":", lw=1.0, label=f"the change ({change['at_s']:g} s)")
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(f"{label} [{unit}]")
            if row == 0:
                ax.set_title(f"{noise} data")
            if row == len(QUANTITIES) - 1:
                ax.set_xlabel("t [s] at which the model was published")
    if not drawn:
        return None
    n_seeds = max(fig_tools._seeds(raw, n) for n in noises)
    fig_tools._legend(fig, [a for row in axes for a in row], fig_tools._band_note(n_seeds), where="outside lower center", ncol=3)
    return fig


def _tracking_rows(raw: dict, noises, change: dict) -> list[str]:
    """The last adaptive model and the batch model, each against the linearisation after the change."""
    before, after = (np.array(_values(m)) for m in linearisations(change))
    head = ["noise", "model"] + [f"{label} [{unit}]" for label, unit, _ in QUANTITIES]
    lines = [tables._row(head), tables._row(["---"] * len(head))]
    lines.append(tables._row(["", "linearisation before the change"] + [f"{v:.3f}" for v in before]))
    lines.append(tables._row(["", "linearisation after the change"] + [f"{v:.3f}" for v in after]))
    for noise in noises:
        last = [h[1][-1] for h in _runs(raw, noise) if h is not None]
        batch = [_values(LinearModel(np.array(i["A_d"]), np.array(i["B_d"]), i["dt_s"]).to_continuous())
                 for i in _identifications(raw, noise, "robust") if i.get("A_d")]  # fmt: skip
        for label, rows in (("batch (discovered at the end of training)", batch), ("adaptive, the last one", last)):
            if not rows:
                continue
            mean = np.mean(rows, axis=0)
            cells = [f"{m:.3f} ({(m - a) / abs(a) * 100:+.0f} %)" for m, a in zip(mean, after)]
            lines.append(tables._row([noise, f"{label}, {len(rows)} seed(s)"] + cells))
    return lines


def section(raw: dict, cases: dict, noises) -> list[str]:
    """The report's section on the changing aircraft; [] when the study's scenario has no [change]."""
    change = change_in(raw)
    if change is None:
        return []
    lines = [f"## The aircraft changes: {change['describe']}", "",
             "Each controller's Table 5.6 figures over the control phase after the change: τ_r of the first "
             "roll-rate step after it and of the flight's last one. The batch MPC (IV DMDc + Kalman) keeps the model discovered at the end of training; the "
             "adaptive MPC takes a re-estimated one every second; the classical law keeps its gains.", ""]  # fmt: skip
    path = ("change", "metrics_after")
    for noise in noises:
        entries = [cases.get(case_key(noise, c, m)) for c, m in COLUMNS]
        if not any(entries):
            continue
        head = ["after the change", "requirement"] + [fig_tools._label(c, m) for c, m in COLUMNS]
        lines += [f"### {noise}", "", tables._row(head), tables._row(["---"] * len(head))]
        for label, key, requirement, ok in CRITERIA:
            lines.append(tables._row([label, requirement] + [tables._criterion(e, (*path, key), requirement, ok)
                                                             for e in entries]))  # fmt: skip
        for surface in ("da", "dr"):
            lines.append(tables._row([f"CRE {surface} [°]", ""] + [
                tables.cell(((e or {}).get("change", {}).get("metrics_after") or {}).get("cre_deg", {}).get(surface), ".0f")
                if e else "-" for e in entries]))  # fmt: skip
        lines.append("")
    lines += ["### The adaptive model beside the aircraft", "",
              "Continuous eigenvalues and roll-control power of the models, each against the project's own "
              "linearisation of the changed aircraft at trim (in brackets: the difference from it).", ""]
    lines += _tracking_rows(raw, noises, change) + [""]
    return lines

