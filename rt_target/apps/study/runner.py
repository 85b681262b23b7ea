"""Runs the study's work units on a process pool and collects them into study.json's cases.

A unit is either one (noise, seed) with every controller and method (`seed_run.run_seed`,
~7 s; with the sampling-interval section, its identifications, ~3 s, and on the seeds
that fly, its MPC flights, ~40 s) or one case's margins (`margin_runs`, ~2 s for the
classical law, ~1 min for the MPC). Margins go first, longest first, then the seeds that
fly, so that the pool ends evenly; progress (units done, elapsed, ETA from the units'
expected costs) goes to stderr.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

from rt_target.apps.study.aggregate import aggregate
from rt_target.apps.study.cases import METHOD_KEYS, NOISES, case_key, scenario_for, seeds_for
from rt_target.apps.study.sampling import SAMPLING_METHODS, SamplingPlan

# Expected cost of a unit in core-seconds on this machine, for the ETA only; the sampling
# section's per method and interval (an identification; a flight).
COST_S = {"seed": 6.5, ("margins", "classic"): 2.0, ("margins", "mpc"): 70.0,
          ("sampling", "identify"): 0.2, ("sampling", "fly"): 2.2}  # fmt: skip


@dataclass(frozen=True)
class StudyPlan:
    scenario: object  # str path, list of layers, or None for the default
    seeds: tuple[int, ...]
    noises: tuple[str, ...] = NOISES
    methods: tuple[str, ...] = METHOD_KEYS
    margin_seeds: int = 2  # noisy cases; clean needs one
    margin_cases: tuple = (("classic", None), ("mpc", "default"), ("mpc", "robust"))
    noisy_margin_cases: tuple = (("classic", None), ("mpc", "robust"))
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    sampling: SamplingPlan | None = None  # the sampling-interval section (Appendix A), or none
    command: str | None = None  # the command line that asked for it, for the report

    @property
    def sampling_methods(self) -> tuple[str, ...]:
        return tuple(m for m in SAMPLING_METHODS if m in self.methods) if self.sampling else ()

    def sampling_of(self, noise: str, seed: int) -> tuple | None:
        """run_seed's `sampling` for a seed unit: (methods, intervals, fly the MPC), or None."""
        if not self.sampling_methods:
            return None
        return self.sampling_methods, self.sampling.intervals_s, self.sampling.flies(noise, seed, self.seeds)

    def units(self) -> list[tuple]:
        margins = []
        for noise in self.noises:
            wanted = self.margin_cases if noise == "clean" else self.noisy_margin_cases
            for seed in seeds_for(noise, self.seeds)[: self.margin_seeds if noise != "clean" else 1]:
                for controller, method in wanted:
                    if controller == "classic" or method in self.methods:
                        margins.append(("margins", noise, seed, controller, method))
        margins.sort(key=lambda u: -COST_S[("margins", u[3])])
        # A seed unit: ("seed", noise, seed, its sampling runs: (methods, intervals, fly) or None).
        seeds = [("seed", noise, seed, self.sampling_of(noise, seed)) for noise in self.noises
                 for seed in seeds_for(noise, self.seeds)]  # fmt: skip
        seeds.sort(key=lambda u: -_cost(u))  # stable: the flying seeds first, otherwise in order
        return margins + seeds


def _load(scenario_spec):
    from rt_target.config.scenario import load_scenario

    return load_scenario(scenario_spec)


def run_unit(scenario_spec, unit: tuple, methods: tuple[str, ...], figure_seed: int):
    """One unit in a worker process; returns (unit, result, wall_s)."""
    started = time.perf_counter()
    base = _load(scenario_spec)
    if unit[0] == "seed":
        from rt_target.apps.study.seed_run import run_seed

        _, noise, seed, sampling = unit
        result = run_seed(base, noise, seed, methods, with_prefix_series=seed == figure_seed, sampling=sampling)
    else:
        from rt_target.apps.study.margin_runs import MarginRuns
        from rt_target.apps.study.seed_run import case_tasks, prefix, resume_point

        _, noise, seed, controller, method = unit
        scenario = scenario_for(base, noise, seed, method)
        engine = case_tasks(scenario, controller)
        checkpoint = resume_point(engine, prefix(scenario))
        result = MarginRuns(scenario, controller, engine, checkpoint).margins()
    return unit, result, time.perf_counter() - started


