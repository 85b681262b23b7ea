"""The lockstep engine: every task of the graph in one process, in simulated time, as fast as it goes.

It is one of two schedulers of the same tasks (the other is the real-time runtime), and
the only one in simulated time: whole runs (`simulate`), runs in segments resumed from
checkpoints (the study shares one open-loop prefix between its cases and resumes one
checkpoint many times for its margins), and runs with tasks of one's own injected by name
(a given model in the identifier's place: `tasks={"dmdc": ...}`) are all an `Engine`.

Per tick k, in this order:
1. the clock task (the plant) steps with the inputs due at k (the controller's command
   that takes effect at k, if any): it measures y_k, applies u_k, advances x_k -> x_{k+1};
2. every other active task, in graph order, whose release is at k steps on its trigger:
   the clock task's sample of tick k, or the frame of ticks (k - N, k]; it takes the
   newest of each of its "latest" inputs effective by then (a model);
3. their outputs go where the graph sends them, effective one of their periods later
   (rt_target.core.rate_transition): a command to the clock task's due input, a model to
   its readers' latest inputs.
The real-time processes keep exactly this data flow, so with no deadline missed they
produce the same trajectories. A departure (the clock task's `departure`) ends the run at
its tick, as it ends a real-time run. Task states are immutable, so a checkpoint can be
resumed any number of times.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from rt_target.core.rate_transition import DueInput, LatestInput, MeasurementFrame, RateTransition
from rt_target.core.signals import DmdcFrame, due_value


@dataclass(frozen=True)
class Checkpoint:
    """Everything the engine carries from one tick to the next, before tick `tick`."""

    tick: int
    states: dict  # task name -> its state (the clock task's None in a replayed checkpoint)
    frames: dict  # reader name -> ((tick, row), ...): the rows of its frame not yet handed over
    due: dict  # clock input name -> ((effective tick, value), ...) not yet applied
    latest: dict  # (reader, input) -> messages not yet taken
    outputs: dict  # task name -> every output message so far
    events: tuple = ()  # (task, kind, tick, detail) the tasks reported

    def with_states(self, **states) -> "Checkpoint":
        return replace(self, states={**self.states, **states})


@dataclass
class Segment:
    """What one `advance` produced: the checkpoint after it and the clock task's rows it ran."""

    checkpoint: Checkpoint
    records: list = field(default_factory=list)
    stopped_early: str | None = None  # why `watch` ended the segment, if it did


@dataclass
class SimResult:
    scenario: object
    controller: str
    trace: object
    wall_s: float
    outputs: dict = field(default_factory=dict)  # task name -> its output messages
    reports: dict = field(default_factory=dict)  # task name -> its report
    clock: str = ""
    clock_state: object = None
    events: list = field(default_factory=list)

    @property
    def sim_s(self) -> float:
        return len(self.trace) * self.trace.dt_s

    def messages(self, signal: str) -> list:
        """Every output message of that signal, of whichever tasks wrote it, in order."""
        graph = self.scenario.graph
        return [m for name, msgs in self.outputs.items() if signal in graph.task_class(name).outputs.values()
                for m in msgs]  # fmt: skip

    @property
    def model_updates(self) -> list:
        return self.messages("model")

    @property
    def commands(self) -> list:
        return self.outputs.get(self.controller, [])

    @property
    def identification(self) -> dict | None:
        """The report of the task that writes the models (the identifier)."""
        writers = [n for n in self.outputs if "model" in self.scenario.graph.task_class(n).outputs.values()]
        return self.reports.get(writers[0]) if writers else None

    @property
    def controller_report(self) -> dict | None:
        return self.reports.get(self.controller)


@dataclass
class _Reader:
    name: str
    task: object
    rate: RateTransition
    trigger: str  # its trigger input's name
    frame: bool  # the trigger is a frame (else a sample)
    latest: tuple  # its "latest" inputs' names


