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

The clock task's ticks depend on nothing but its own state and its due inputs, and a
release's outputs take effect one of its task's periods later: where the clock task
offers batches (`lockstep_ticks`: the plant's compiled tick), the engine hands it every
tick up to the next one at which an input of it could become due (or a `watch` looks) in
one call, then steps the releases among those ticks in order on the rows it wrote,
instead of stepping it tick by tick. Both ways give the same run, bit for bit;
`Engine(..., batch_clock=False)` steps the clock task's `step` every tick, the
definition, and is also what runs where the clock task has no batches (`clock_ticks`
says which ran and why).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from rt_target.core.rate_transition import DueInput, LatestInput, MeasurementFrame, RateTransition
from rt_target.core.signals import DmdcFrame, due_value
from rt_target.core.task_failure import clock_failed, reported, stepped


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
    """What one `advance` produced: the checkpoint after it and the clock task's rows it ran
    (its records in a list, or the rows its batches wrote: a sequence of records all the same)."""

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
    clock_ticks: str = ""  # how the clock task ticked (`Engine.clock_ticks`)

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


@dataclass
class _Open:
    """A checkpoint opened for stepping: what the ticks of one segment change."""

    states: dict
    due: dict
    latest: dict
    outputs: dict
    events: list
    flown: int = -1  # the last tick the clock task's batches flew (ahead of the readers' steps)


class Engine:
    """The active tasks of a scenario's graph, stepped a segment at a time."""

    def __init__(self, scenario, tasks: dict | None = None, batch_clock: bool = True):
        """`tasks`: task objects to use by name instead of building them from the graph;
        `batch_clock` False: step the clock task's `step` every tick even where it offers
        batches (the definition the batches are checked against)."""
        self.scenario = scenario
        self.batch_clock = batch_clock
        self.clock_ticks = ""  # how the last segment ticked the clock task: "batches", or why tick by tick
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
        # The readers whose outputs go to the clock task: its batches end before one could take effect.
        self._clock_writers = {writer for (writer, _), to in self.routes.items() if any(r == self.clock_name for r, _ in to)}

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
        if replay is not None and hasattr(replay, "sample"):  # rows of a batched segment: read at the releases alone
            if not replay.first <= cp.tick <= end_tick <= replay.first + len(replay):
                raise ValueError(f"the replayed rows hold ticks {replay.first} .. {replay.first + len(replay) - 1}, "
                                 f"not {cp.tick} .. {end_tick - 1}")  # fmt: skip
            return self._advance_batched(cp, end_tick, None, replay, watch, watch_every)
        if replay is not None or end_tick <= cp.tick:
            return self._advance_ticks(cp, end_tick, replay, watch, watch_every)
        ticker, why = self._ticker(cp, end_tick)
        self.clock_ticks = "batches" if ticker is not None else f"tick by tick: {why}"
        if ticker is None:
            return self._advance_ticks(cp, end_tick, None, watch, watch_every)
        return self._advance_batched(cp, end_tick, ticker, ticker.rows, watch, watch_every)

    def _ticker(self, cp: Checkpoint, end_tick: int):
        """(the clock task's batches from the checkpoint to `end_tick`, "") or (None, why not).

        What the engine uses of them: `run(k, stop, inputs)` flies ticks k .. stop - 1 with
        the clock's inputs due at k (none due after it) and returns how many it flew (fewer
        when one departed), `departure` (None, or as the clock state's), `state()` (the
        clock state before the next tick) and `rows`, the ticks' rows: a sequence of the
        records `step` returns (`first` the first row's tick), with `sample(tick)`,
        `phase(tick)` and `record(tick)` of one tick, `frame_rows(first, stop)` (the
        `frame_row`s as an array), `between(first, stop)` and `join(parts)`, and the clock
        task's `trace` builds the same trace from them as from the records."""
        if not self.batch_clock:
            return None, "batches off (batch_clock=False)"
        if not hasattr(self.clock, "lockstep_ticks"):
            return None, "the clock task offers no batches"
        return self.clock.lockstep_ticks(cp.states[self.clock_name], end_tick)

    def _open(self, cp: Checkpoint) -> _Open:
        due = {name: DueInput() for name in self.clock_due}
        for name, items in cp.due.items():
            for effective, value in items:
                due[name].offer(effective, value)
        latest = {key: LatestInput() for key in cp.latest}
        for key, messages in cp.latest.items():
            for message in messages:
                latest[key].offer(message)
        return _Open(dict(cp.states), due, latest, {name: list(messages) for name, messages in cp.outputs.items()},
                     list(cp.events))  # fmt: skip

    def _checkpoint(self, cp: Checkpoint, run: _Open, next_tick: int, open_frames: dict) -> Checkpoint:
        return Checkpoint(
            next_tick, run.states, open_frames,
            {name: run.due[name].pending for name in self.clock_due},
            {key: intake.pending for key, intake in run.latest.items()},
            {name: tuple(messages) for name, messages in run.outputs.items()},
            tuple(run.events),
        )  # fmt: skip

    def _step(self, run: _Open, r: _Reader, k: int, value) -> None:
        """Reader r's step released at tick k on its trigger `value`; its outputs routed."""
        inputs = {"release": r.rate.release_at(k), r.trigger: value}
        for name in r.latest:
            inputs[name] = run.latest[(r.name, name)].take(k)[0]
        run.states[r.name], produced = stepped(r.task, r.name, run.states[r.name], inputs)
        for output, message in produced.items():
            if output == "events":
                run.events += [(r.name, *event) for event in message]
                continue
            if message is None:
                continue
            run.outputs[r.name].append(message)
            for reader, input_name in self.routes.get((r.name, output), ()):
                if reader == self.clock_name:
                    if k < message.effective_tick <= run.flown:
                        raise RuntimeError(f"task {r.name}: an output of its release at tick {k} takes effect at "
                                           f"tick {message.effective_tick}, before one of its periods has passed, "
                                           f"and the clock task's batches flew past it; Engine(batch_clock=False) "
                                           f"steps it tick by tick")  # fmt: skip
                    run.due[input_name].offer(message.effective_tick, due_value(message))
                else:
                    run.latest[(reader, input_name)].offer(message)

    def _advance_ticks(self, cp: Checkpoint, end_tick: int, replay, watch, watch_every: int) -> Segment:
        """The clock task's `step` every tick (or its replayed records)."""
        run = self._open(cp)
        frames = {name: MeasurementFrame(r.rate.period_ticks, self.frame_width) for r in self.readers if r.frame
                  for name in (r.name,)}  # fmt: skip
        for name, rows in cp.frames.items():
            for tick, row in rows:
                frames[name].push(tick, row)
        clock, clock_name = self.clock, self.clock_name
        clock_state = run.states[clock_name]
        due, due_names = run.due, self.clock_due
        records = []
        stopped = None
        for k in range(cp.tick, end_tick):
            if replay is not None:
                record = replay[k]
            else:
                clock_inputs = {name: due[name].take(k) for name in due_names}
                try:
                    clock_state, out = clock.step(clock_state, clock_inputs)
                except Exception as exc:  # noqa: BLE001 - a clock task of one's own, its failure in one line
                    raise clock_failed(clock_name, k, exc) from None
                record = out["record"]
            records.append(record)
            for r in self.readers:
                if r.frame:
                    rows = frames[r.name].push(k, clock.frame_row(record))
                    if rows is None:
                        continue
                    value = DmdcFrame(k, clock.phase(record), rows)
                elif k % r.rate.period_ticks:
                    continue
                else:
                    value = clock.sample(record)
                self._step(run, r, k, value)
            if watch is not None and k % watch_every == 0 and (stopped := watch(record)):
                break
            if replay is None and clock.departure(clock_state) is not None:
                break
        run.states[clock_name] = None if replay is not None else clock_state
        next_tick = cp.tick + len(records)
        open_frames = {name: self._earlier(cp, name, last)
                       + tuple((r.tick, tuple(clock.frame_row(r))) for r in records if r.tick > last)
                       for name, last in self._last_releases(next_tick).items()}  # fmt: skip
        return Segment(self._checkpoint(cp, run, next_tick, open_frames), records, stopped)

    def _advance_batched(self, cp: Checkpoint, end_tick: int, ticker, rows, watch, watch_every: int) -> Segment:
        """The clock task's ticks in batches (`ticker`; None: `rows` are replayed), each
        reader's step on its trigger from the rows.

        A release's outputs take effect one of its reader's periods after it (the rate
        transitions' unit delay), so the clock flies ahead of the readers: each batch ends
        before the first tick at which a release not yet stepped could make an input of the
        clock due, before a due input already known, at a watched tick or at the end; then
        every release among the ticks flown steps, in tick order (graph order within a
        tick), on those ticks' rows: what stepping them tick by tick gives."""
        run = self._open(cp)
        readers = self.readers
        periods = [r.rate.period_ticks for r in readers]
        writes_clock = [i for i, r in enumerate(readers) if r.name in self._clock_writers]
        pending = [-(-cp.tick // period) * period for period in periods]  # each reader's next release to step
        due, due_names = run.due, self.clock_due
        first_release = {r.name: True for r in readers if r.frame}
        k, stopped, departed = cp.tick, None, False
        while k < end_tick:
            last = end_tick - 1
            if watch is not None:
                last = min(last, -(-k // watch_every) * watch_every)
            if ticker is not None:
                for i in writes_clock:
                    last = min(last, pending[i] + periods[i] - 1)
                for name in due_names:
                    due_tick = due[name].next_after(k)
                    if due_tick is not None and due_tick <= last:
                        last = due_tick - 1
                flown = ticker.run(k, last + 1, {name: due[name].take(k) for name in due_names})
                last = k + flown - 1
                departed = ticker.departure is not None
                run.flown = last
            while readers and (tick := min(pending)) <= last:
                for i, r in enumerate(readers):
                    if pending[i] != tick:
                        continue
                    if r.frame:
                        frame = self._frame(cp, rows, r.name, tick, periods[i], first_release[r.name])
                        value = DmdcFrame(tick, rows.phase(tick), frame)
                        first_release[r.name] = False
                    else:
                        value = rows.sample(tick)
                    self._step(run, r, tick, value)
                    pending[i] += periods[i]
            k = last + 1
            if watch is not None and last % watch_every == 0 and (stopped := watch(rows.record(last))):
                break
            if departed:
                break
        run.states[self.clock_name] = None if ticker is None else ticker.state()
        records = rows.between(cp.tick, k)
        open_frames = {name: self._earlier(cp, name, last) + tuple(zip(range(max(last + 1, cp.tick), k),
                       map(tuple, rows.frame_rows(max(last + 1, cp.tick), k).tolist())))
                       for name, last in self._last_releases(k).items()}  # fmt: skip
        return Segment(self._checkpoint(cp, run, k, open_frames), records, stopped)

    def _frame(self, cp: Checkpoint, rows, name: str, tick: int, period: int, first: bool) -> np.ndarray:
        """The frame of release `tick`: what `MeasurementFrame` hands over, from the rows
        (and, at the segment's first release, the checkpoint's rows of the open frame)."""
        recent = rows.frame_rows(max(cp.tick, tick - period + 1), tick + 1)
        earlier = cp.frames.get(name, ()) if first else ()
        if not earlier:
            return recent
        return np.concatenate([np.array([row for _, row in earlier], dtype=float).reshape(-1, self.frame_width), recent])

    def _last_releases(self, next_tick: int) -> dict:
        """Each frame reader's last release before `next_tick`."""
        return {r.name: (next_tick - 1) // r.rate.period_ticks * r.rate.period_ticks for r in self.readers if r.frame}

    @staticmethod
    def _earlier(cp: Checkpoint, name: str, last_release: int) -> tuple:
        """The checkpoint's rows of the open frame still open after `last_release`."""
        return tuple((t, row) for t, row in cp.frames.get(name, ()) if t > last_release)

    # ---------------------------------------------------------------- results
    def result(self, cp: Checkpoint, records: list, wall_s: float) -> SimResult:
        trace = self.clock.trace(records)
        reports = {name: reported(task, name, cp.states[name]) for name, task in self.tasks.items()
                   if name != self.clock_name or cp.states[name] is not None}  # fmt: skip
        return SimResult(self.scenario, self.scenario.controller, trace, wall_s,
                         {name: list(messages) for name, messages in cp.outputs.items()}, reports, self.clock_name,
                         cp.states[self.clock_name], list(cp.events), self.clock_ticks)  # fmt: skip

    def run(self, end_tick: int | None = None, progress: Callable[[float, float], None] | None = None) -> SimResult:
        """The whole scenario (or up to `end_tick`) from the start, `progress(sim_s, end_s)`
        about once a simulated second."""
        n_ticks = self.scenario.total_ticks if end_tick is None else end_tick
        started = time.perf_counter()
        cp, parts = self.start(), []
        chunk = self.scenario.tick_hz if progress is not None else n_ticks
        while cp.tick < n_ticks:
            if progress is not None:
                progress(cp.tick * self.scenario.tick_s, n_ticks * self.scenario.tick_s)
            segment = self.advance(cp, min(n_ticks, cp.tick + chunk))
            parts.append(segment.records)
            departed = self.clock.departure(segment.checkpoint.states[self.clock_name]) is not None
            cp = segment.checkpoint
            if departed:
                break
        return self.result(cp, _joined(parts), time.perf_counter() - started)


def _joined(parts: list):
    """The records of consecutive segments as one sequence: the rows' own `join` where the
    segments were batched, else a list."""
    join = getattr(type(parts[0]), "join", None) if parts else None
    if join is not None and all(type(part) is type(parts[0]) for part in parts):
        return join(parts)
    return [record for part in parts for record in part]


def _first_record(engine: Engine):
    """A record of the clock task's first tick (to size its frames' rows)."""
    _, out = engine.clock.step(engine.clock.initial_state(), {})
    return out["record"]


def simulate(scenario, controller: str | None = None, progress: Callable[[float, float], None] | None = None,
             end_tick: int | None = None, tasks: dict | None = None, batch_clock: bool = True) -> SimResult:  # fmt: skip
    """Run the scenario in lockstep (its graph, with `controller`'s commands flying the
    control phase when given); `tasks` replaces tasks of the graph by name; `batch_clock`
    False steps the clock task tick by tick (`Engine`)."""
    if controller is not None and controller != scenario.controller:
        scenario = scenario.with_run_options(controller=controller)
    return Engine(scenario, tasks, batch_clock).run(end_tick, progress)
