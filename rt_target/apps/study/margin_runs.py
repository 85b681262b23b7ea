"""The aircraft's single-loop margins (Table 5.9): gain and delay at one actuator input.

The experiment: the case's closed loop from its state at the first MPC release of the
control phase (the study's shared checkpoint), the perturbation from the control phase's
first tick, the scenario's roll commands as flown in the study, then `TAIL_S` without
commands after the last one, whose response `margins.StabilityCriterion` judges. The
whole command sequence matters: a loop near its margin can ride out one roll and fall
into a sustained oscillation on a later one (flying only the first roll doublet gave
markedly larger margins during development).

- gain: a factor at one actuator input (`plant_node.task.ActuatorInputOffset`), raised
  in 2 dB steps up to 20 dB, the first unstable step bisected to 1/8 dB; lowered in
  steps of -6, -20, -40 dB, bisected to 2 dB (the lower edge is far from the criterion),
  where stable at -40 dB (a factor of 0.01) reads -inf, the way the thesis prints
  [-inf, 8.13];
- delay: a transport delay at one actuator input in 50 ms steps up to 1 s, bisected to
  1 ms (one plant tick).
Both controllers' commands pass through the same insertion point.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from plant_node.task import ActuatorInputOffset, PlantTask
from rt_target.apps.study.margins import Margin, StabilityCriterion, Verdict, first_loss_of_stability, gain_factor
from rt_target.sim.engine import Engine

TAIL_S = 10.0  # after the last roll command: 1 s for its transient, then 9 s judged
GAIN_UP_DB = tuple(float(x) for x in range(2, 21, 2))
GAIN_DOWN_DB = (-6.0, -20.0, -40.0)
GAIN_RESOLUTION_DB = 0.125
LOWER_GAIN_RESOLUTION_DB = 2.0
DELAY_STEPS_MS = tuple(range(50, 1001, 50))
DELAY_RESOLUTION_TICKS = 1
# Beyond these the aircraft has left the flight envelope the model describes: stop the run.
DEPARTED_BETA_RAD = math.radians(30.0)
DEPARTED_P_RAD_S = math.radians(400.0)
SURFACES = ("da", "dr")


def margin_scenario(scenario):
    """The scenario with its run ending TAIL_S after its last roll command; and that end."""
    rolls = scenario.rolls
    if not rolls:
        raise ValueError("the scenario has no roll command in its control phase: nothing excites the margins' runs")
    last_end = max(r.start_s + r.duration_s for r in rolls)
    return scenario.with_overrides(rolls=rolls, phases=replace(scenario.phases, end_s=last_end + TAIL_S)), last_end


def criterion_for(t_s, nominal_signals: dict, control_start_s: float, tail_start_s: float) -> StabilityCriterion:
    """Judged on the aircraft's p and beta, each scaled by the unperturbed run's largest
    excursion in the control phase: activity is relative to the manoeuvre. (The surfaces
    are left out: with noise their jitter grows with an inserted gain however stable the
    loop; the aircraft filters it.)"""
    mask = np.asarray(t_s) >= control_start_s
    scales = {name: float(np.max(np.abs(nominal_signals[name][mask]))) for name in ("p", "beta")}
    return StabilityCriterion(scales, tail_start_s + 1.0)  # 1 s for the last command's own transient


class MarginRuns:
    """Runs one case's perturbed loops from its checkpoint; `margins()` does the searches."""

    def __init__(self, scenario, controller: str, engine: Engine, checkpoint):
        """`engine`: the case's, whose tasks (the controller's and the identifier's, as they
        stand at `checkpoint`) every perturbed run reuses; the plant is built per run."""
        self.scenario, self.tail_start_s = margin_scenario(scenario)
        self.controller, self.engine = controller, engine
        self.checkpoint = checkpoint
        self.runs = 0
        t_s, signals, _ = self.signals(ActuatorInputOffset(from_tick=self.scenario.control_start_tick))
        self.criterion = criterion_for(t_s, signals, self.scenario.phases.validation_end_s, self.tail_start_s)
        self.nominal = self.criterion.verdict(t_s, signals)

    def signals(self, offset: ActuatorInputOffset):
        flown = self.engine.scenario
        # The loop is judged beyond the supervision's departure limits (a low gain may drift
        # past them and settle): the wider envelope of DEPARTED_* ends a run, or a non-finite state.
        envelope = replace(flown.supervision, departure_beta_deg=math.inf, departure_p_dps=math.inf)
        plant = PlantTask(flown.with_overrides(supervision=envelope), actuator_offset=offset,
                          controller="classic" if self.controller == "classic" else None)  # fmt: skip
        run = Engine(flown, {**self.engine.tasks, self.engine.clock_name: plant})
        watch = lambda r: (  # noqa: E731
            None if abs(r.state[0]) < DEPARTED_BETA_RAD and abs(r.state[1]) < DEPARTED_P_RAD_S else "departed"
        )
        segment = run.advance(self.checkpoint, self.scenario.total_ticks, watch=watch)
        if segment.stopped_early is None and plant.departure(segment.checkpoint.states[run.clock_name]) is not None:
            segment = replace(segment, stopped_early="departed")
        self.runs += 1
        trace = plant.trace(segment.records)
        return trace.t_s, {"beta": np.degrees(trace.x[:, 0]), "p": np.degrees(trace.x[:, 1])}, segment

    def run(self, offset: ActuatorInputOffset) -> Verdict:
        t_s, signals, segment = self.signals(offset)
        if segment.stopped_early:
            return Verdict(True, f"{segment.stopped_early} at {t_s[-1]:.2f} s (|beta| > 30 deg or |p| > 400 deg/s)",
                           math.inf, -math.inf)  # fmt: skip
        return self.criterion.verdict(t_s, signals, self.nominal)

    def offset(self, surface: int, gain: float = 1.0, delay_ticks: int = 0) -> ActuatorInputOffset:
        gains, delays = [1.0, 1.0], [0, 0]
        gains[surface], delays[surface] = gain, delay_ticks
        return ActuatorInputOffset(tuple(gains), tuple(delays), self.scenario.control_start_tick)

    def margins(self) -> dict:
        """Upper and lower gain margin (dB) and delay margin (s) per surface."""
        if self.nominal.unstable:
            return {"error": f"the unperturbed loop does not settle ({self.nominal.reason}): no margin is defined"}
        tick_s = self.scenario.tick_s
        out = {"nominal_activity": self.nominal.activity, "surfaces": {}}
        for i, name in enumerate(SURFACES):
            gain_run = lambda db: self.run(self.offset(i, gain=gain_factor(db)))  # noqa: E731
            up = first_loss_of_stability(gain_run, GAIN_UP_DB, GAIN_RESOLUTION_DB)
            down = first_loss_of_stability(gain_run, GAIN_DOWN_DB, max(LOWER_GAIN_RESOLUTION_DB, GAIN_RESOLUTION_DB))
            delay_steps = tuple(round(ms / (1000 * tick_s)) for ms in DELAY_STEPS_MS)
            delay = first_loss_of_stability(lambda d: self.run(self.offset(i, delay_ticks=int(d))), delay_steps,
                                            DELAY_RESOLUTION_TICKS, integer=True)  # fmt: skip
            out["surfaces"][name] = {
                "gm_upper_db": _edge(up),
                "gm_lower_db": None if down.beyond_limit else _edge(down),
                "gm_lower_note": f"stable down to {GAIN_DOWN_DB[-1]:g} dB (factor {gain_factor(GAIN_DOWN_DB[-1]):g}): -inf"
                if down.beyond_limit else None,
                "dm_s": None if delay.beyond_limit else delay.stable * tick_s,
                "dm_note": f"stable up to {DELAY_STEPS_MS[-1]} ms" if delay.beyond_limit else None,
                "first_unstable": {"gain_up_db": up.unstable, "gain_down_db": down.unstable,
                                   "delay_s": None if delay.unstable is None else delay.unstable * tick_s},
                "why_unstable": {"gain_up": _reason(up), "gain_down": _reason(down), "delay": _reason(delay)},
                "runs": up.runs + down.runs + delay.runs,
            }  # fmt: skip
        out["runs"] = self.runs
        return out


def _edge(m: Margin) -> float | None:
    return None if m.beyond_limit else float(m.stable)


def _reason(m: Margin) -> str | None:
    for value, verdict in m.verdicts:
        if value == m.unstable:
            return verdict.reason
    return None


def meets_margins(result: dict, gm_db: float = 6.0, dm_s: float = 0.1) -> dict:
    """Table 5.6 per surface: GM >= 6 dB both ways (an edge beyond the search counts as met)
    and DM >= 0.1 s."""
    meets = {}
    for name, m in result.get("surfaces", {}).items():
        up = m["gm_upper_db"] is None or m["gm_upper_db"] >= gm_db
        down = m["gm_lower_db"] is None or m["gm_lower_db"] <= -gm_db
        meets[name] = {"gm": bool(up and down), "dm": m["dm_s"] is None or m["dm_s"] >= dm_s}
    return meets