class Engine:
    """The active tasks of a scenario's graph, stepped a segment at a time."""

    def __init__(self, scenario, tasks: dict | None = None):
        """`tasks`: task objects to use by name instead of building them from the graph."""
        self.scenario = scenario
        graph = scenario.graph
        injected = tasks or {}
        self.tasks = {e.name: injected[e.name] if e.name in injected else graph.task_class(e.name)(scenario, e)
                      for e in graph.active()}  # fmt: skip
        self.clock_name = graph.clock.name
        self.clock = self.tasks[self.clock_name]
        self.readers: list[_Reader] = []
        for entry in graph.others():
            task = self.tasks[entry.name]
            triggers = [n for n, spec in task.inputs.items() if spec.how == "trigger"]
            if len(triggers) != 1:
                raise ValueError(f"task {entry.name}: needs exactly one trigger input, has {triggers}")
            self.readers.append(_Reader(
                entry.name, task, RateTransition(entry.period_ticks), triggers[0],
                task.inputs[triggers[0]].signal == "frame",
                tuple(n for n, spec in task.inputs.items() if spec.how == "latest" and entry.inputs.get(n)),
            ))  # fmt: skip
        # Where each output goes: (writer, output) -> [(reader or clock, input name)].
        self.routes: dict[tuple[str, str], list[tuple[str, str]]] = {}
        for entry in graph.active():
            task = self.tasks[entry.name]
            for input_name, source in entry.inputs.items():
                if not source or source not in self.tasks or source == self.clock_name:
                    continue
                signal = task.inputs[input_name].signal
                for output, out_signal in self.tasks[source].outputs.items():
                    if out_signal == signal:
                        self.routes.setdefault((source, output), []).append((entry.name, input_name))
        clock_entry = graph.clock
        self.clock_due = tuple(n for n, spec in self.clock.inputs.items()
                               if spec.how == "due" and clock_entry.inputs.get(n) in self.tasks)  # fmt: skip
        self.frame_width = len(self.clock.frame_row(_first_record(self))) if any(r.frame for r in self.readers) else 0

    # ---------------------------------------------------------------- checkpoints
    def start(self) -> Checkpoint:
        return Checkpoint(
            0,
            {name: task.initial_state() for name, task in self.tasks.items()},
            {r.name: () for r in self.readers if r.frame},
            {name: () for name in self.clock_due},
            {(r.name, n): () for r in self.readers for n in r.latest},
            {name: () for name in self.tasks},
        )

    def advance(self, cp: Checkpoint, end_tick: int, replay: list | None = None,
                watch: Callable[[object], str | None] | None = None, watch_every: int = 100) -> Segment:  # fmt: skip
        """Run ticks cp.tick .. end_tick - 1. With `replay` (the clock task's records of an
        earlier run of the same scenario, indexed by tick) the clock task is not stepped:
        its recorded rows go to the others as they were, which is valid before the control
        phase only (no controller acts yet); the checkpoint's clock state is then None
        (`Checkpoint.with_states`). `watch(record)`, called every `watch_every` ticks, may
        return a reason to stop."""
        if replay is not None and end_tick > self.scenario.control_start_tick:
            raise ValueError(f"end_tick {end_tick}: a replay is valid only before the control phase "
                             f"(tick {self.scenario.control_start_tick})")  # fmt: skip
        states = dict(cp.states)
        frames = {name: MeasurementFrame(r.rate.period_ticks, self.frame_width) for r in self.readers if r.frame
                  for name in (r.name,)}  # fmt: skip
        for name, rows in cp.frames.items():
            for tick, row in rows:
                frames[name].push(tick, row)
        due = {name: DueInput() for name in self.clock_due}
        for name, items in cp.due.items():
            for effective, value in items:
                due[name].offer(effective, value)
        latest = {key: LatestInput() for key in cp.latest}
        for key, messages in cp.latest.items():
            for message in messages:
                latest[key].offer(message)
        outputs = {name: list(messages) for name, messages in cp.outputs.items()}
        events = list(cp.events)
        clock, clock_name = self.clock, self.clock_name
        clock_state = states[clock_name]
        readers, routes = self.readers, self.routes
        due_names = self.clock_due
        records = []
        stopped = None
        for k in range(cp.tick, end_tick):
            if replay is not None:
                record = replay[k]
            else:
                clock_inputs = {name: due[name].take(k) for name in due_names}
                clock_state, out = clock.step(clock_state, clock_inputs)
                record = out["record"]
            records.append(record)
            for r in readers:
                if r.frame:
                    rows = frames[r.name].push(k, clock.frame_row(record))
                    if rows is None:
                        continue
                    value = DmdcFrame(k, clock.phase(record), rows)
                elif k % r.rate.period_ticks:
                    continue
                else:
                    value = clock.sample(record)
                inputs = {"release": r.rate.release_at(k), r.trigger: value}
                for name in r.latest:
                    inputs[name] = latest[(r.name, name)].take(k)[0]
                states[r.name], produced = r.task.step(states[r.name], inputs)
                for output, message in produced.items():
                    if output == "events":
                        events += [(r.name, *event) for event in message]
                        continue
                    if message is None:
                        continue
                    outputs[r.name].append(message)
                    for reader, input_name in routes.get((r.name, output), ()):
                        if reader == clock_name:
                            due[input_name].offer(message.effective_tick, due_value(message))
                        else:
                            latest[(reader, input_name)].offer(message)
            if watch is not None and k % watch_every == 0 and (stopped := watch(record)):
                break
            if replay is None and clock.departure(clock_state) is not None:
                break
        states[clock_name] = None if replay is not None else clock_state
        next_tick = cp.tick + len(records)
        checkpoint = Checkpoint(
            next_tick, states,
            {name: self._open_frame(cp, name, records, next_tick) for name in frames},
            {name: due[name].pending for name in due_names},
            {key: intake.pending for key, intake in latest.items()},
            {name: tuple(messages) for name, messages in outputs.items()},
            tuple(events),
        )  # fmt: skip
        return Segment(checkpoint, records, stopped)

    def _open_frame(self, cp: Checkpoint, name: str, records: list, next_tick: int) -> tuple:
        """The rows of the ticks after the reader's last release, still to be handed over."""
        period = next(r.rate.period_ticks for r in self.readers if r.name == name)
        last_release = (next_tick - 1) // period * period
        earlier = tuple((t, row) for t, row in cp.frames.get(name, ()) if t > last_release)
        recent = tuple((r.tick, tuple(self.clock.frame_row(r))) for r in records if r.tick > last_release)
        return earlier + recent

    # ---------------------------------------------------------------- results
    def result(self, cp: Checkpoint, records: list, wall_s: float) -> SimResult:
        trace = self.clock.trace(records)
        reports = {name: task.report(cp.states[name]) for name, task in self.tasks.items()
                   if name != self.clock_name or cp.states[name] is not None}  # fmt: skip
        return SimResult(self.scenario, self.scenario.controller, trace, wall_s,
                         {name: list(messages) for name, messages in cp.outputs.items()}, reports, self.clock_name,
                         cp.states[self.clock_name], list(cp.events))  # fmt: skip

    def run(self, end_tick: int | None = None, progress: Callable[[float, float], None] | None = None) -> SimResult:
        """The whole scenario (or up to `end_tick`) from the start, `progress(sim_s, end_s)`
        about once a simulated second."""
        n_ticks = self.scenario.total_ticks if end_tick is None else end_tick
        started = time.perf_counter()
        cp, records = self.start(), []
        chunk = self.scenario.tick_hz
        while cp.tick < n_ticks:
            if progress is not None:
                progress(cp.tick * self.scenario.tick_s, n_ticks * self.scenario.tick_s)
            segment = self.advance(cp, min(n_ticks, cp.tick + chunk))
            records += segment.records
            departed = self.clock.departure(segment.checkpoint.states[self.clock_name]) is not None
            cp = segment.checkpoint
            if departed:
                break
        return self.result(cp, records, time.perf_counter() - started)


def _first_record(engine: Engine):
    """A record of the clock task's first tick (to size its frames' rows)."""
    _, out = engine.clock.step(engine.clock.initial_state(), {})
    return out["record"]


def simulate(scenario, controller: str | None = None, progress: Callable[[float, float], None] | None = None,
             end_tick: int | None = None, tasks: dict | None = None) -> SimResult:  # fmt: skip
    """Run the scenario in lockstep (its graph, with `controller`'s commands flying the
    control phase when given); `tasks` replaces tasks of the graph by name."""
    if controller is not None and controller != scenario.controller:
        scenario = scenario.with_run_options(controller=controller)
    return Engine(scenario, tasks).run(end_tick, progress)
