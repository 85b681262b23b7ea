"""Appendix A (Figure A.1) and past it: the DMDc's sampling interval.

The thesis chose its DMDc interval of 0.1 s from the mean eigenvalue error of the
discovered model against the interval, clean and noisy. Here, for each (noise, seed), the
training data are the open-loop prefix's 1 kHz measurement rows, which do not depend on
the interval: each method's DMDc task is built at each interval (its graph entry with that
period) and the rows are replayed through it to its discovery (`dmdc_node.replay`), so
the model and its errors come from the same code as the study's own identification. The
truth is the trim linearisation of the plant (`plant_node.linearize`), ZOH at the
interval; a discrete model is judged on its continuous eigenvalues ln z / dt.

The MPC then flies each interval's model for the first `flight_seeds` seeds of each noisy
case (clean: its one run). It keeps its own sample time (the scenario's [mpc] ts_s, 0.1 s
in Table 5.7) and every other setting, and gets the model converted exactly to it (the
ZOH model's continuous equivalent by the matrix logarithm, discretised again at ts_s):
the flights differ by the identified model alone. (Scaling the MPC's sample time and
horizons with the interval, the thesis's T_s = dt, makes a different controller at each
interval: docs/study.md shows what that alone does.) The model reaches the MPC from
`mpc_node.fixed_model.FixedModelSource` in the identifier's place, published at the
tick the identifier's own model would be.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from rt_target.apps.study.aggregate import aggregate
from rt_target.apps.study.cases import NOISES, roles, scenario_for, seeds_for

DEFAULT_INTERVALS_S = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
DEFAULT_FLIGHT_SEEDS = 3
SAMPLING_METHODS = ("thesis", "default", "iv")  # identification methods; robust and adaptive discover as iv does
MODES = ("dutch_roll", "roll", "spiral")
CRITERIA = ("tau_r", "p_max", "beta")
TRUTH = "the plant's trim linearisation (plant_node/linearize.py, `rt-target model`), ZOH at the interval"


@dataclass(frozen=True)
class SamplingPlan:
    intervals_s: tuple[float, ...] = DEFAULT_INTERVALS_S
    flight_seeds: int = DEFAULT_FLIGHT_SEEDS  # first seeds of each noisy case that fly the MPC; 0: none

    def flies(self, noise: str, seed: int, seeds: tuple[int, ...]) -> bool:
        return seed in seeds_for(noise, seeds)[: self.flight_seeds]


def interval_key(interval_s: float) -> str:
    return f"{interval_s:g}"


def interval_problem(scenario, interval_s: float) -> str | None:
    """Why a DMDc cannot sample every `interval_s` in this scenario's graph, or None: its
    period is whole clock ticks and its rate a whole number of Hz dividing the clock's."""
    ticks = interval_s * scenario.tick_hz
    period = round(ticks)
    if not (interval_s > 0 and math.isfinite(interval_s)) or period < 1 or abs(ticks - period) > 1e-6:
        return f"not a whole number of the clock's {1000.0 / scenario.tick_hz:g} ms ticks"
    if scenario.tick_hz % period:
        return (f"{period} ticks: a task's rate_hz is a whole divisor of the clock's {scenario.tick_hz} Hz, so its "
                f"period must divide {scenario.tick_hz} ticks")  # fmt: skip
    return None


