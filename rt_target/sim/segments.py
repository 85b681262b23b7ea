"""The lockstep simulator in segments: run to a tick, keep a checkpoint, resume from it.

Why: every case of the study shares its first 50 s. The open-loop excitation does not
depend on the controller, so the plant is simulated once per (noise, seed); each method's
DMDc and MPC then replay the recorded plant ticks (no plant stepping: ~0.2 s instead of
0.8 s), and only the 20 s control phase is simulated per case. The margins resume the
same checkpoint many times with a gain or delay at an actuator input.

The per-tick data flow is exactly `rt_target.sim.lockstep.simulate`'s (tests check that a
segmented run equals it bit for bit). Task states are immutable, so a checkpoint can be
resumed any number of times; the MPC's Clarabel solver is reused, which is deterministic
(every solve overwrites q and b, and Clarabel has no warm start).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

from rt_target.core.rate_transition import MeasurementFrame, RateTransition
from rt_target.core.signals import DmdcFrame, MpcSample
from plant_node.trace import Trace, TraceBuilder


@dataclass(frozen=True)
class Checkpoint:
    """Everything the lockstep carries from one tick to the next, before tick `tick`."""

    tick: int
    plant: object  # PlantTaskState
    dmdc: object | None  # DmdcState
    mpc: object | None  # MpcState
    open_frame: tuple  # (tick, measurement row) pushed into the DMDc frame not yet handed over
    due_commands: tuple  # (effective tick, command) not yet applied
    pending_models: tuple  # ModelUpdates not yet taken by the MPC
    model_updates: tuple = ()  # every ModelUpdate published so far
    mpc_commands: tuple = ()  # every MpcCommand so far


@dataclass
class Segment:
    """What one `advance` produced: the checkpoint after it and the plant ticks it ran."""

    checkpoint: Checkpoint
    records: list = field(default_factory=list)  # PlantTick per tick, in order
    stopped_early: str | None = None  # why `watch` ended the segment, if it did


class SegmentedLockstep:
    """One run's tasks (plant, DMDc or None, MPC or None), stepped a segment at a time."""

    def __init__(self, scenario, plant_task, dmdc_task=None, mpc_task=None):
        self.scenario = scenario
        self.plant_task, self.dmdc_task, self.mpc_task = plant_task, dmdc_task, mpc_task
        self.mpc_rt = RateTransition(scenario.mpc_period_ticks)
        self.dmdc_period = scenario.dmdc_period_ticks

    def start(self) -> Checkpoint:
        return Checkpoint(
            0,
            self.plant_task.initial_state(),
            self.dmdc_task.initial_state() if self.dmdc_task else None,
            self.mpc_task.initial_state() if self.mpc_task else None,
            (),
            (),
            (),
        )

    def advance(
        self,
        cp: Checkpoint,
        end_tick: int,
        replay: list | None = None,
        watch: Callable[[object], str | None] | None = None,
        watch_every: int = 100,
    ) -> Segment:
        """Run ticks cp.tick .. end_tick - 1. With `replay` (the PlantTicks of an earlier run
        of the same plant, indexed by tick), the plant is not stepped: its recorded ticks go
        to the DMDc and MPC as they were, which is valid before the control phase only (no
        controller acts yet); the checkpoint's plant state is then None (`with_plant_state`).
        `watch(record)`, called every `watch_every` ticks, may return a reason to stop."""
        if replay is not None and end_tick > self.scenario.control_start_tick:
            raise ValueError(f"end_tick {end_tick}: a replay is valid only before the control phase "
                             f"(tick {self.scenario.control_start_tick})")  # fmt: skip
        plant_state, dmdc_state, mpc_state = cp.plant, cp.dmdc, cp.mpc
        frames = MeasurementFrame(self.dmdc_period, 6)
        for tick, row in cp.open_frame:
            frames.push(tick, row)
        due = dict(cp.due_commands)
        pending = list(cp.pending_models)
        updates, commands = list(cp.model_updates), list(cp.mpc_commands)
        records = []
        stopped = None
        for k in range(cp.tick, end_tick):
            if replay is not None:
                record = replay[k]
            else:
                plant_state, record = self.plant_task.step(plant_state, due.pop(k, None))
            records.append(record)
            if self.dmdc_task is not None:
                frame = frames.push(k, record.measurement)
                if frame is not None:
                    dmdc_state, update = self.dmdc_task.step(dmdc_state, DmdcFrame(k, record.phase, frame))
                    if update is not None:
                        pending.append(update)
                        updates.append(update)
            if self.mpc_task is not None and self.mpc_rt.is_release(k):
                model = None
                while pending and pending[0].effective_tick <= k:
                    model = pending.pop(0)
                sample = MpcSample(
                    k, record.phase, record.measurement.states, record.command, record.p_com, record.beta_com
                )
                mpc_state, command = self.mpc_task.step(mpc_state, sample, model)
                if command is not None:
                    due[command.effective_tick] = command.command
                    commands.append(command)
            if watch is not None and k % watch_every == 0:
                stopped = watch(record)
                if stopped:
                    break
        next_tick = cp.tick + len(records)
        checkpoint = Checkpoint(
            next_tick,
            None if replay is not None else plant_state,
            dmdc_state,
            mpc_state,
            self._open_frame(cp, records, next_tick),
            tuple(due.items()),
            tuple(pending),
            tuple(updates),
            tuple(commands),
        )
        return Segment(checkpoint, records, stopped)

    def _open_frame(self, cp: Checkpoint, records: list, next_tick: int) -> tuple:
        """The rows of the ticks after the last DMDc release, still to be handed over."""
        if self.dmdc_task is None:
            return ()
        last_release = (next_tick - 1) // self.dmdc_period * self.dmdc_period
        earlier = tuple((t, row) for t, row in cp.open_frame if t > last_release)
        recent = tuple((r.tick, tuple(r.measurement)) for r in records if r.tick > last_release)
        return earlier + recent


def with_plant_state(cp: Checkpoint, plant_state) -> Checkpoint:
    """A replayed checkpoint completed with the plant state of the run it replayed."""
    return replace(cp, plant=plant_state)


def build_trace(dt_s: float, *record_lists) -> Trace:
    """A Trace of the records of consecutive segments."""
    builder = TraceBuilder(dt_s)
    for records in record_lists:
        for record in records:
            builder.add(record)
    return builder.build()
