"""One plant step (1 ms of flight) and the lockstep 70 s scenario against real time.

The plant step is `PlantTask.step`, what the 1 kHz node calls every tick: measure y_k
(sensors, noise), choose the command for the phase, advance the 16-state plant by Heun's
method. It is timed per call over the first seconds of the default scenario's training
(open-loop excitation), then paced as the node paces it, one a millisecond, and from cold
caches: every other paced step after reading through 64 MB of other memory, past a core's
2 MB L2 and its TLBs' reach, as a tick finds its core when the machine has just run
something else there (docs/soak.md: the plant's overruns that no cyclictest stall
explains look like such ticks). The lockstep figure is `rt_target.lockstep.simulate` of the whole
default scenario (plant 1 kHz, DMDc 10 Hz with its discovery at 25 s, MPC 100 Hz from
50 s) in one process: simulated seconds per wall second.
"""

from __future__ import annotations

import time

import numpy as np

from plant_node.task import PlantTask
from rt_target.bench.timing import call_stats_us, clock_ns, spread, spread_of
from rt_target.lockstep import simulate
from rt_target.scenario import load_scenario


def time_plant_steps(n_ticks: int, warmup_ticks: int = 200, scenario=None) -> dict:
    scenario = scenario or load_scenario()
    task = PlantTask(scenario)
    state = task.initial_state()
    times = []
    for k in range(warmup_ticks + n_ticks):
        t0 = clock_ns()
        state, _ = task.step(state)
        t1 = clock_ns()
        if k >= warmup_ticks:
            times.append(t1 - t0)
    return call_stats_us(times)


EVICT_BYTES = 64 * 2**20


def time_cold_plant_steps(n_pairs: int, scenario=None) -> dict:
    """Paced steps, one a millisecond, alternately as they come and after evicting the caches."""
    scenario = scenario or load_scenario()
    task = PlantTask(scenario)
    state = task.initial_state()
    for _ in range(200):
        state, _ = task.step(state)
    other_memory = np.ones(EVICT_BYTES // 8)
    paced, cold = [], []
    for k in range(2 * n_pairs):
        time.sleep(0.001)
        if k % 2:
            other_memory.sum()
        t0 = clock_ns()
        state, _ = task.step(state)
        t1 = clock_ns()
        (cold if k % 2 else paced).append(t1 - t0)
    return {"paced": call_stats_us(paced), "cold": call_stats_us(cold)}


def time_lockstep(scenario) -> dict:
    started = time.perf_counter()
    result = simulate(scenario)
    wall_s = time.perf_counter() - started
    return {"wall_s": wall_s, "sim_s": result.sim_s, "realtime_multiple": result.sim_s / wall_s}


def run(repeats: int, n_ticks: int, progress=None) -> dict:
    scenario = load_scenario()
    steps, paced_cold, lockstep = [], [], []
    n_pairs = max(50, n_ticks // 10)
    for r in range(repeats):
        if progress:
            progress(f"plant repeat {r + 1}/{repeats}: {n_ticks} plant steps, {2 * n_pairs} paced ones (half from "
                     "cold caches), then the lockstep 70 s scenario")  # fmt: skip
        steps.append(time_plant_steps(n_ticks, scenario=scenario))
        paced_cold.append(time_cold_plant_steps(n_pairs, scenario=scenario))
        lockstep.append(time_lockstep(scenario))
    return {
        "plant_step_us": {stat: spread_of(steps, stat) for stat in ("median", "p99")},
        "plant_step_over_period": spread([s["median"] / 1e3 for s in steps]),  # period 1 ms = 1000 us
        "ticks_per_repeat": n_ticks,
        "paced_step_us": {stat: spread_of(paced_cold, "paced", stat) for stat in ("median", "p99")},
        "cold_step_us": {stat: spread_of(paced_cold, "cold", stat) for stat in ("median", "p99", "max")},
        "cold_over_paced": spread([c["cold"]["median"] / c["paced"]["median"] for c in paced_cold]),
        "paced_pairs_per_repeat": n_pairs,
        "lockstep": {
            "scenario": scenario.name,
            "controller": scenario.controller,
            "sim_s": lockstep[0]["sim_s"],
            "wall_s": spread_of(lockstep, "wall_s"),
            "realtime_multiple": spread_of(lockstep, "realtime_multiple"),
        },
    }
