"""The DMDc as a real-time process: a 10 Hz loop around `DmdcTask.step`.

Step i is released at t0 + offset + i*100 ms and processes every frame that has arrived
up to tick 100i, in order, waiting for the frame of tick 100i itself: unlike the MPC it
must not lose a frame, since each holds 100 ms of training data (overrun policy
"catch_up"). A discovered model is published at once; it takes effect at the MPC release
at its effective tick.
"""

from __future__ import annotations

import time

import numpy as np

from dmdc_node.task import DmdcTask
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.mailbox import Mailbox
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.records import BatchPublisher
from rt_target.core.signals import DmdcFrame
from rt_target.transport.wire import KIND_FRAME, encode_model


def warm_up(task: DmdcTask, scenario, pub_model, key: bytes) -> None:
    """A throwaway discovery before memory is locked: the first one imports and allocates
    (150 ms when it happened inside the loop). The frames come from a quick in-process
    run of the plant over the training phase (open loop, so any controller gives them)."""
    from rt_target.sim.lockstep import simulate

    trace = simulate(scenario, "classic", end_tick=scenario.training_end_tick + 1).trace
    state = task.initial_state()
    period = scenario.dmdc_period_ticks
    for tick in range(0, scenario.training_end_tick + 1, period):
        rows = trace.measurement[max(0, tick - period + 1) : tick + 1]
        state, update = task.step(state, DmdcFrame(tick, 0, rows))
        if update is not None:
            pub_model.put(encode_model(update._replace(effective_tick=-1), key))  # warm-up traffic
            return


def run(config_path: str) -> int:
    rt = NodeRuntime("dmdc", config_path)
    scenario = rt.scenario
    task = DmdcTask(scenario)
    period_ticks = scenario.dmdc_period_ticks
    n_steps, period_ns = rt.task_timing(period_ticks)

    session = rt.open_transport()
    pub_model = session.declare_publisher(rt.topics.model, express=True)
    frames = Mailbox(session.declare_subscriber(rt.topics.frame), rt.decode, KIND_FRAME)
    pub_record, _ = rt.publish_recording({"model": pub_model})
    warm_up(task, scenario, pub_model, rt.key)
    rt.go_realtime()
    t0_ns = rt.ready_and_wait_start()

    loop = rt.loop = FixedRateLoop(t0_ns, period_ns, n_steps, offset_ns=rt.settings.offset_us * 1000, policy="catch_up")
    state = task.initial_state()
    missing_frames: list[int] = []
    published: list[tuple[int, int]] = []
    frames_per_step = np.zeros(n_steps, dtype=np.int64)
    published_at = np.zeros(n_steps, dtype=bool)

    def columns(a, b):  # records.COLUMNS["dmdc"] order
        t = loop.log
        return [t.ran[a:b], t.release_ns[a:b], t.wake_ns[a:b], t.start_ns[a:b], t.end_ns[a:b],
                frames_per_step[a:b], published_at[a:b]]  # fmt: skip

    records = BatchPublisher("dmdc", pub_record, columns, every=1, key=rt.key)
    lose = set(rt.config.faults.get("lose_frames", ()))
    for i, release, wake in loop.steps():
        tick = i * period_ticks
        due = frames.take_all_until(tick - 1)
        last = frames.take(tick, release + period_ns - 1_000_000, lambda: loop.stop_requested)
        if lose:  # injected faults (tools/faults.py): these frames are lost in transport
            due = [f for f in due if f.tick not in lose]
            last = None if last is not None and last.tick in lose else last
        work_start = time.monotonic_ns()
        records.maybe_publish(i)
        if last is None:
            missing_frames.append(tick)
            rt.event("missing_frame", tick, step=i)
        arrived = due + ([last] if last is not None else [])
        frames_per_step[i] = len(arrived)
        for frame in arrived:
            state, update = task.step(state, frame)
            if update is not None:
                pub_model.put(encode_model(update, rt.key))
                published.append((update.step, update.effective_tick))
                published_at[i] = True
                rt.event("model_published", frame.tick, step=update.step, effective_tick=update.effective_tick,
                         mode_error_pct=update.report.get("mode_error_pct"))  # fmt: skip
            elif frame.tick == scenario.training_end_tick:
                report = task.report(state) or {}
                rt.event("identification_refused", frame.tick, error=report.get("error"))
        rt.heartbeat.beat(rt.index, i + 1)
        loop.finished(i, wake, work_start)

    records.publish(loop.log.steps_run)
    arrays = {**{f"timing_{k}": v for k, v in loop.log.arrays().items()},
              "missing_frame_ticks": np.array(missing_frames, dtype=np.int64)}  # fmt: skip
    rt.finish(arrays, {"missing_frames": len(missing_frames), "models_published": published,
                       "first_missing_frame_tick": missing_frames[0] if missing_frames else None,
                       "identification": task.report(state)})  # fmt: skip
    return 0
