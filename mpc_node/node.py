"""The MPC as a real-time process: a 100 Hz loop around `MpcTask.step`.

Step j is released at t0 + offset + j*10 ms (the offset, 1 ms by default, lets the plant's
sample of tick 10j arrive first; which tick is read and when the command acts do not
depend on it). It takes that sample and any model update now due, steps the MPC and
publishes the command, which the plant applies at tick 10j + 10. A model that comes late
is still taken, and counted (`model_intake`).
"""

from __future__ import annotations

import time

import numpy as np

from mpc_node.model_intake import ModelIntake
from mpc_node.task import MpcTask
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.mailbox import Mailbox
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.records import BatchPublisher
from rt_target.core.signals import MpcSample
from rt_target.transport.wire import KIND_MODEL, KIND_SAMPLE, encode_command


def run(config_path: str) -> int:
    rt = NodeRuntime("mpc", config_path)
    scenario = rt.scenario
    task = MpcTask(scenario)
    period_ticks = scenario.mpc_period_ticks
    n_steps, period_ns = rt.task_timing(period_ticks)

    session = rt.open_transport()
    pub_command = session.declare_publisher(rt.topics.command, express=True)
    samples = Mailbox(session.declare_subscriber(rt.topics.sample), rt.decode, KIND_SAMPLE)
    models = Mailbox(session.declare_subscriber(rt.topics.model), rt.decode, KIND_MODEL, lambda m: m.effective_tick)
    pub_record, _ = rt.publish_recording({"command": pub_command})

    # Warm up: one solve on the true model, thrown away, so that the first real solve
    # does not pay for loading and first-call costs.
    from plant_node.linearize import true_discrete_model
    from rt_target.core.signals import ModelUpdate

    warm_state = task.initial_state()
    warm_sample = MpcSample(scenario.control_start_tick, 2, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0)
    _, warm_command = task.step(warm_state, warm_sample, ModelUpdate(0, 0, true_discrete_model(scenario.mpc.ts_s), {}))
    if warm_command is not None:
        pub_command.put(encode_command(warm_command._replace(effective_tick=-1), rt.key))  # warm-up traffic
    rt.go_realtime()
    t0_ns = rt.ready_and_wait_start()

    loop = rt.loop = FixedRateLoop(t0_ns, period_ns, n_steps, offset_ns=rt.settings.offset_us * 1000, policy="skip")
    missing_samples: list[int] = []
    commands = np.zeros((n_steps, 2))
    has_command = np.zeros(n_steps, dtype=bool)
    sample_missing = np.zeros(n_steps, dtype=bool)
    fallback = np.zeros(n_steps, dtype=bool)
    fallbacks: list[int] = []

    def columns(a, b):  # records.COLUMNS["mpc"] order
        t = loop.log
        return [t.ran[a:b], t.release_ns[a:b], t.wake_ns[a:b], t.start_ns[a:b], t.end_ns[a:b],
                has_command[a:b], commands[a:b], fallback[a:b], sample_missing[a:b]]  # fmt: skip

    records = BatchPublisher("mpc", pub_record, columns, every=10, key=rt.key)
    state = task.initial_state()
    models_applied = []
    late_models = []
    intake = ModelIntake()
    for j, release, wake in loop.steps():
        read_tick = j * period_ticks
        # The sample may still be in flight; it is useful until the next release.
        sample = samples.take(read_tick, release + period_ns - 200_000, lambda: loop.stop_requested)
        work_start = time.monotonic_ns()
        intake.offer(models.take_all_until(read_tick))
        records.maybe_publish(j)
        if sample is None:
            missing_samples.append(read_tick)
            sample_missing[j] = True
            rt.event("missing_sample", read_tick, step=j)
        else:
            update, late = intake.take(read_tick)
            state, command = task.step(state, sample, update)
            if update is not None:
                models_applied.append((j, update.effective_tick))
                rt.event("model_applied", read_tick, step=j, dmdc_step=update.step, note=state.note)
                if late:
                    late_models.append((j, update.effective_tick))
                    rt.event("model_late", read_tick, step=j, effective_tick=update.effective_tick)
            if command is not None:
                pub_command.put(encode_command(command, rt.key))
                commands[j] = command.command
                has_command[j] = True
                if command.fallback:
                    fallbacks.append(j)
                    fallback[j] = True
                    rt.event("qp_fallback", read_tick, step=j, status=command.solve_status)
        rt.heartbeat.beat(rt.index, j + 1)
        loop.finished(j, wake, work_start)
    records.publish(loop.log.steps_run and int(np.flatnonzero(loop.log.ran)[-1]) + 1)

    arrays = {**{f"timing_{k}": v for k, v in loop.log.arrays().items()}, "commands": commands,
              "missing_sample_ticks": np.array(missing_samples, dtype=np.int64),
              "fallback_steps": np.array(fallbacks, dtype=np.int64)}  # fmt: skip
    rt.finish(arrays, {"missing_samples": len(missing_samples), "stale_samples": samples.stale,
                       "fallbacks": len(fallbacks), "models_applied": models_applied, "late_models": late_models,
                       "report": task.report(state)})  # fmt: skip
    return 0
