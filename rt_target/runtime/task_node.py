"""A task of the graph (the MPC, the DMDc, one of yours) as a real-time process: a loop
of one step a period around its `step`.

Step j is released at t0 + offset + j * period (the offset lets the clock task's sample or
frame of tick j*N arrive first; which tick is read and when the outputs act do not depend
on it). At each release the node takes its trigger input:
- a sample: the one of tick j*N, waited for until 200 us before the next release (it is
  useful until then); a step without it is not taken (counted missing, with an event);
- a frame: every frame that has arrived up to tick j*N, in order, waiting for the one of
  tick j*N itself until 1 ms before the next release: a task stepping on frames must not
  lose one, each holds a period of data (policy "catch_up" in the default graph).
For each trigger message it takes the newest value of each "latest" input now due (late
ones are still taken, and counted: rt_target.core.rate_transition.LatestInput), steps the
task, and publishes its outputs, each on its own key, tagged with its key. What the task
reports as events goes into the recording.
"""

from __future__ import annotations

import time

import numpy as np

from rt_target.core.phases import timed_phases
from rt_target.core.rate_transition import LatestInput, RateTransition
from rt_target.core.task_failure import TaskFailed, stepped
from rt_target.runtime.heartbeat import Heartbeat
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.mailbox import Mailbox
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.phase_timer import PhaseTimer
from rt_target.runtime.records import BatchPublisher, task_columns
from rt_target.transport.wire import SIGNAL_KINDS, encode

SAMPLE_MARGIN_NS = 200_000  # a sample is waited for until this long before the next release
FRAME_MARGIN_NS = 1_000_000  # a frame until this long
APPLIED_EVENTS = ("model",)  # the "latest" inputs whose every taking is an event (`<input>_applied`)


def is_read(config, graph, name: str, signal: str) -> bool:
    """Whether a running node takes `name`'s `signal` (the recorder records every output)."""
    if config.record:
        return True
    for other in config.task_nodes:
        cls, entry = graph.task_class(other), graph[other]
        if any(entry.inputs.get(i) == name and spec.signal == signal for i, spec in cls.inputs.items()):
            return True
    return False


