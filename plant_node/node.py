"""The plant as a real-time process: a 1 kHz loop around `PlantTask.step`.

Per tick k: take the MPC commands that have arrived (one due at k is applied; one due
earlier is late and dropped; none due at an MPC effective tick is a miss and the last
command is held), step the plant, and write the tick's rows into the record columns. The
plant publishes nothing itself: its outbox (plant_node.outbox), a process on another
CPU, reads the MPC samples and DMDc frames from those columns and puts them on zenoh.
"""

from __future__ import annotations

import time

import numpy as np

from plant_node.plant import COMPILED_STEP_MISSING
from plant_node.task import PlantTask
from rt_target.loop import FixedRateLoop
from rt_target.node import NodeRuntime
from rt_target.rate_transition import RateTransition
from rt_target.recording.shared_columns import SharedColumns
from rt_target.wire import KIND_COMMAND


class PlantLog:
    """Every tick's record, preallocated (about 0.2 KB a tick), in the record columns
    (`records.COLUMNS["plant"]`) that the outbox and the recorder read."""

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
    # The outbox reads the samples and frames from these columns, the recorder the ticks.
    shared_path = rt.config.columns_path("plant") if rt.config.record or uses_mpc else None
    shared = SharedColumns("plant", n_ticks, shared_path)
    log = PlantLog(shared.columns)
    missing_ticks: list[int] = []
    # End-to-end delay, sample to command: when the command computed from the sample of
    # each MPC release reached the plant (the drain at the start of a tick; so within one
    # plant period of its arrival). The outbox keeps when it sent the sample.
    n_mpc = -(-n_ticks // scenario.mpc_period_ticks)
    command_seen_ns = np.zeros(n_mpc, dtype=np.int64)
    late_ticks: list[int] = []

    session = rt.open_transport()
    commands = session.declare_subscriber(rt.topics.command)
    rt.publish_recording({}, records=False)  # events only: the ticks' records are the shared columns

    # Warm up before the clock starts and before memory is locked: first calls are slow.
    task.step(task.initial_state())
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
        state, record = task.step(state, mpc_command)
        log.add(record)
        shared.mark_rows_written(k + 1)  # the outbox may send this tick's sample or frame now
        rt.heartbeat.beat(rt.index, k + 1)
        loop.finished(k, wake)

    shared.mark_complete(log.ticks)
    arrays = {**log.arrays(), **{f"timing_{k}": v for k, v in loop.log.arrays().items()},
              "missing_command_ticks": np.array(missing_ticks, dtype=np.int64),
              "late_command_ticks": np.array(late_ticks, dtype=np.int64),
              "command_seen_ns": command_seen_ns}  # fmt: skip
    first_miss = min(missing_ticks + late_ticks, default=None)
    rt.finish(arrays, {"ticks": log.ticks, "missing_commands": len(missing_ticks), "late_commands": len(late_ticks),
                       "first_command_miss_tick": first_miss})  # fmt: skip
    return 0
