"""The clock task's I/O process: its messages in and out, so that its loop makes no transport call.

A zenoh put cost the plant's tick 80-250 us (p50; more when the machine was busy) of its
1 ms, draining a command 85 us, and the plant's overruns that no machine stall explained
fell mostly on the ticks that did either. The clock task writes every tick's row into its
shared columns anyway, a file mapping this process maps too, and reads its inputs from
slots (rt_target.runtime.command_slots) that this process fills. So on another CPU this
process
- reads the rows of each reader's release tick as soon as the clock task has written them
  and puts the messages the clock task would have sent (its `output_from_columns`: for
  the plant, the MPC's sample of tick 10j and the DMDc's frame of the last 100 ticks; the
  values bit for bit those of its step; the sender's timestamp is this process's), on
  the clock task's keys, tagged with its key;
- receives the commands of the clock task's sources (a subscriber callback, at once) and
  writes each into the slot of its effective tick, where the clock task takes it then.

Step j is released at t0 + offset + j * G, G the greatest common divisor of the readers'
periods, offset 100 us: the plant's tick is 25-50 us long. It then polls until the clock
task has written the tick's rows (a clock task running late is waited for, never skipped:
its samples go out in order, and the readers count those that come too late). Which tick
a task reads, and when its output acts, do not change.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rt_target.runtime.clock_node import due_inputs
from rt_target.runtime.command_slots import CommandSlots
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.records import clock_columns
from rt_target.runtime.run_config import RunConfig
from rt_target.runtime.shared_columns import SharedColumns
from rt_target.transport.wire import KIND_COMMAND, encode

POLL_S = 20e-6  # sleeps between looks at the clock task's progress (50-70 us with the wake-up)


def readers_of(config, scenario, clock: str) -> dict[str, list[int]]:
    """signal -> the periods of the running tasks that step on the clock task's samples or frames."""
    graph, out = scenario.graph, {}
    for name in config.nodes_of("task"):
        cls, entry = graph.task_class(name), graph[name]
        for input_name, spec in cls.inputs.items():
            if spec.how == "trigger" and entry.inputs.get(input_name) == clock:
                out.setdefault(spec.signal, []).append(entry.period_ticks)
    for signal, periods in out.items():
        if signal == "frame" and len(set(periods)) > 1:
            raise ValueError(f"frames read at different periods {sorted(set(periods))}: one frame key holds one window")
    # Samples first: a controller waits for its sample, an identifier has 100 ms for its frame.
    return {signal: sorted(set(out[signal])) for signal in sorted(out, key=lambda s: s != "sample")}


class CommandReceiver:
    """The subscriber callback: each command into its slot, at once (zenoh's thread)."""

    def __init__(self, rt: NodeRuntime):
        self.rt = rt
        self.slots: CommandSlots | None = None  # opened at the start; only warm-up traffic comes before
        self.unplaced = 0  # commands for no slot of this run (never seen so far)

    def __call__(self, sample) -> None:
        command = self.rt.decode(sample, KIND_COMMAND)
        if command is None or command.effective_tick < 0:  # dropped and counted, or warm-up traffic
            return
        try:
            placed = self.slots is not None and self.slots.write(command.effective_tick, command.command,
                                                                  time.monotonic_ns())  # fmt: skip
        except (TypeError, ValueError, OverflowError):  # a tick no slot can have
            placed = False
        if not placed:
            self.unplaced += 1


def run(name: str, config_path: str) -> int:
    clock = RunConfig.load(config_path).clock
    rt = NodeRuntime(name, config_path, speaks_for=clock)
    scenario = rt.scenario
    graph = scenario.graph
    task_cls = graph.task_class(clock)
    readers = readers_of(rt.config, scenario, clock)
    periods = sorted({p for ps in readers.values() for p in ps})
    step_ticks = math.gcd(*periods) if periods else 1
    n_ticks = rt.config.end_tick
    n_steps = -(-n_ticks // step_ticks)
    period_ns = step_ticks * 1_000_000_000 // scenario.tick_hz
    sample_period = min(readers.get("sample", [0]) or [0])
    n_samples = -(-n_ticks // sample_period) if sample_period else 0
    sample_sent_ns = np.zeros(n_samples, dtype=np.int64)  # when each reader release's sample went out

    session = rt.open_transport()
    clock_task = task_cls(scenario, graph[clock])
    receivers = {}
    for input_name in due_inputs(rt.config, scenario, clock, clock_task):
        receivers[input_name] = receiver = CommandReceiver(rt)
        session.declare_subscriber(rt.topics.output(graph[clock].inputs[input_name], "command"), receiver)
    publishers = {signal: session.declare_publisher(rt.topics.output(clock, signal), express=True) for signal in readers}
    rt.publish_recording(publishers, records=False)
    # Warm-up traffic (tick -1): the transport allocates its buffers on the first message of
    # each size, a 6 ms step when that happened inside the loop.
    warm = SharedColumns(clock_columns(task_cls), max(periods or [1]) + 1)
    for signal, ps in readers.items():
        message = task_cls.output_from_columns(signal, warm.columns, ps[0], ps[0])
        publishers[signal].put(encode(signal, message._replace(tick=-1), rt.key))
    rt.go_realtime()
    t0_ns = rt.ready_and_wait_start()
    # The clock task created its columns before it was ready, and every node was ready before the start.
    shared = SharedColumns(clock_columns(task_cls), n_ticks, rt.config.columns_path(clock), create=False)
    columns = shared.columns
    for input_name, (rate, steps) in due_inputs(rt.config, scenario, clock, clock_task).items():
        receivers[input_name].slots = CommandSlots(rt.config.slots_path(clock, input_name), steps, rate.period_ticks)

    loop = rt.loop = FixedRateLoop(t0_ns, period_ns, n_steps, offset_ns=rt.settings.offset_us * 1000, policy="catch_up")
    for j, _release, wake in loop.steps():
        tick = j * step_ticks
        while shared.rows_written <= tick and not loop.stop_requested:
            time.sleep(POLL_S)
        if loop.stop_requested:
            break
        work_start = time.monotonic_ns()
        for signal, ps in readers.items():
            for period in ps:
                if tick % period == 0:
                    publishers[signal].put(encode(signal, task_cls.output_from_columns(signal, columns, tick, period), rt.key))
                    if signal == "sample" and period == sample_period:
                        sample_sent_ns[tick // period] = time.monotonic_ns()
                    break  # one message a tick per key: its readers take it each at their own releases
        rt.heartbeat.beat(rt.index, j + 1)
        loop.finished(j, wake, work_start)

    # The command answering the last sample comes up to a period after it: keep receiving
    # until the loops are over (finish waits so too, but the arrays are taken now).
    rt.wait_for_the_other_loops()
    arrays = {**{f"timing_{k}": v for k, v in loop.log.arrays().items()}, "sample_sent_ns": sample_sent_ns}
    for input_name, receiver in receivers.items():
        arrays[f"{input_name}_arrived_ns"] = receiver.slots.written_ns() if receiver.slots else np.zeros(0, np.int64)
    rt.finish(arrays, {"steps": loop.log.steps_run,
                       "unplaced_commands": sum(r.unplaced for r in receivers.values())})  # fmt: skip
    return 0

