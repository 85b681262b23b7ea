"""One plant tick (1 ms of flight) and the lockstep 70 s scenario against real time.

The plant step is `PlantTask.step`, what the lockstep simulator calls every tick: measure
y_k (sensors, noise), choose the command for the phase, advance the 16-state plant by
Heun's method, with the compiled Heun step and, for comparison in the same run, with the
Python one it computes bit for bit. The node's tick is that step with the tick's row
written into the record columns (`PlantLog.add`), against the compiled tick the node
runs, which does both in one call (plant_node/compiled_tick.py). Each is timed per call
over the first seconds of the default scenario's training (open-loop excitation), then
paced as the node paces it, one a millisecond, and from cold caches: every other paced
step after reading through 64 MB of other memory, past a core's 2 MB L2 and its TLBs'
reach, as a tick finds its core when the machine has just run something else there
(docs/soak.md: the plant's overruns that no cyclictest stall explains look like such
ticks). The lockstep figure is `rt_target.sim.engine.simulate` of the whole default
scenario (plant 1 kHz, DMDc 10 Hz with its discovery at 25 s, MPC 100 Hz from 50 s) in
one process: simulated seconds per wall second, with the plant in batches of compiled
ticks (what `rt-target sim` flies, plant_node/lockstep.py) and tick by tick
(`PlantTask.step`, the same run bit for bit); and, from a third run with each task's
steps timed, the share of its wall time each task and the engine take.
"""

from __future__ import annotations

import time

import numpy as np

from plant_node.compiled_tick import compiled_tick_for
from plant_node.realtime import PlantLog
from plant_node.plant import Plant
from plant_node.task import PlantTask
from rt_target.apps.bench import BenchError
from rt_target.apps.bench.timing import call_stats_us, clock_ns, spread, spread_of
from rt_target.sim.engine import Engine, simulate
from rt_target.runtime.records import clock_columns
from rt_target.runtime.shared_columns import SharedColumns
from rt_target.config.scenario import load_scenario


def plant_task(scenario, compiled: bool | None) -> PlantTask:
    """The node's plant task, its Heun step compiled (True), in Python (False) or as built (None)."""
    task = PlantTask(scenario)
    if compiled is not None:
        task.plant = Plant(task.plant.params, compiled=compiled)
    return task


# What is timed: `PlantTask.step` with either Heun step, and the node's whole tick's work
# either way: PlantTask.step and PlantLog.add in Python, or the compiled tick.
UNITS = ("step_compiled", "step_python", "tick_python", "tick_compiled")


def stepper(unit: str, scenario, n_ticks: int):
    """A function running the next tick of `unit`, for up to n_ticks ticks."""
    if unit == "tick_compiled":
        tick, why = compiled_tick_for(PlantTask(scenario), SharedColumns(clock_columns(PlantTask), n_ticks).columns, n_ticks)
        if tick is None:
            raise BenchError(f"the compiled plant tick is not available: {why}")
        counter = iter(range(n_ticks))
        return lambda: tick.tick(next(counter), None)
    task = plant_task(scenario, None if unit != "step_python" else False)
    log = PlantLog(SharedColumns(clock_columns(PlantTask), n_ticks).columns) if unit == "tick_python" else None
    state = task.initial_state()

    def one_tick():
        nonlocal state
        state, record = task.fly(state)
        if log is not None:
            log.add(record)

    return one_tick


def time_plant_steps(n_ticks: int, warmup_ticks: int = 200, scenario=None, unit: str = "step_compiled") -> dict:
    scenario = scenario or load_scenario()
    run_tick = stepper(unit, scenario, warmup_ticks + n_ticks)
    times = []
    for k in range(warmup_ticks + n_ticks):
        t0 = clock_ns()
        run_tick()
        t1 = clock_ns()
        if k >= warmup_ticks:
            times.append(t1 - t0)
    return call_stats_us(times)


EVICT_BYTES = 64 * 2**20


