"""One noise seed of the study: the open-loop 0-50 s once, then every controller and method.

The plant's open-loop phase does not depend on the controller, so it is simulated once
(`prefix`); each method's DMDc and MPC replay it and only the control phase is simulated
per case (the engine's segments and checkpoints, rt_target/sim/engine.py; equal to a
whole lockstep run bit for bit). Each case gives the document `rt-target sim --json`
prints, plus downsampled series for the figures.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from dmdc_node.identify import free_run
from plant_node.task import plant_params_for
from rt_target.apps.study.cases import METHOD_KEYS, case_key, scenario_for
from rt_target.reports.tables import sim_json
from rt_target.sim.engine import Engine

if TYPE_CHECKING:
    from dmdc_node.task import DmdcTask

SERIES_EVERY_TICKS = 10  # figures sample the 1 kHz trace every 10 ms


@dataclass
class Prefix:
    """The open-loop plant ticks before the first MPC release that acts (shared by all cases)."""

    records: list
    plant_state: object  # the plant task's state at `start_tick`
    start_tick: int
    wall_s: float


def start_tick_of(scenario) -> int:
    """The first controller release whose command acts in the control phase (49 990 by default)."""
    controller = scenario.graph.controller() if scenario.controller != "classic" else None
    period = scenario.period_ticks(controller) if controller else 10
    return scenario.control_start_tick - period


def prefix(scenario) -> Prefix:
    started = time.perf_counter()
    engine = Engine(scenario.with_run_options(controller="classic"))
    segment = engine.advance(engine.start(), start_tick_of(scenario))
    return Prefix(segment.records, segment.checkpoint.states[engine.clock_name], start_tick_of(scenario),
                  time.perf_counter() - started)  # fmt: skip


def case_tasks(scenario, controller: str, plant_task=None) -> Engine:
    """The engine of one case: the classical law alone, or the scenario's controller and identifier."""
    flown = scenario.with_run_options(controller="classic") if controller == "classic" else scenario
    tasks = {} if plant_task is None else {flown.graph.clock.name: plant_task}
    return Engine(flown, tasks)


def resume_point(engine: Engine, pre: Prefix):
    """The checkpoint at the prefix's end for this engine's tasks (they replay the prefix)."""
    clock = engine.clock_name
    if len(engine.tasks) == 1:
        return replace(engine.start(), tick=pre.start_tick, states={clock: pre.plant_state})
    replayed = engine.advance(engine.start(), pre.start_tick, replay=pre.records)
    return replayed.checkpoint.with_states(**{clock: pre.plant_state})


def series(trace, from_tick: int) -> dict:
    """Downsampled control-phase signals for the figures (deg, deg/s), float32."""
    idx = np.flatnonzero(trace.tick >= from_tick)[::SERIES_EVERY_TICKS]
    deg = lambda a: np.degrees(a[idx]).astype(np.float32)  # noqa: E731
    return {
        "t_s": trace.t_s[idx].astype(np.float32),
        "beta": deg(trace.x[:, 0]), "p": deg(trace.x[:, 1]), "r": deg(trace.x[:, 2]), "phi": deg(trace.x[:, 3]),
        "da": deg(trace.delta[:, 0]), "dr": deg(trace.delta[:, 1]),
        "da_rate": deg(trace.delta_rate[:, 0]), "dr_rate": deg(trace.delta_rate[:, 1]),
        "da_cmd": deg(trace.command[:, 0]), "dr_cmd": deg(trace.command[:, 1]),
        "p_com": deg(trace.p_com), "beta_com": deg(trace.beta_com),
    }  # fmt: skip


def fit_series(task: DmdcTask, state) -> dict | None:
    """Conditioned samples and the discovered model's free run over training and validation."""
    ident = state.identification
    if ident is None:
        return None
    rows = np.array(state.snapshots)
    out = {}
    for name, lo, hi in (("training", 0, state.training_count), ("validation", state.training_count, task.validation_rows)):
        window = rows[lo:hi]
        if len(window) < 2:
            continue
        with np.errstate(over="ignore", invalid="ignore"):  # a wild model's free run may overflow
            predicted = np.degrees(free_run(ident.model, window))
        out[name] = {
            "t_s": (np.arange(lo + 1, hi) * task.dt_s).astype(np.float32),
            "measured": np.degrees(window[1:, :4]).astype(np.float32),
            "predicted": _float32(predicted),
        }
    return out


