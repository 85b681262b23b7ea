"""One plant step (1 ms of flight) and the lockstep 70 s scenario against real time.

The plant step is `PlantTask.step`, what the 1 kHz node calls every tick: measure y_k
(sensors, noise), choose the command for the phase, advance the 16-state plant by Heun's
method. It is timed per call over the first seconds of the default scenario's training
(open-loop excitation). The lockstep figure is `rt_target.lockstep.simulate` of the whole
default scenario (plant 1 kHz, DMDc 10 Hz with its discovery at 25 s, MPC 100 Hz from
50 s) in one process: simulated seconds per wall second.
"""

from __future__ import annotations

import time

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


def time_lockstep(scenario) -> dict:
    started = time.perf_counter()
    result = simulate(scenario)
    wall_s = time.perf_counter() - started
    return {"wall_s": wall_s, "sim_s": result.sim_s, "realtime_multiple": result.sim_s / wall_s}


def run(repeats: int, n_ticks: int, progress=None) -> dict:
    scenario = load_scenario()
    steps, lockstep = [], []
    for r in range(repeats):
        if progress:
            progress(f"plant repeat {r + 1}/{repeats}: {n_ticks} plant steps, then the lockstep 70 s scenario")
        steps.append(time_plant_steps(n_ticks, scenario=scenario))
        lockstep.append(time_lockstep(scenario))
    return {
        "plant_step_us": {stat: spread_of(steps, stat) for stat in ("median", "p99")},
        "plant_step_over_period": spread([s["median"] / 1e3 for s in steps]),  # period 1 ms = 1000 us
        "ticks_per_repeat": n_ticks,
        "lockstep": {
            "scenario": scenario.name,
            "controller": scenario.controller,
            "sim_s": lockstep[0]["sim_s"],
            "wall_s": spread_of(lockstep, "wall_s"),
            "realtime_multiple": spread_of(lockstep, "realtime_multiple"),
        },
    }
