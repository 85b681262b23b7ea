"""What the lockstep engine needs of the plant beyond the task interface: its ticks in
batches, flown by the compiled tick, and their rows as columns.

The engine (rt_target/sim/engine.py) steps `PlantTask.step` one tick at a time, a Python
tick of some 15-30 us, unless the plant offers it batches: `lockstep_ticks` hands it a
`CompiledTicks`, which flies every tick up to the next one at which a command could be due
(the MPC's period, 10 ticks) in one compiled call (plant_node/compiled_tick.py) and keeps
the rows in columns (`TickRows`), from which the engine builds the readers' samples and
frames and the run's trace. The supervision of the controller's commands
stays the Python code's, at the controller's effective ticks, as in the real-time plant
(plant_node/realtime.py). Either way the run is the same, bit for bit
(tests/test_lockstep_compiled.py); the Python tick stays the definition and the fallback.
"""

from __future__ import annotations

import numpy as np

from plant_node.claw import ClawState
from plant_node.compiled_tick import compiled_tick_for
from plant_node.plant import Measurement
from plant_node.task import RECORD_COLUMNS, PlantTask, PlantTaskState, PlantTick
from plant_node.trace import Trace
from rt_target.core.signals import MpcSample


class TickRows:
    """The plant's rows of ticks `first` .. `first + len - 1` as columns (row i: tick first + i).

    A sequence of `PlantTick` records where one is wanted (one is built per index), and
    what the engine reads its samples, frames and traces from without building any."""

    def __init__(self, columns: dict[str, np.ndarray], first: int, count: int, dt_s: float):
        self.columns, self.first, self.count, self.dt_s = columns, first, count, dt_s

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, i: int) -> PlantTick:
        if not -self.count <= i < self.count:
            raise IndexError(f"row {i} of {self.count}")
        return self.record(self.first + i % self.count)

    def __iter__(self):
        return (self.record(k) for k in range(self.first, self.first + self.count))

    def record(self, tick: int) -> PlantTick:
        """The `PlantTick` the Python tick returns for `tick`."""
        i = tick - self.first
        c = self.columns
        command, reference = c["command"][i].tolist(), c["reference"][i].tolist()
        return PlantTick(tick, tick * self.dt_s, int(c["phase"][i]), tuple(c["state"][i].tolist()),
                         Measurement(*c["measurement"][i].tolist()), (command[0], command[1]), reference[0],
                         reference[1], bool(c["mpc_applied"][i]))  # fmt: skip

    def sample(self, tick: int) -> MpcSample:
        """`PlantTask.sample` of the tick's record."""
        i = tick - self.first
        c = self.columns
        y, command, reference = c["measurement"][i].tolist(), c["command"][i].tolist(), c["reference"][i].tolist()
        return MpcSample(tick, int(c["phase"][i]), (y[0], y[1], y[2], y[3]), (command[0], command[1]), reference[0],
                         reference[1])  # fmt: skip

    def phase(self, tick: int) -> int:
        return int(self.columns["phase"][tick - self.first])

    def frame_rows(self, first: int, stop: int) -> np.ndarray:
        """The `frame_row`s (the measurements) of ticks [first, stop), a copy."""
        return np.array(self.columns["measurement"][first - self.first : stop - self.first])

    def upto(self, stop: int) -> "TickRows":
        """The rows of the ticks before `stop` (sharing the columns)."""
        return TickRows(self.columns, self.first, max(0, min(self.count, stop - self.first)), self.dt_s)

    def between(self, first: int, stop: int) -> "TickRows":
        """The rows of ticks [first, stop) (sharing the columns)."""
        lo = max(first, self.first) - self.first
        hi = max(lo, min(stop - self.first, self.count))
        return TickRows({name: a[lo:hi] for name, a in self.columns.items()}, self.first + lo, hi - lo, self.dt_s)

    def __add__(self, other: "TickRows") -> "TickRows":
        return self.join([self, other])

    @staticmethod
    def join(parts: list["TickRows"]) -> "TickRows":
        """Consecutive rows as one."""
        for a, b in zip(parts, parts[1:]):
            if b.first != a.first + a.count:
                raise ValueError(f"rows from tick {b.first} do not follow rows ending at tick {a.first + a.count}")
        columns = {name: np.concatenate([p.columns[name][: p.count] for p in parts]) for name in parts[0].columns}
        return TickRows(columns, parts[0].first, sum(p.count for p in parts), parts[0].dt_s)

    def trace(self) -> Trace:
        """`PlantTask.trace` of these records: the same arrays, the same bytes."""
        c = {name: a[: self.count] for name, a in self.columns.items()}
        return Trace(self.dt_s, np.arange(self.first, self.first + self.count, dtype=np.int64),
                     c["phase"].astype(np.int8), np.array(c["state"], dtype=float), np.array(c["measurement"], dtype=float),
                     np.array(c["command"], dtype=float), np.array(c["reference"][:, 0]), np.array(c["reference"][:, 1]))  # fmt: skip