class ProgressLine:
    """units done / total, elapsed, ETA; one line per unit (a live line on a terminal)."""

    def __init__(self, units: list[tuple], stream=sys.stderr):
        self.total_cost = sum(_cost(u) for u in units)
        self.count, self.done, self.done_cost = len(units), 0, 0.0
        self.stream, self.started = stream, time.perf_counter()
        self.tty = stream.isatty()

    def __call__(self, unit: tuple, wall_s: float) -> None:
        self.done += 1
        self.done_cost += _cost(unit)
        elapsed = time.perf_counter() - self.started
        eta = elapsed * (self.total_cost - self.done_cost) / self.done_cost if self.done_cost else float("nan")
        text = (f"study: {self.done}/{self.count} units ({_label(unit)}, {wall_s:.0f} s), "
                f"elapsed {_mmss(elapsed)}, ETA {_mmss(eta)}")  # fmt: skip
        self.stream.write(("\r" + text.ljust(100)) if self.tty else text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.tty:
            self.stream.write("\n")
        self.stream.write(f"study: all {self.count} units in {_mmss(time.perf_counter() - self.started)}\n")
        self.stream.flush()


def _cost(unit: tuple) -> float:
    if unit[0] != "seed":
        return COST_S[("margins", unit[3])]
    if not unit[3]:
        return COST_S["seed"]
    methods, intervals, fly = unit[3]
    per_run = COST_S[("sampling", "identify")] + (COST_S[("sampling", "fly")] if fly else 0.0)
    return COST_S["seed"] + len(methods) * len(intervals) * per_run


def _label(unit: tuple) -> str:
    if unit[0] == "seed":
        sampling = "" if not unit[3] else " + sampling" + (" flights" if unit[3][2] else "")
        return f"{unit[1]} seed {unit[2]}{sampling}"
    return f"margins {case_key(unit[1], unit[3], unit[4])} seed {unit[2]}"


def _mmss(s: float) -> str:
    return "?" if s != s else f"{int(s // 60)}m{int(s % 60):02d}s"


def run_plan(plan: StudyPlan, progress: ProgressLine | None = None, executor=None) -> dict:
    """Every unit of the plan, on a process pool of plan.workers, or on `executor` (a
    concurrent.futures executor: a Dask cluster's, rt_target/apps/study/cluster.py); returns
    {"seeds": [run_seed results], "margins": {unit: result}, "unit_wall_s": {...}, "wall_s"}."""
    units = plan.units()
    progress = progress or ProgressLine(units)
    figure_seed = plan.seeds[0]
    started = time.perf_counter()
    out = {"seeds": [], "margins": {}, "unit_wall_s": {}}
    with contextlib.nullcontext(executor) if executor is not None else ProcessPoolExecutor(max(1, plan.workers)) as pool:
        futures = [pool.submit(run_unit, plan.scenario, u, plan.methods, figure_seed) for u in units]
        for future in as_completed(futures):
            unit, result, wall_s = future.result()
            out["unit_wall_s"][_label(unit)] = wall_s
            if unit[0] == "seed":
                out["seeds"].append(result)
            else:
                out["margins"][unit] = result
            progress(unit, wall_s)
    progress.finish()
    out["wall_s"] = time.perf_counter() - started
    out["seeds"].sort(key=lambda r: (NOISES.index(r["noise"]), r["seed"]))
    return out


def study_cases(raw: dict) -> dict:
    """study.json's cases: one entry per (noise, controller, method), aggregated over seeds."""
    per_case: dict[str, list] = {}
    for seed_result in raw["seeds"]:
        for key, case in seed_result["cases"].items():
            per_case.setdefault(key, []).append(case["data"])
    entries = {}
    for key, docs in per_case.items():
        entry = aggregate(docs)
        entry["seeds"] = [d["noise"]["seed"] for d in docs]
        entries[key] = entry
    margins: dict[str, list] = {}
    for (_, noise, seed, controller, method), result in raw["margins"].items():
        margins.setdefault(case_key(noise, controller, method), []).append((seed, result))
    for key, results in margins.items():
        if key in entries:
            results.sort()
            entries[key]["margins"] = aggregate([r for _, r in results])
            entries[key]["margins"]["seeds"] = [s for s, _ in results]
    return entries
