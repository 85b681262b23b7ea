"""The task interface: what a task of the target is, whoever schedules it.

A task is a deterministic step component, as a system is in Drake: explicit state in,
state out, no clocks, no sockets. Two schedulers drive the same tasks, the lockstep engine
(rt_target.sim.engine) and the real-time runtime (rt_target.runtime); the rate transitions
between them (rt_target.core.rate_transition) alone say which tick a task reads and when
its outputs take effect. So a real-time run that misses nothing is its simulation, bit for
bit. Which tasks run, at what rate, on which CPU, and where each input comes from is the
task graph's business (rt_target.config.graph; data: the scenario's [tasks.*] tables).

A task declares
- `name`, `period_ticks` (its period in ticks of the graph's clock task, from its entry);
- `inputs`: input name -> `Input(signal, how)`, and `outputs`: output name -> signal;
- `config_table`: the scenario table that configures it (None: none), which its class
  parses with `parse_config(reader)` (one-line errors naming the key, as every table's);
and implements
- `initial_state()`;
- `step(state, inputs) -> (state, outputs)`: `inputs` maps each input name to its value
  for this step (None where nothing is due) and "release" to the step's `Release`;
  `outputs` maps output names to values (None: nothing this step); an optional "events"
  entry lists (kind, tick, detail dict) for the recording;
- `report(state) -> dict | None`: JSON-ready figures of a run.

Signals (rt_target.core.signals):
- "sample": the clock task's measurement row at a reader's release tick (sample and hold);
- "frame": the clock task's rows since the reader's previous release;
- "command": a controller's surface command (da, dr);
- "model": an identifier's discrete model of the aircraft.

How an input is read (`Input.how`):
- "trigger": the task steps on it, once per sample or frame of its release tick; a step
  whose trigger did not come does not run (its state is left alone).
- "latest": the newest value whose effective tick is at or before the step's read tick.
- "due": the value due at exactly this tick (the clock task's commands), else None: the
  task holds what it had.

The clock task is the graph's fastest task (period 1 tick): the aircraft, whose rows the
others read. It implements `ClockTask` besides.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Protocol, runtime_checkable

SIGNALS = ("sample", "frame", "command", "model")
HOW = ("trigger", "latest", "due")


@dataclass(frozen=True)
class Input:
    signal: str
    how: str
    optional: bool = False  # may be left unconnected in the graph (its value is then always None)

    def __post_init__(self):
        if self.signal not in SIGNALS:
            raise ValueError(f"input signal {self.signal!r}: must be one of {', '.join(SIGNALS)}")
        if self.how not in HOW:
            raise ValueError(f"input how {self.how!r}: must be one of {', '.join(HOW)}")


@dataclass(frozen=True)
class Release:
    """One step of a task: its number, the tick it reads and the tick its outputs act at."""

    step: int
    tick: int
    effective_tick: int


@runtime_checkable
class Task(Protocol):
    name: str
    period_ticks: int
    inputs: Mapping[str, Input]
    outputs: Mapping[str, str]
    config_table: str | None

    def initial_state(self) -> Any: ...

    def step(self, state: Any, inputs: Mapping[str, Any]) -> tuple[Any, Mapping[str, Any]]: ...

    def report(self, state: Any) -> dict | None: ...


@runtime_checkable
class ClockTask(Task, Protocol):
    """The task whose period is the tick: every step's output is a `record` row.

    Its "sample" and "frame" outputs are derived from the rows by the rate transitions:
    `sample(record)` is the reader's value at its release tick, `frame_row(record)` one row
    of a frame, `phase(record)` the flight phase code both carry. `departure(state)` ends a
    run when it says why (None: flying on). The real-time runtime uses the rest of its
    contract (`rt_target.runtime.clock_node`, `plant_node/realtime.py`): its record columns, a compiled tick where it has
    one, and the messages built from the columns. The lockstep engine may use
    `lockstep_ticks(state, stop_tick)` where a clock task has it: (ticks, "") flying its
    ticks in batches, many a call, or (None, why not); rt_target.sim.engine
    says what the ticks and their rows provide."""

    def sample(self, record: Any) -> Any: ...

    def frame_row(self, record: Any) -> Any: ...

    def phase(self, record: Any) -> int: ...

    def departure(self, state: Any) -> str | None: ...


def is_clock(task: Any) -> bool:
    return isinstance(task, ClockTask) and getattr(task, "period_ticks", None) == 1


def entry_of(scenario, cls, entry=None):
    """The graph entry a task of class `cls` is built from: `entry` when given, else the
    graph's first entry of that class (what `Class(scenario)` means for a built-in task)."""
    if entry is not None:
        return entry
    graph = scenario.graph
    for candidate in graph.entries:
        if graph.task_class(candidate.name) is cls:
            return candidate
    raise ValueError(f"the scenario's graph has no task of class {cls.__name__}; give its entry")