def empty_columns(n_ticks: int) -> dict[str, np.ndarray]:
    """Record columns for `n_ticks` rows, in private memory (each is written before it is read)."""
    return {name: np.empty((n_ticks, *shape), dtype=dtype) for name, dtype, shape in RECORD_COLUMNS}


class CompiledTicks:
    """The plant's ticks from a state up to a stop tick, in batches of compiled ticks.

    `run(k, stop, inputs)` flies ticks k .. stop - 1 with the inputs due at k (none due
    after it) and returns how many it flew: all of them, or up to the first whose state
    had departed (`departure` then says when and why, as `PlantTaskState.departure`)."""

    def __init__(self, task: PlantTask, state: PlantTaskState, stop_tick: int, compiled, columns):
        self.task, self.compiled, self.start = task, compiled, state
        self.rows = TickRows(columns, state.tick, stop_tick - state.tick, task.scenario.tick_s)
        self.supervision = state.supervision
        self.departure = state.departure
        self._supervised = not task.classic
        self._classic = self._supervised and task.supervisor.flies_classic(state.supervision)
        self._control_start = task.scenario.control_start_tick
        self._period = task.command_period_ticks
        # The controller's first effective tick of the control phase: the first the supervision takes.
        self._first_taken = -(-self._control_start // self._period) * self._period

    def run(self, k: int, stop: int, inputs: dict) -> int:
        if self.departure is not None:  # a departed flight flies one more tick, as the Python loop does
            stop = k + 1
        command = inputs.get("command") if inputs else None
        start = k
        period = self._period
        while k < stop:
            end, taken = stop, None
            if self._supervised:
                # The supervision decides at the controller's effective ticks of the control
                # phase (PlantTask.supervise): a batch ends before the next one.
                if k >= self._first_taken and k % period == 0:
                    self.supervision, taken, self._classic = self.task.supervise(
                        self.supervision, k, command if k == start else None)
                end = min(stop, max(self._first_taken, (k // period + 1) * period))
            flown, departed = self.compiled.run(k, end, taken, self._classic)
            k += flown
            if departed:
                if self.departure is None:
                    why = self.task.supervisor.departure(self.rows.columns["state"][k - 1 - self.rows.first].tolist())
                    self.departure = (k - 1, why)
                break
        return k - start

    def state(self) -> PlantTaskState:
        """The task's state before the next tick, as the Python tick leaves it."""
        values = self.compiled.state()
        history = self.compiled.line() if self.task.actuator_offset is not None else self.start.offset_history
        return PlantTaskState(self.compiled.ticks, tuple(values[:16]), ClawState(values[16], values[17]),
                              (values[18], values[19]), history, self.supervision, self.departure)  # fmt: skip


def lockstep_ticks(task: PlantTask, state: PlantTaskState, stop_tick: int):
    """(`CompiledTicks` from `state` to `stop_tick`, "") or (None, why the Python tick runs)."""
    columns = empty_columns(stop_tick - state.tick)
    compiled, why = compiled_tick_for(task, columns, stop_tick, state)
    if compiled is None:
        return None, why
    return CompiledTicks(task, state, stop_tick, compiled, columns), ""
