"""The clock task (the plant) as a real-time process: a loop of one tick a period.

Per tick k: at each of its "due" inputs' effective ticks, take the value due at k from the
input's slots (none there is a miss, and the task holds the last one; one that lands in
its slot later is counted late and never applied out of turn), tick the task (its
`realtime_ticker`: for the plant one compiled call where built, plant_node/realtime.py),
which writes the tick's row into the shared columns. The loop makes no transport call:
the clock task's I/O process (rt_target.runtime.clock_io), on another CPU, puts the
readers' samples and frames it reads from those columns on zenoh, and writes the values
it receives into the slots. A departure ends the run at its tick.
"""

from __future__ import annotations

import numpy as np

from rt_target.core.rate_transition import RateTransition
from rt_target.runtime.command_slots import CommandIntake, CommandSlots
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.records import clock_columns
from rt_target.runtime.run_config import clock_io_name
from rt_target.runtime.shared_columns import SharedColumns


def due_inputs(config, scenario, name: str, task) -> dict:
    """input name -> (its source's RateTransition, the steps it has) for the clock task's
    connected "due" inputs."""
    graph, out = scenario.graph, {}
    entry = graph[name]
    for input_name, spec in task.inputs.items():
        source = entry.inputs.get(input_name)
        if spec.how == "due" and source and source in config.nodes:
            rate = RateTransition(graph[source].period_ticks)
            out[input_name] = (rate, rate.steps_in(config.end_tick))
    return out


def run(name: str, config_path: str) -> int:
    rt = NodeRuntime(name, config_path)
    scenario = rt.scenario
    entry = scenario.graph[name]
    task = scenario.graph.task_class(name)(scenario, entry)
    n_ticks = rt.config.end_tick
    with_io = clock_io_name(name) in rt.config.nodes
    # Its I/O process reads the samples and frames from these columns, the recorder the ticks.
    shared_path = rt.config.columns_path(name) if rt.config.record or with_io else None
    shared = SharedColumns(clock_columns(type(task)), n_ticks, shared_path)
    intakes = {}
    for input_name, (rate, steps) in due_inputs(rt.config, scenario, name, task).items():
        slots = CommandSlots(rt.config.slots_path(name, input_name), steps, rate.period_ticks, create=True)
        intakes[input_name] = (rate, CommandIntake(slots, rate.period_ticks, task.input_needed_from(input_name)))

    rt.open_transport()
    rt.publish_recording({}, records=False)  # events only (rare: a miss): the ticks' records are the shared columns

    # The same flight either way; a Python tick is only slower and more exposed to cold caches.
    ticker = task.realtime_ticker(shared.columns, n_ticks)
    ticker.warm_up()  # before the clock starts and before memory is locked: first calls are slow
    report = rt.go_realtime()
    if ticker.how:
        report["applied"].append(ticker.how)
    if ticker.not_applied:
        report["not_applied"].append(ticker.not_applied)
    t0_ns = rt.ready_and_wait_start()

    loop = rt.loop = FixedRateLoop(t0_ns, 1_000_000_000 // scenario.tick_hz, n_ticks,
                                   spin_ns=rt.settings.spin_us * 1000, policy=entry.policy,
                                   timing_columns=shared.columns)  # fmt: skip
    departure = None
    for k, _release, wake in loop.steps():
        inputs = {}
        for input_name, (rate, intake) in intakes.items():
            if rate.is_release(k):
                missed = len(intake.missing)
                inputs[input_name], came_late = intake.at(k)
                for due in came_late:
                    rt.event(f"late_{input_name}", k, due_tick=due)
                if len(intake.missing) > missed:
                    rt.event(f"missing_{input_name}", k, detail=f"no {input_name} due at this tick: the last one is held")
        shared.mark_complete(k)  # ticks before k: their timing is complete
        departed = ticker.tick(k, inputs)
        if ticker.events:
            for kind, tick, detail in ticker.events:
                rt.event(kind, tick, **detail)
            ticker.events.clear()
        shared.mark_rows_written(k + 1)  # the I/O process may send this tick's sample or frame now
        rt.heartbeat.beat(rt.index, k + 1)
        loop.finished(k, wake)
        if departed:
            departure = ticker.departure
            rt.event("departure", k, why=departure[1])
            rt.tell_launcher({"departure": {"tick": k, "why": departure[1]}})
            break

    ticks = ticker.ticks
    shared.mark_complete(ticks)
    arrays = {name: column[:ticks] for name, column in shared.columns.items() if name not in loop.log.arrays()}
    arrays.update({f"timing_{k}": v for k, v in loop.log.arrays().items()})
    summary = {"ticks": ticks, **ticker.report()}
    first_misses = []
    for input_name, (_, intake) in intakes.items():
        arrays[f"missing_{input_name}_ticks"] = np.array(intake.missing, dtype=np.int64)
        arrays[f"late_{input_name}_ticks"] = np.array(intake.late, dtype=np.int64)
        summary[f"missing_{input_name}s"], summary[f"late_{input_name}s"] = len(intake.missing), len(intake.late)
        first_misses += intake.missing + intake.late
        summary[f"first_{input_name}_miss_tick"] = min(intake.missing + intake.late, default=None)
    summary["first_input_miss_tick"] = min(first_misses, default=None)
    rt.finish(arrays, summary)
    return 0
