"""The plant as a real-time process: a 1 kHz loop around `PlantTask.step`.

Per tick k: at an MPC effective tick, take the command due at k from the command slots
(none there is a miss, and the last command is held; one that lands in its slot later is
counted late and never applied out of turn), step the plant, and write the tick's rows
into the record columns (one compiled call where built: plant_node.compiled_tick). The
loop makes no transport call: the plant's I/O process (plant_node.io_process), on another
CPU, puts the MPC samples and DMDc frames it reads from those columns on zenoh, and writes
the commands it receives into the slots.
"""

from __future__ import annotations

import numpy as np

from plant_node.compiled_tick import compiled_tick_for
from plant_node.plant import COMPILED_STEP_MISSING
from plant_node.task import PlantTask
from rt_target.runtime.command_slots import CommandSlots
from rt_target.runtime.loop import FixedRateLoop
from rt_target.runtime.node import NodeRuntime
from rt_target.core.rate_transition import RateTransition
from rt_target.runtime.shared_columns import SharedColumns


class PlantLog:
    """Every tick's record, preallocated (about 0.2 KB a tick), in the record columns
    (`records.COLUMNS["plant"]`) that the plant's I/O process and the recorder read."""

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


class CommandIntake:
    """The MPC command the plant applies at each tick, from the command slots.

    At an MPC effective tick from the control phase on, the command due then is applied;
    none there is a miss (the last command is held). A missing command that lands in its
    slot later, within LATE_WINDOW_TICKS, is counted late, and never applied out of turn.
    """

    LATE_WINDOW_TICKS = 1000

    def __init__(self, slots: CommandSlots, period_ticks: int, control_start_tick: int):
        self.slots, self.period_ticks, self.control_start = slots, period_ticks, control_start_tick
        self.missing: list[int] = []
        self.late: list[int] = []
        self._unanswered: list[int] = []

    def at(self, tick: int) -> tuple[tuple[float, float] | None, list[int]]:
        """(the command due at `tick` or None, the ticks whose command was found to have come late)."""
        if tick % self.period_ticks:
            return None, []
        command = self.slots.take(tick)
        came_late = []
        if self._unanswered:
            came_late = [t for t in self._unanswered if self.slots.take(t) is not None]
            self.late += came_late
            self._unanswered = [t for t in self._unanswered
                                if t not in came_late and t > tick - self.LATE_WINDOW_TICKS]  # fmt: skip
        if command is None and tick >= self.control_start:
            self.missing.append(tick)
            self._unanswered.append(tick)
        return command, came_late


def run(config_path: str) -> int:
    rt = NodeRuntime("plant", config_path)
    scenario = rt.scenario
    task = PlantTask(scenario)
    uses_mpc = task.controller == "mpc"
    n_ticks = rt.config.end_tick
    mpc_rt = RateTransition(scenario.mpc_period_ticks)
    # The I/O process reads the samples and frames from these columns, the recorder the ticks.
    shared_path = rt.config.columns_path("plant") if rt.config.record or uses_mpc else None
    shared = SharedColumns("plant", n_ticks, shared_path)
    log = PlantLog(shared.columns)
    n_mpc = -(-n_ticks // scenario.mpc_period_ticks)
    if uses_mpc:
        slots = CommandSlots(rt.config.commands_path, n_mpc, scenario.mpc_period_ticks, create=True)
        intake = CommandIntake(slots, scenario.mpc_period_ticks, scenario.control_start_tick)

    rt.open_transport()
    rt.publish_recording({}, records=False)  # events only (rare: a miss): the ticks' records are the shared columns

    # The same flight either way, the Python tick only slower and more exposed to cold caches.
    compiled, python_because = compiled_tick_for(task, shared.columns, n_ticks)
    # Warm up before the clock starts and before memory is locked: first calls are slow.
    task.step(task.initial_state())
    report = rt.go_realtime()
    if compiled is not None:
        report["applied"].append("plant tick compiled")
    elif task.plant.implementation == "compiled":
        report["applied"].append("plant step compiled")
        report["not_applied"].append(f"compiled plant tick ({python_because}; the Python tick runs)")
    else:
        report["not_applied"].append(f"compiled plant step ({COMPILED_STEP_MISSING}; the Python step runs)")
    t0_ns = rt.ready_and_wait_start()

    loop = rt.loop = FixedRateLoop(t0_ns, 1_000_000_000 // scenario.rates.plant_hz, n_ticks,
                                   spin_ns=rt.settings.spin_us * 1000, policy="catch_up",
                                   timing_columns=shared.columns)  # fmt: skip
    state = task.initial_state()
    supervision = state.supervision
    control_start = scenario.control_start_tick
    departure = None
    classic = False  # the classical law flies (a reversion): decided at the MPC's effective ticks
    for k, _release, wake in loop.steps():
        mpc_command = None
        if uses_mpc and mpc_rt.is_release(k):
            missed = len(intake.missing)
            mpc_command, came_late = intake.at(k)
            for due in came_late:
                rt.event("late_command", k, due_tick=due)
            if len(intake.missing) > missed:
                rt.event("missing_command", k, detail="no MPC command due at this tick: the last one is held")
            if compiled is not None and k >= control_start:
                before = supervision
                supervision, mpc_command, classic = task.supervise(supervision, k, mpc_command)
                if supervision is not before:
                    supervision_events(rt, before, supervision, k)
        shared.mark_complete(k)  # ticks before k: their timing is complete
        if compiled is not None:
            departed = compiled.tick(k, mpc_command, classic)  # PlantTask.step and PlantLog.add in one call
        else:
            before = state.supervision
            state, record = task.step(state, mpc_command)
            log.add(record)
            if state.supervision is not before:
                supervision = state.supervision
                supervision_events(rt, before, supervision, k)
            departed = state.departure is not None
        shared.mark_rows_written(k + 1)  # the I/O process may send this tick's sample or frame now
        rt.heartbeat.beat(rt.index, k + 1)
        loop.finished(k, wake)
        if departed:
            departure = (k, task.supervisor.departure(shared.columns["state"][k]) or "departed")
            rt.event("departure", k, why=departure[1])
            rt.tell_launcher({"departure": {"tick": k, "why": departure[1]}})
            break

    if compiled is not None:
        log.ticks = compiled.ticks
    shared.mark_complete(log.ticks)
    missing_ticks, late_ticks = (intake.missing, intake.late) if uses_mpc else ([], [])
    arrays = {**log.arrays(), **{f"timing_{k}": v for k, v in loop.log.arrays().items()},
              "missing_command_ticks": np.array(missing_ticks, dtype=np.int64),
              "late_command_ticks": np.array(late_ticks, dtype=np.int64)}  # fmt: skip
    first_miss = min(missing_ticks + late_ticks, default=None)
    rt.finish(arrays, {"ticks": log.ticks, "missing_commands": len(missing_ticks), "late_commands": len(late_ticks),
                       "first_command_miss_tick": first_miss, "supervision": supervision.to_dict(),
                       "departure": None if departure is None else list(departure)})  # fmt: skip
    return 0


def supervision_events(rt: NodeRuntime, before, after, tick: int) -> None:
    """The recording's events for what the plant's supervision did at `tick`."""
    if after.rejected > before.rejected:
        rt.event("rejected_command", tick, detail="an MPC command not finite or beyond an actuator limit: dropped")
    for reversion_tick, why in after.reversions[len(before.reversions):]:
        rt.event("reversion", reversion_tick, why=why)
    for reengaged in after.reengagements[len(before.reengagements):]:
        rt.event("reengaged", reengaged, detail="valid MPC commands again: the MPC flies")
