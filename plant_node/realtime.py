"""What the real-time runtime needs of the plant beyond the task interface: its rows as
columns, the messages built from them, and its tick behind one call.

The runtime keeps every tick's row in shared columns (rt_target.runtime.shared_columns),
which its I/O process reads to put the readers' samples and frames on the wire, and which
the recorder reads to record the ticks. `PlantTicker.tick` is one tick of the real-time
plant: the compiled tick where it is built (measurement, references, the supervision's
choice, row writes and the Heun step in one C call, plant_node/compiled_tick.py), else
`PlantTask.fly` and the row writes in Python; the same bytes either way
(tests/test_compiled_tick.py). Nothing here knows of clocks or transport.
"""

from __future__ import annotations

import numpy as np

from plant_node.compiled_tick import compiled_tick_for
from plant_node.plant import COMPILED_STEP_MISSING
from plant_node.trace import Trace
from rt_target.core.rate_transition import MeasurementFrame
from rt_target.core.signals import DmdcFrame, MpcSample



def sample_of(columns: dict[str, np.ndarray], tick: int) -> MpcSample:
    """A reader's sample of `tick` from the columns: what the plant's step recorded."""
    y = columns["measurement"][tick]
    command, reference = columns["command"][tick], columns["reference"][tick]
    return MpcSample(tick, int(columns["phase"][tick]), (float(y[0]), float(y[1]), float(y[2]), float(y[3])),
                     (float(command[0]), float(command[1])), float(reference[0]), float(reference[1]))  # fmt: skip


def frame_of(columns: dict[str, np.ndarray], tick: int, period_ticks: int) -> DmdcFrame:
    """The frame of release `tick`: the measurements of ticks (tick - N, tick], those of tick
    0 alone at tick 0 (rt_target.core.rate_transition.MeasurementFrame)."""
    first, stop = MeasurementFrame.window(tick, period_ticks)
    return DmdcFrame(tick, int(columns["phase"][tick]), np.array(columns["measurement"][first:stop]))


def trace_of(columns: dict[str, np.ndarray], dt_s: float) -> Trace:
    """The run's time series from the plant's columns (or the arrays it logged)."""
    n = columns["state"].shape[0]
    return Trace(dt_s, np.arange(n, dtype=np.int64), columns["phase"], columns["state"], columns["measurement"],
                 columns["command"], columns["reference"][:, 0], columns["reference"][:, 1])  # fmt: skip


class PlantLog:
    """Every tick's record written into the columns."""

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


class PlantTicker:
    """The real-time plant's ticks: `tick(k, inputs)` flies tick k and writes its row; it
    returns True when the state at k had departed. `events` collects what the plant's
    supervision did (rejected commands, reversions, hand-backs) as (kind, tick, detail)."""

    def __init__(self, task, columns: dict[str, np.ndarray], n_ticks: int):
        self.task = task
        self.columns = columns
        self.compiled, why = compiled_tick_for(task, columns, n_ticks)
        if self.compiled is not None:
            self.how, self.not_applied = "plant tick compiled", None
        elif task.plant.implementation == "compiled":
            self.how, self.not_applied = "plant step compiled", f"compiled plant tick ({why}; the Python tick runs)"
        else:
            why = COMPILED_STEP_MISSING or "the plant's own step is Python"
            self.how, self.not_applied = None, f"compiled plant step ({why}; the Python step runs)"
        self.log = PlantLog(columns)
        self.state = task.initial_state()
        self.supervision = self.state.supervision
        self.classic = False  # the classical law flies (a reversion): decided at the controller's effective ticks
        self.departure = None
        self.events: list = []
        self._supervised = not task.classic
        self._control_start = task.scenario.control_start_tick
        self._period = task.command_period_ticks

    def warm_up(self) -> None:
        """A first call costs far more than the others: make it before the clock starts."""
        self.task.fly(self.task.initial_state())

    def tick(self, k: int, inputs: dict) -> bool:
        command = inputs.get("command")
        if self.compiled is not None:
            if self._supervised and k >= self._control_start and k % self._period == 0:
                before = self.supervision
                self.supervision, command, self.classic = self.task.supervise(self.supervision, k, command)
                if self.supervision is not before:
                    self.events += supervision_events(before, self.supervision, k)
            departed = bool(self.compiled.tick(k, command, self.classic))
        else:
            before = self.state.supervision
            self.state, record = self.task.fly(self.state, command)
            self.log.add(record)
            if self.state.supervision is not before:
                self.supervision = self.state.supervision
                self.events += supervision_events(before, self.supervision, k)
            departed = self.state.departure is not None
        if departed and self.departure is None:
            self.departure = (k, self.task.supervisor.departure(self.columns["state"][k]) or "departed")
        return departed

    @property
    def ticks(self) -> int:
        return self.compiled.ticks if self.compiled is not None else self.log.ticks

    def report(self) -> dict:
        return {"supervision": self.supervision.to_dict(),
                "departure": None if self.departure is None else list(self.departure)}  # fmt: skip


def supervision_events(before, after, tick: int) -> list:
    """The recording's events for what the plant's supervision did at `tick`."""
    events = []
    if after.rejected > before.rejected:
        events.append(("rejected_command", tick, {"detail": "a command not finite or beyond an actuator limit: dropped"}))
    for reversion_tick, why in after.reversions[len(before.reversions):]:
        events.append(("reversion", reversion_tick, {"why": why}))
    for reengaged in after.reengagements[len(before.reengagements):]:
        events.append(("reengaged", reengaged, {"detail": "valid commands again: the controller flies"}))
    return events