def identifier_at(scenario, identifier: str, interval_s: float):
    """The identifier task of `scenario`, built with its graph entry at another period."""
    period = round(interval_s * scenario.tick_hz)
    entry = replace(scenario.graph[identifier], rate_hz=scenario.tick_hz // period, period_ticks=period)
    return scenario.graph.task_class(identifier)(scenario, entry)


def training_rows(clock, records) -> tuple[np.ndarray, np.ndarray]:
    """The 1 kHz rows the identifier's frames carry (and each tick's phase) from the prefix's records."""
    return np.array([clock.frame_row(r) for r in records], dtype=float), np.array([clock.phase(r) for r in records])


def identify_at(scenario, identifier: str, interval_s: float, rows: np.ndarray, phases: np.ndarray):
    """(the per-seed summary, the published model or None) of the identifier at `interval_s`."""
    from dmdc_node.replay import replay

    task = identifier_at(scenario, identifier, interval_s)
    end = task.discovery_tick + 1
    state, updates = replay(task, rows[:end], phases[:end])
    report = task.report(state) if end <= len(rows) else None
    if report is None or "error" in report:
        why = report["error"] if report else "the prefix ends before the discovery tick"
        return {"interval_s": interval_s, "refused": True, "error": why}, None
    truth = report["mode_error_vs_plant_jacobian_pct"]
    table = report["mode_error_pct"]
    modes = report["modes"]
    gap = {m: abs(complex(*modes[m]["eigenvalue"]) - complex(*modes[m]["plant_jacobian"])) for m in MODES}
    summary = {
        "interval_s": interval_s,
        "refused": False,
        "snapshots": report["snapshots"],
        "mode_error_vs_plant_jacobian_pct": truth,
        "mean_error_vs_plant_jacobian_pct": float(np.mean([truth[m] for m in MODES])),
        "mode_error_pct": table,
        "mean_error_pct": float(np.mean([table[m] for m in MODES])),
        # The thesis's MEE: the mean |lambda - lambda_true| over the four eigenvalues (the
        # Dutch roll pair twice). In 1/s it is not dominated, as a mean of the per-mode
        # percentages is, by the spiral root, which lies close to the origin.
        "mee_per_s": float((2 * gap["dutch_roll"] + gap["roll"] + gap["spiral"]) / 4),
        "eigenvalues_continuous": report["eigenvalues_continuous"],
    }
    return summary, updates[0].model


def fly(scenario, controller: str, identifier: str, model, pre) -> dict:
    """The control phase flown by the scenario's MPC on `model`, converted to its sample time."""
    from mpc_node.fixed_model import FixedModelSource
    from rt_target.apps.study.seed_run import resume_point
    from rt_target.reports.tables import sim_json
    from rt_target.sim.engine import Engine

    started = time.perf_counter()
    ts_s = scenario.config_of(controller).ts_s
    try:
        flown = model if math.isclose(model.dt_s, ts_s, rel_tol=1e-9) else model.to_continuous().discretize(ts_s)
    except ValueError as exc:  # no real matrix logarithm: no continuous equivalent to resample
        return _not_flown(f"the model has no ZOH equivalent at {ts_s} s: {exc}")
    source = FixedModelSource(scenario, scenario.graph[identifier], model=flown)
    engine = Engine(scenario, {identifier: source})
    segment = engine.advance(resume_point(engine, pre), scenario.total_ticks)
    result = engine.result(segment.checkpoint, segment.records, time.perf_counter() - started)
    data = sim_json(result)
    control = data["control"] or {"ok": False, "why": ["no control phase"]}
    ok = bool(control["ok"])
    metrics = data["metrics"]
    report = result.controller_report or {}
    return {
        "flown": True,
        "control_ok": ok,
        "departed": control.get("departure") is not None,
        "why": control["why"],
        # Criteria of a control phase the MPC did not fly throughout (it reverted, departed,
        # had no usable model) are not the MPC's: their figures are left out, their criteria unmet.
        **{k: (metrics[k] if ok else None) for k in ("tau_r_s", "p_max_dps", "beta_max_deg")},
        "meets": {c: bool(ok and metrics["meets"][c]) for c in CRITERIA},
        "all_met": bool(ok and all(metrics["meets"][c] for c in CRITERIA)),
        "fallbacks": report.get("fallbacks"),
        "rejected_models": report.get("rejected_models"),
        "model_dt_s": model.dt_s,
        "flown_dt_s": ts_s,
        "wall_s": time.perf_counter() - started,
    }


def _not_flown(why: str) -> dict:
    return {"flown": False, "control_ok": False, "departed": False, "why": [why], "tau_r_s": None, "p_max_dps": None, "beta_max_deg": None,
            "meets": {c: False for c in CRITERIA}, "all_met": False}  # fmt: skip


def run_sampling(base, noise: str, seed: int, pre, clock, methods, intervals_s, fly_mpc: bool) -> dict:
    """One (noise, seed): each method's identification at each interval, and (fly_mpc) the
    MPC's control phase on each model. {"identification"|"flights": {method: {interval: summary}}}."""
    rows, phases = training_rows(clock, pre.records)
    out = {"identification": {}, "flights": {} if fly_mpc else None}
    for key in methods:
        scenario = scenario_for(base, noise, seed, key)
        controller, identifier = roles(scenario)
        out["identification"][key] = {}
        if fly_mpc:
            out["flights"][key] = {}
        for interval_s in intervals_s:
            summary, model = identify_at(scenario, identifier, interval_s, rows, phases)
            out["identification"][key][interval_key(interval_s)] = summary
            if fly_mpc:
                flight = (fly(scenario, controller, identifier, model, pre) if model is not None
                          else _not_flown(f"no model at {interval_s:g} s: {summary['error']}"))  # fmt: skip
                out["flights"][key][interval_key(interval_s)] = flight
    return out


def sampling_section(raw: dict) -> dict | None:
    """study.json's "sampling": per noise, method and interval, the per-seed summaries
    aggregated over the seeds (numbers {mean, std, min, max, n, per_seed}, flags {count, of})."""
    runs = [s for s in raw["seeds"] if s.get("sampling")]
    if not runs:
        return None
    noises = [n for n in NOISES if any(s["noise"] == n for s in runs)]
    first = runs[0]["sampling"]["identification"]
    methods = list(first)
    intervals = list(next(iter(first.values())))
    from plant_node.linearize import trim_linearization
    from rt_target.core.modes import label_modes

    truth = label_modes(trim_linearization().eigenvalues())
    section = {
        "intervals_s": [float(i) for i in intervals],
        "methods": methods,
        "truth": TRUTH,
        "truth_eigenvalues": {m: [float(truth[m].real), float(truth[m].imag)] for m in MODES},
        "error_definition": "per mode |lambda - lambda_true| / |lambda_true| * 100 on the continuous eigenvalues "
                            "(ln z / dt of a discrete model's); mean_error_*_pct: their mean over the three modes; "
                            "mee_per_s: the mean of |lambda - lambda_true| [1/s] over the four eigenvalues (the Dutch "
                            "roll pair twice), the thesis's mean eigenvalue error",
        "mpc": "the scenario's MPC at its own sample time, on each interval's model converted exactly to it "
               "(ZOH: matrix logarithm, then discretised at ts_s)",
        "seeds": {n: [s["seed"] for s in runs if s["noise"] == n] for n in noises},
        "flight_seeds": {n: [s["seed"] for s in runs if s["noise"] == n and s["sampling"]["flights"] is not None]
                         for n in noises},
        "identification": {},
        "flights": {},
    }  # fmt: skip
    flown_dt = [f["flown_dt_s"] for s in runs for by_interval in (s["sampling"]["flights"] or {}).values()
                for f in by_interval.values() if f.get("flown_dt_s")]  # fmt: skip
    section["mpc_ts_s"] = flown_dt[0] if flown_dt else None
    for noise in noises:
        of_noise = [s["sampling"] for s in runs if s["noise"] == noise]
        flown = [r for r in of_noise if r["flights"] is not None]
        section["identification"][noise] = {
            m: {i: aggregate([r["identification"][m][i] for r in of_noise]) for i in intervals} for m in methods
        }
        if flown:
            section["flights"][noise] = {m: {i: aggregate([r["flights"][m][i] for r in flown]) for i in intervals}
                                         for m in methods}  # fmt: skip
    return section


def best_interval(section: dict, noise: str, method_key: str, what: str = "mee_per_s"):
    """(interval key, mean over the seeds) of the smallest MEE, among intervals where no seed's DMDc refused."""
    by_interval = section["identification"][noise][method_key]
    found = [(key, node[what]["mean"]) for key, node in by_interval.items()
             if not node["refused"]["count"] and node.get(what) and node[what]["mean"] is not None]  # fmt: skip
    return min(found, key=lambda kv: kv[1]) if found else None