def _float32(values: np.ndarray) -> np.ndarray:
    """float32 for the figures, with what it cannot hold (or is not finite) as NaN."""
    values = np.array(values, dtype=float)
    values[~np.isfinite(values) | (np.abs(values) > 1e30)] = np.nan
    return values.astype(np.float32)


def run_case(base, noise: str, seed: int, controller: str, method_key: str | None, pre: Prefix) -> dict:
    """One case from the shared prefix: {"data": sim --json document, "series", "fit"}."""
    scenario = scenario_for(base, noise, seed, method_key if controller != "classic" else None)
    started = time.perf_counter()
    engine = case_tasks(scenario, controller)
    cp = resume_point(engine, pre)
    segment = engine.advance(cp, scenario.total_ticks)
    result = engine.result(segment.checkpoint, segment.records, pre.wall_s + time.perf_counter() - started)
    trace = result.trace
    data = sim_json(result)
    del data["tasks"]  # its reports are the controller's (below) and the identification, each seed over again
    data["sim_s"] = scenario.total_ticks * scenario.tick_s
    data["realtime_ratio"] = data["sim_s"] / data["wall_s"]
    data["method"] = method_key if controller != "classic" else None
    identifier = _identifier(engine)
    if controller != "classic":
        name = result.controller
        data.setdefault(name, {"steps": 0, "fallbacks": 0, "fallback_statuses": []})  # no model, no command
        data[name]["report"] = result.controller_report
        data[name]["model_updates"] = len(result.model_updates)
    return {
        "data": data,
        "series": series(trace, scenario.control_start_tick),
        "fit": fit_series(engine.tasks[identifier], segment.checkpoint.states[identifier]) if identifier else None,
    }


def _identifier(engine: Engine) -> str | None:
    """The task that writes the models, if the case has one."""
    return next((name for name, task in engine.tasks.items() if "model" in task.outputs.values()), None)


def flight_facts(scenario) -> dict:
    """What the figures frame the series with: the phase ends [s] and each surface's
    deflection [deg] and rate [deg/s] limits, as the plant of `scenario` has them."""
    plant = plant_params_for(scenario)
    limits = {a.name: {"deflection_deg": math.degrees(a.position_limit_rad), "rate_dps": math.degrees(a.rate_limit_rad_s)}
              for a in (plant.aileron, plant.rudder)}  # fmt: skip
    ph = scenario.phases
    return {"phases_s": {"training_end": ph.training_end_s, "validation_end": ph.validation_end_s, "end": ph.end_s},
            "surface_limits": limits}  # fmt: skip


def run_seed(base, noise: str, seed: int, methods=METHOD_KEYS, with_prefix_series: bool = False,
             sampling: tuple | None = None) -> dict:  # fmt: skip
    """Every case of one (noise, seed): the classic law and the MPC with each method; with
    `sampling` = (methods, intervals_s, fly_mpc), the sampling-interval section's runs
    (rt_target/apps/study/sampling.py) on the same prefix."""
    scenario = base.with_run_options(noise_case=noise, seed=seed)
    pre = prefix(scenario)
    cases = {case_key(noise, "classic", None): run_case(base, noise, seed, "classic", None, pre)}
    controller = scenario.controller
    for key in methods:
        cases[case_key(noise, controller, key)] = run_case(base, noise, seed, controller, key, pre)
    out = {"noise": noise, "seed": seed, "prefix_wall_s": pre.wall_s, "cases": cases, **flight_facts(scenario)}
    clock = Engine(scenario.with_run_options(controller="classic")).clock if with_prefix_series or sampling else None
    if sampling:
        from rt_target.apps.study.sampling import run_sampling

        started = time.perf_counter()
        out["sampling"] = run_sampling(base, noise, seed, pre, clock, *sampling)
        out["sampling_wall_s"] = time.perf_counter() - started
    if with_prefix_series:
        trace = clock.trace(pre.records)
        out["prefix_series"] = {**series(trace, 0), "measured": np.degrees(trace.measurement[::SERIES_EVERY_TICKS, :4]).astype(np.float32)}
    return out
