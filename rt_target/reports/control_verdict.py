"""Whether a run's control phase was flown as the scenario asked: `control.ok` and why not.

The same verdict for a lockstep simulation and a real-time run, from the same facts: the
clock task's report (the plant's supervision, plant_node/supervision.py: missing and
rejected commands, reversions, hand-backs, a departure) and the controller's report
(control steps without a model).
Not ok when the flight departed, when the MPC had no model for part of the control phase,
when the plant reverted, when more than `tolerated_missing_pct` of the control phase's
MPC commands were missing or rejected, or when the clock task's control-phase metrics
report a sustained oscillation (`"sustained_oscillation"`, with its own `why`: for the
plant, the roll rate swinging about its command, plant_node/metrics.py), which a flight
can keep up under its departure limits. `ok` is None when the run ended before its control
phase. A run whose control phase is not ok exits with CONTROL_NOT_OK.
"""

from __future__ import annotations

CONTROL_NOT_OK = 3  # the exit status of `rt-target run`, `sim` and `soak` (README)


def control_verdict(scenario, controller: str, ticks_run: int, clock_report: dict, controller_report: dict | None,
                    identification: dict | None = None, metrics: dict | None = None) -> dict:  # fmt: skip
    """The `control` object of summary.json and of `rt-target sim --json`.

    `clock_report`: the clock task's report (its "supervision" and "departure"); the
    controller's report says how many of its steps had no model; `metrics`: the clock
    task's figures of the control phase (its "sustained_oscillation", if it reports one)."""
    supervision = clock_report.get("supervision") or {"missing": 0, "rejected": 0, "reversions": [], "reengagements": []}
    departure = clock_report.get("departure")
    departure = None if departure is None else tuple(departure)
    dt_s = scenario.tick_s
    sup = supervision
    control_start = scenario.control_start_tick
    period = scenario.period_ticks(controller) if controller != "classic" else 1
    commands_due = max(0, -(-(ticks_run - control_start) // period)) if controller != "classic" else 0
    why = []
    if departure is not None:
        tick, reason = departure
        why.append(f"the aircraft departed at {tick * dt_s:.3f} s (tick {tick}): {reason}")
    if ticks_run <= control_start:
        return {"ok": None if departure is None else False, "why": why or ["the run ended before the control phase"],
                "departure": _departure(departure, dt_s)}  # fmt: skip
    if controller != "classic":
        without = (controller_report or {}).get("steps_without_model", 0)
        if without:
            refused = (identification or {}).get("error")
            why.append(f"no model for {without} steps of {controller} in the control phase"
                       + (f" ({refused})" if refused else ""))  # fmt: skip
        for tick, reason in sup["reversions"]:
            mode = "the classical law" if scenario.supervision.reversion == "classic" else "the last good command"
            why.append(f"the {scenario.graph.clock.name} reverted to {mode} at {tick * dt_s:.3f} s (tick {tick}): {reason}")
        bad = sup["missing"] + sup["rejected"]
        tolerated = scenario.supervision.tolerated_missing_pct / 100.0 * commands_due
        if bad and bad > tolerated:
            why.append(f"{sup['missing']} commands of {controller} missing and {sup['rejected']} rejected of {commands_due} "
                       f"(more than the tolerated {scenario.supervision.tolerated_missing_pct:g} %)")  # fmt: skip
    oscillation = (metrics or {}).get("sustained_oscillation")
    if oscillation:
        why.append(oscillation["why"])
    return {
        "ok": not why,
        "why": why,
        "flown_by": f"the {scenario.graph.clock.name}'s classical law" if controller == "classic" else controller,
        "commands_due": commands_due,
        "missing_commands": sup["missing"],
        "rejected_commands": sup["rejected"],
        "reversions": [{"tick": t, "t_s": t * dt_s, "why": r} for t, r in sup["reversions"]],
        "reengagements": [{"tick": t, "t_s": t * dt_s} for t in sup["reengagements"]],
        "departure": _departure(departure, dt_s),
        "sustained_oscillation": oscillation or None,
    }


def _departure(departure, dt_s: float) -> dict | None:
    if departure is None:
        return None
    tick, why = departure
    return {"tick": tick, "t_s": tick * dt_s, "why": why}


def verdict_line(control: dict) -> str:
    """One line for a run's or simulation's table."""
    if control.get("ok") is None:
        return "control phase: not flown (" + "; ".join(control["why"]) + ")"
    if control["ok"]:
        extra = ""
        if control.get("missing_commands") or control.get("rejected_commands"):
            extra = (f" ({control['missing_commands']} commands missing, {control['rejected_commands']} rejected, "
                     "each held one period of its controller)")  # fmt: skip
        return f"control phase: OK, flown by {control.get('flown_by', 'its controller')} throughout" + extra
    return "control phase: NOT OK: " + "; ".join(control["why"])
