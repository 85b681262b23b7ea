"""One noise seed of the study: the open-loop 0-50 s once, then every controller and method.

The plant's open-loop phase does not depend on the controller, so it is simulated once
(`prefix`); each method's DMDc and MPC replay it and only the control phase is simulated
per case (`segments.py`; equal to a whole lockstep run bit for bit). Each case gives the
document `rt-target sim --json` prints, plus downsampled series for the figures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dmdc_node.identify import free_run
from dmdc_node.task import DmdcTask
from mpc_node.task import MpcTask
from plant_node.task import PlantTask
from rt_target.sim.lockstep import SimResult
from rt_target.reports.tables import sim_json
from rt_target.apps.study.cases import METHOD_KEYS, case_key, scenario_for
from rt_target.sim.segments import SegmentedLockstep, build_trace, with_plant_state

SERIES_EVERY_TICKS = 10  # figures sample the 1 kHz trace every 10 ms


@dataclass
class Prefix:
    """The open-loop plant ticks before the first MPC release that acts (shared by all cases)."""

    records: list
    plant_state: object  # PlantTaskState at `start_tick`
    start_tick: int
    wall_s: float


def start_tick_of(scenario) -> int:
    """The first MPC release whose command acts in the control phase (49 990 by default)."""
    return scenario.control_start_tick - scenario.mpc_period_ticks


def prefix(scenario) -> Prefix:
    started = time.perf_counter()
    run = SegmentedLockstep(scenario, PlantTask(scenario, "classic"))
    segment = run.advance(run.start(), start_tick_of(scenario))
    return Prefix(segment.records, segment.checkpoint.plant, start_tick_of(scenario), time.perf_counter() - started)


def case_tasks(scenario, controller: str, plant_task=None) -> SegmentedLockstep:
    plant = plant_task or PlantTask(scenario, controller)
    if controller == "classic":
        return SegmentedLockstep(scenario, plant)
    return SegmentedLockstep(scenario, plant, DmdcTask(scenario), MpcTask(scenario))


def resume_point(run: SegmentedLockstep, pre: Prefix):
    """The checkpoint at the prefix's end for this run's tasks (they replay the prefix)."""
    if run.dmdc_task is None and run.mpc_task is None:
        from rt_target.sim.segments import Checkpoint

        return Checkpoint(pre.start_tick, pre.plant_state, None, None, (), (), ())
    replayed = run.advance(run.start(), pre.start_tick, replay=pre.records)
    return with_plant_state(replayed.checkpoint, pre.plant_state)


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
    scenario = scenario_for(base, noise, seed, method_key if controller == "mpc" else None)
    started = time.perf_counter()
    run = case_tasks(scenario, controller)
    cp = resume_point(run, pre)
    segment = run.advance(cp, scenario.total_ticks)
    trace = build_trace(scenario.plant_dt_s, segment.records)
    end = segment.checkpoint
    identification = run.dmdc_task.report(end.dmdc) if run.dmdc_task else None
    result = SimResult(scenario, controller, trace, pre.wall_s + time.perf_counter() - started,
                       list(end.model_updates), list(end.mpc_commands), identification)  # fmt: skip
    data = sim_json(result)
    data["sim_s"] = scenario.total_ticks * scenario.plant_dt_s
    data["realtime_ratio"] = data["sim_s"] / data["wall_s"]
    data["method"] = method_key if controller == "mpc" else None
    if run.mpc_task is not None:
        data.setdefault("mpc", {"steps": 0, "fallbacks": 0, "fallback_statuses": []})  # no model, no command
        data["mpc"]["report"] = MpcTask.report(end.mpc)
        data["mpc"]["model_updates"] = len(end.model_updates)
    return {
        "data": data,
        "series": series(trace, scenario.control_start_tick),
        "fit": fit_series(run.dmdc_task, end.dmdc) if run.dmdc_task else None,
    }


def run_seed(base, noise: str, seed: int, methods=METHOD_KEYS, with_prefix_series: bool = False) -> dict:
    """Every case of one (noise, seed): the classic law and the MPC with each method."""
    scenario = base.with_run_options(noise_case=noise, seed=seed)
    pre = prefix(scenario)
    cases = {case_key(noise, "classic", None): run_case(base, noise, seed, "classic", None, pre)}
    for key in methods:
        cases[case_key(noise, "mpc", key)] = run_case(base, noise, seed, "mpc", key, pre)
    out = {"noise": noise, "seed": seed, "prefix_wall_s": pre.wall_s, "cases": cases}
    if with_prefix_series:
        trace = build_trace(scenario.plant_dt_s, pre.records)
        out["prefix_series"] = {**series(trace, 0), "measured": np.degrees(trace.measurement[::SERIES_EVERY_TICKS, :4]).astype(np.float32)}
    return out