def time_cold_plant_steps(n_pairs: int, scenario=None, unit: str = "step_compiled") -> dict:
    """Paced steps, one a millisecond, alternately as they come and after evicting the caches."""
    scenario = scenario or load_scenario()
    run_tick = stepper(unit, scenario, 200 + 2 * n_pairs)
    for _ in range(200):
        run_tick()
    other_memory = np.ones(EVICT_BYTES // 8)
    paced, cold = [], []
    for k in range(2 * n_pairs):
        time.sleep(0.001)
        if k % 2:
            other_memory.sum()
        t0 = clock_ns()
        run_tick()
        t1 = clock_ns()
        (cold if k % 2 else paced).append(t1 - t0)
    return {"paced": call_stats_us(paced), "cold": call_stats_us(cold)}


def ratio(slower: list[dict], faster: list[dict]) -> dict:
    return spread([a["median"] / b["median"] for a, b in zip(slower, faster)])


def time_lockstep(scenario, batch_clock: bool = True) -> dict:
    started = time.perf_counter()
    result = simulate(scenario, batch_clock=batch_clock)
    wall_s = time.perf_counter() - started
    return {"wall_s": wall_s, "sim_s": result.sim_s, "realtime_multiple": result.sim_s / wall_s,
            "clock_ticks": result.clock_ticks}  # fmt: skip


def lockstep_shares(scenario) -> dict:
    """Each task's share of a lockstep run's wall time (the plant's batches: their setup,
    flying and state), the engine's the rest; the steps timed one by one."""
    engine = Engine(scenario)
    spent = {name: 0.0 for name in engine.tasks}

    def timed(name, call):
        def timed_call(*args):
            t0 = time.perf_counter()
            out = call(*args)
            spent[name] += time.perf_counter() - t0
            return out

        return timed_call

    for name, task in engine.tasks.items():
        if name != engine.clock_name:
            task.step = timed(name, task.step)
    clock = engine.clock
    ticks = clock.lockstep_ticks

    def timed_ticks(*args):
        t0 = time.perf_counter()
        ticker, why = ticks(*args)
        spent[engine.clock_name] += time.perf_counter() - t0
        if ticker is not None:
            ticker.run, ticker.state = timed(engine.clock_name, ticker.run), timed(engine.clock_name, ticker.state)
        return ticker, why

    clock.lockstep_ticks = timed_ticks
    clock.step = timed(engine.clock_name, clock.step)
    started = time.perf_counter()
    engine.run()
    wall_s = time.perf_counter() - started
    shares = {name: t / wall_s for name, t in spent.items()}
    return {**shares, "engine": 1.0 - sum(shares.values())}


def run(repeats: int, n_ticks: int, progress=None) -> dict:
    scenario = load_scenario()
    steps = {unit: [] for unit in UNITS}
    paced_cold = {unit: [] for unit in UNITS}
    lockstep, by_tick, shares = [], [], []
    n_pairs = max(50, n_ticks // 10)
    for r in range(repeats):
        if progress:
            progress(f"plant repeat {r + 1}/{repeats}: {n_ticks} plant steps, {2 * n_pairs} paced ones (half from "
                     "cold caches), with the compiled and the Python Heun step, the node's tick in Python and "
                     "compiled, then the lockstep 70 s scenario, the plant in batches and tick by tick")  # fmt: skip
        for unit in UNITS:
            steps[unit].append(time_plant_steps(n_ticks, scenario=scenario, unit=unit))
            paced_cold[unit].append(time_cold_plant_steps(n_pairs, scenario=scenario, unit=unit))
        lockstep.append(time_lockstep(scenario))
        by_tick.append(time_lockstep(scenario, batch_clock=False))
        shares.append(lockstep_shares(scenario))

    def figures(unit: str) -> dict:
        return {
            "plant_step_us": {stat: spread_of(steps[unit], stat) for stat in ("median", "p99")},
            "paced_step_us": {stat: spread_of(paced_cold[unit], "paced", stat) for stat in ("median", "p99")},
            "cold_step_us": {stat: spread_of(paced_cold[unit], "cold", stat) for stat in ("median", "p99", "max")},
            "cold_over_paced": spread([c["cold"]["median"] / c["paced"]["median"] for c in paced_cold[unit]]),
        }

    def slower_over_faster(slower: str, faster: str) -> dict:  # per repeat, median over median
        return {
            "step": ratio(steps[slower], steps[faster]),
            "paced": ratio([c["paced"] for c in paced_cold[slower]], [c["paced"] for c in paced_cold[faster]]),
            "cold": ratio([c["cold"] for c in paced_cold[slower]], [c["cold"] for c in paced_cold[faster]]),
        }

    return {
        **figures("step_compiled"),
        "implementation": PlantTask(scenario).plant.implementation,
        "python": figures("step_python"),
        "python_over_compiled": slower_over_faster("step_python", "step_compiled"),
        "tick": {
            "python": figures("tick_python"),
            "compiled": figures("tick_compiled"),
            "python_over_compiled": slower_over_faster("tick_python", "tick_compiled"),
        },
        "plant_step_over_period": spread([s["median"] / 1e3 for s in steps["step_compiled"]]),  # period 1 ms = 1000 us
        "ticks_per_repeat": n_ticks,
        "paced_pairs_per_repeat": n_pairs,
        "lockstep": {
            "scenario": scenario.name,
            "controller": scenario.controller,
            "sim_s": lockstep[0]["sim_s"],
            "clock_ticks": lockstep[0]["clock_ticks"],
            "wall_s": spread_of(lockstep, "wall_s"),
            "realtime_multiple": spread_of(lockstep, "realtime_multiple"),
            "tick_by_tick": {
                "wall_s": spread_of(by_tick, "wall_s"),
                "realtime_multiple": spread_of(by_tick, "realtime_multiple"),
            },
            "shares": {name: spread_of(shares, name) for name in shares[0]},
        },
    }
