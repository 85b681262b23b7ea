"""The plant as a real-time process: a 1 kHz loop around `PlantTask.step`.

Per tick k: take the MPC commands that have arrived (one due at k is applied; one due
earlier is late and dropped; none due at an MPC effective tick is a miss and the last
command is held), step the plant, publish the MPC sample at MPC releases and the DMDc
frame of a DMDc release at the tick after it, and record the tick.
"""

from __future__ import annotations

import time

import numpy as np

from plant_node.plant import COMPILED_STEP_MISSING
from plant_node.task import PlantTask
from rt_target.loop import FixedRateLoop
from rt_target.node import NodeRuntime
from rt_target.rate_transition import MeasurementFrame, RateTransition
from rt_target.recording.shared_columns import SharedColumns
from rt_target.signals import DmdcFrame, MpcSample
from rt_target.wire import KIND_COMMAND, encode_frame, encode_sample


class PlantLog:
    """Every tick's record, preallocated (about 0.2 KB a tick), in the record columns
    (`records.COLUMNS["plant"]`) that the recorder reads where the run records."""

    def __init__(self, columns: dict[str, np.ndarray]):
        self.state, self.measurement, self.command = columns["state"], columns["measurement"], columns["command"]
        self.reference, self.phase, self.mpc_applied = columns["reference"], columns["phase"], columns["mpc_applied"]
        self.ticks = 0

    def add(self, r) -> None:
        k = r.tick
        self.state[k] = r.state
        self.measurement[k] = r.measurement
        self.command[k] = r.command
        self.reference[k] = (r.p_com, r.beta_com)
        self.phase[k] = r.phase
        self.mpc_applied[k] = r.mpc_command_applied
        self.ticks = k + 1

    def arrays(self) -> dict:
        n = self.ticks
        return {
            "state": self.state[:n], "measurement": self.measurement[:n], "command": self.command[:n],
            "reference": self.reference[:n], "phase": self.phase[:n], "mpc_applied": self.mpc_applied[:n],
        }  # fmt: skip