def run(name: str, config_path: str) -> int:
    rt = NodeRuntime(name, config_path)
    scenario = rt.scenario
    graph = scenario.graph
    entry = graph[name]
    task = graph.task_class(name)(scenario, entry)
    rate = RateTransition(entry.period_ticks)
    n_steps, period_ns = rt.task_timing(entry.period_ticks)
    lose = set(rt.config.faults.get("lose_frames", ()))  # injected faults (tools/faults.py): lost in transport

    session = rt.open_transport()
    publishers = {out: session.declare_publisher(rt.topics.output(name, signal), express=True)
                  for out, signal in task.outputs.items()}  # fmt: skip
    trigger = next(n for n, spec in task.inputs.items() if spec.how == "trigger")
    trigger_signal = task.inputs[trigger].signal
    frames = trigger_signal == "frame"
    source = entry.inputs[trigger]
    mailbox = Mailbox(session.declare_subscriber(rt.topics.output(source, trigger_signal)), rt.decode,
                      SIGNAL_KINDS[trigger_signal], period_ticks=entry.period_ticks)  # fmt: skip
    latest = {}
    for input_name, spec in task.inputs.items():
        if spec.how == "latest" and entry.inputs.get(input_name):
            subscriber = session.declare_subscriber(rt.topics.output(entry.inputs[input_name], spec.signal))
            box = Mailbox(subscriber, rt.decode, SIGNAL_KINDS[spec.signal], lambda m: m.effective_tick)
            latest[input_name] = (box, LatestInput())
    # Wait for a subscriber only where the graph (or the recorder) has one: no early message is lost.
    read = {out: p for out, p in publishers.items() if is_read(rt.config, graph, name, task.outputs[out])}
    pub_record, _ = rt.publish_recording({f"{out} output": p for out, p in read.items()})

    # Warm up: a throwaway step of the task's own choosing before memory is locked (the first
    # ones import and allocate), and one message of each output as warm-up traffic (tick -1).
    warm = task.warm_up() if hasattr(task, "warm_up") else {}
    for out, message in (warm or {}).items():
        if message is not None and out in publishers:
            publishers[out].put(encode(task.outputs[out], message._replace(effective_tick=-1), rt.key))
    rt.go_realtime()
    t0_ns = rt.ready_and_wait_start()

    rehearsed = None  # the last step's inputs, its slower inputs left out (a model is taken once)

    def rehearse():
        if rehearsed is not None:
            timer.step = None  # a rehearsal's phases are booked to no step
            task.step(state, rehearsed)  # a step is state in, state out: dropping its result undoes it

    loop = rt.loop = FixedRateLoop(t0_ns, period_ns, n_steps, offset_ns=rt.settings.offset_us * 1000,
                                   policy=entry.policy, rehearse_ns=rt.settings.rehearse_us * 1000,
                                   rehearsal=rehearse if rt.settings.rehearse_us else None)  # fmt: skip
    # The task's timed phases (the MPC's solve), measured here and never seen by the task's results.
    timer = PhaseTimer(timed_phases(task), n_steps)
    if timer.phases:
        task.phase_timer = timer
    trigger_missing = np.zeros(n_steps, dtype=bool)
    published = np.zeros(n_steps, dtype=np.int32)
    missing: list[int] = []
    applied = {input_name: [] for input_name in latest}
    # A model is rare and changes the task that takes it: taking one is an event (a re-run
    # hands it over at that tick, rt_target.recording.replay). Another signal comes every
    # step of its writer (a monitor of the commands): taking it on time is no news, and
    # taking it late is still an event.
    told = {input_name: task.inputs[input_name].signal in APPLIED_EVENTS for input_name in latest}
    late = {input_name: [] for input_name in latest}
    outputs = {out: [] for out in task.outputs}

    def columns(a, b):  # records.task_columns order
        t = loop.log
        return [t.ran[a:b], t.release_ns[a:b], t.wake_ns[a:b], t.start_ns[a:b], t.end_ns[a:b],
                trigger_missing[a:b], published[a:b], t.cpu_ns[a:b], t.involuntary_switches[a:b],
                *timer.columns(a, b)]  # fmt: skip

    records = BatchPublisher(pub_record, columns, every=max(1, 100 // entry.period_ticks), key=rt.key,
                             layout=task_columns(timer.phases))  # fmt: skip
    state = task.initial_state()
    failure = None  # the step that failed, in a line
    margin = FRAME_MARGIN_NS if frames else SAMPLE_MARGIN_NS
    for j, release, wake in loop.steps():
        tick = rate.read_tick(j)
        earlier = mailbox.take_all_until(tick - 1) if frames else []
        last = mailbox.take(tick, release + period_ns - margin, lambda: loop.stop_requested)
        if lose:
            earlier = [m for m in earlier if m.tick not in lose]
            last = None if last is not None and last.tick in lose else last
        work_start = time.monotonic_ns()
        records.maybe_publish(j)
        timer.step = j
        if last is None:
            missing.append(tick)
            trigger_missing[j] = True
            rt.event(f"missing_{trigger_signal}", tick, step=j)
        for message in earlier + ([last] if last is not None else []):
            release_m = rate.release_at(message.tick)
            inputs = {"release": release_m, trigger: message}
            for input_name, (box, intake) in latest.items():
                for arrived in box.take_all_until(message.tick):
                    intake.offer(arrived)
                value, was_late = intake.take(message.tick)
                inputs[input_name] = value
                if value is not None:
                    applied[input_name].append((release_m.step, value.effective_tick))
                    if told[input_name]:
                        rt.event(f"{input_name}_applied", message.tick, step=release_m.step, source_step=value.step)
                    if was_late:
                        late[input_name].append((release_m.step, value.effective_tick))
                        rt.event(f"{input_name}_late", message.tick, step=release_m.step,
                                 effective_tick=value.effective_tick)  # fmt: skip
            try:
                state, produced = stepped(task, name, state, inputs)
            except TaskFailed as exc:  # the task's own code: the run ends, its files and summary are written
                failure = str(exc)
                rt.log(failure + (f"\n{exc.details}" if exc.details else ""))
                rt.event("task_failed", message.tick, step=release_m.step, what=failure)
                rt.tell_launcher({"failed": failure})
                break
            if loop.rehearsal is not None:
                rehearsed = {**inputs, **dict.fromkeys(latest)}
            for kind, event_tick, detail in produced.get("events", ()):
                rt.event(kind, event_tick, **detail)
            for out, value in produced.items():
                if out == "events" or value is None:
                    continue
                publishers[out].put(encode(task.outputs[out], value, rt.key))
                outputs[out].append((value.step, value.effective_tick))
                published[j] += 1
        rt.heartbeat.beat(rt.index, j + 1)
        loop.finished(j, wake, work_start)
        if failure:
            break
    # The loop is over: what follows (the last records' put, the task's report, the files)
    # is the node finishing, and is watched as such (WRITING_TIMEOUT_S), not as a loop that
    # must step every stall_s: an unpinned DMDc was once killed as hung more than a second
    # after its last step, on its way to its files.
    rt.heartbeat.set_phase(rt.index, Heartbeat.WRITING)
    records.publish(loop.log.steps_run and int(np.flatnonzero(loop.log.ran)[-1]) + 1)

    arrays = {**{f"timing_{k}": v for k, v in loop.log.arrays().items()},
              **timer.arrays(loop.log.arrays()["ran"].size),
              f"missing_{trigger_signal}_ticks": np.array(missing, dtype=np.int64)}  # fmt: skip
    summary = {f"missing_{trigger_signal}s": len(missing), f"stale_{trigger_signal}s": mailbox.stale,
               f"first_missing_{trigger_signal}_tick": missing[0] if missing else None,
               "report": _report(rt, task, state), "failure": failure}  # fmt: skip
    if loop.rehearsal is not None:
        summary["rehearsals"], summary["rehearsals_late"] = loop.rehearsals, loop.rehearsals_late
    for input_name in latest:
        summary[f"{input_name}s_applied"], summary[f"late_{input_name}s"] = applied[input_name], late[input_name]
    for out in task.outputs:
        summary[f"{out}s_published"] = outputs[out]
    rt.finish(arrays, summary)
    return 1 if failure else 0


def _report(rt, task, state):
    """The task's report of its last state; None, said in its log, when its code fails."""
    try:
        return task.report(state)
    except Exception as exc:  # noqa: BLE001 - the task's own code; the run's files come first
        rt.log(f"its report failed: {type(exc).__name__}: {exc}")
        return None