def run(config_path: str) -> int:
    rt = NodeRuntime("plant", config_path)
    scenario = rt.scenario
    task = PlantTask(scenario)
    uses_mpc = task.controller == "mpc"
    n_ticks = rt.config.end_tick
    mpc_rt = RateTransition(scenario.mpc_period_ticks)
    frames = MeasurementFrame(scenario.dmdc_period_ticks, 6)
    # Where the run records, the recorder reads the ticks from these columns as they complete.
    shared = SharedColumns("plant", n_ticks, rt.config.columns_path("plant") if rt.config.record else None)
    log = PlantLog(shared.columns)
    missing_ticks: list[int] = []
    # End-to-end delay, sample to command: when the plant sent the sample of each MPC
    # release, and when the command computed from it reached the plant (the drain at
    # the start of a tick; so within one plant period of its arrival).
    n_mpc = -(-n_ticks // scenario.mpc_period_ticks)
    sample_sent_ns = np.zeros(n_mpc, dtype=np.int64)
    command_seen_ns = np.zeros(n_mpc, dtype=np.int64)
    late_ticks: list[int] = []

    session = rt.open_transport()
    publishers = {}
    if uses_mpc:
        publishers["sample"] = session.declare_publisher(rt.topics.sample, express=True)
        publishers["frame"] = session.declare_publisher(rt.topics.frame, express=True)
    commands = session.declare_subscriber(rt.topics.command)
    rt.publish_recording(publishers, records=False)  # the ticks' records are the shared columns
    pub_sample, pub_frame = publishers.get("sample"), publishers.get("frame")

    # Warm up before the clock starts and before memory is locked: first calls are slow,
    # and the transport allocates its buffers on the first message of each size (a 6 ms
    # step when that happened inside the loop). Tick -1 marks warm-up traffic.
    _, warm = task.step(task.initial_state())
    if uses_mpc:
        pub_sample.put(encode_sample(MpcSample(-1, 0, warm.measurement.states, warm.command, 0.0, 0.0)))
        pub_frame.put(encode_frame(DmdcFrame(-1, 0, np.zeros((scenario.dmdc_period_ticks, 6)))))
    report = rt.go_realtime()
    if task.plant.implementation == "compiled":
        report["applied"].append("plant step compiled")
    else:  # the same flight, only slower and more exposed to cold caches
        report["not_applied"].append(f"compiled plant step ({COMPILED_STEP_MISSING}; the Python step runs)")
    t0_ns = rt.ready_and_wait_start()

    loop = rt.loop = FixedRateLoop(t0_ns, 1_000_000_000 // scenario.rates.plant_hz, n_ticks,
                                   spin_ns=rt.settings.spin_us * 1000, policy="catch_up",
                                   timing_columns=shared.columns)  # fmt: skip
    pending: dict[int, tuple[float, float]] = {}
    # The DMDc frame of release tick k is published at the start of tick k + 1, so that no
    # tick publishes two messages (k also publishes the MPC sample). Each publish costs the
    # tick 80-250 us (p50; more when the machine is busy) and overruns piled up on the
    # ticks that did two. The DMDc starts 2 ms after its release: the frame is there first.
    frame_due: DmdcFrame | None = None
    control_start = scenario.control_start_tick
    state = task.initial_state()
    for k, _release, wake in loop.steps():
        while (sample := commands.try_recv()) is not None:
            command = rt.decode(sample, KIND_COMMAND)
            if command is None or command.effective_tick < 0:  # dropped, or warm-up traffic
                continue
            if command.effective_tick < k:
                late_ticks.append(command.effective_tick)  # arrived after its tick: never applied out of turn
                rt.event("late_command", k, due_tick=command.effective_tick)
            else:
                pending[command.effective_tick] = command.command
                slot = command.effective_tick // scenario.mpc_period_ticks - 1
                if 0 <= slot < n_mpc:
                    command_seen_ns[slot] = time.monotonic_ns()
        mpc_command = pending.pop(k, None)
        if uses_mpc and mpc_command is None and k >= control_start and mpc_rt.is_release(k):
            missing_ticks.append(k)
            rt.event("missing_command", k, detail="no MPC command due at this tick: the last one is held")
        shared.mark_complete(k)  # ticks before k: their timing is complete
        if frame_due is not None:  # the DMDc frame of the last tick, a tick late (below)
            pub_frame.put(encode_frame(frame_due))
            frame_due = None
        state, record = task.step(state, mpc_command)
        log.add(record)
        if uses_mpc:
            if mpc_rt.is_release(k):
                pub_sample.put(encode_sample(MpcSample(
                    k, record.phase, record.measurement.states, record.command, record.p_com, record.beta_com)))  # fmt: skip
                sample_sent_ns[k // scenario.mpc_period_ticks] = time.monotonic_ns()
            frame = frames.push(k, record.measurement)
            if frame is not None:
                frame_due = DmdcFrame(k, record.phase, frame)
        rt.heartbeat.beat(rt.index, k + 1)
        loop.finished(k, wake)

    shared.mark_complete(log.ticks)
    if frame_due is not None:  # released at the last tick
        pub_frame.put(encode_frame(frame_due))
    arrays = {**log.arrays(), **{f"timing_{k}": v for k, v in loop.log.arrays().items()},
              "missing_command_ticks": np.array(missing_ticks, dtype=np.int64),
              "late_command_ticks": np.array(late_ticks, dtype=np.int64),
              "sample_sent_ns": sample_sent_ns, "command_seen_ns": command_seen_ns}  # fmt: skip
    first_miss = min(missing_ticks + late_ticks, default=None)
    rt.finish(arrays, {"ticks": log.ticks, "missing_commands": len(missing_ticks), "late_commands": len(late_ticks),
                       "first_command_miss_tick": first_miss})  # fmt: skip
    return 0
