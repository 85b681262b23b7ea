"""`rt-target replay RUN.mcap`: play a recording back into Rerun, or re-run a node against it.

Playback sends the recorded signals through the live view's layout (`RerunLayout`), in
log-time order, at the original pace, X times faster, or as fast as possible. Beside the
summary.json of a run with cyclictest beside its tasks (`--beside`), each miss episode is
marked the machine's or ours, as that run's summary told them.
`--rerun-node NAME` starts the real node process of that task of the recording
(`python -m rt_target.runtime --node NAME`), plays what it read from the recording over
zenoh (its samples or frames rebuilt from the clock task's recorded ticks, each model at
the tick the recorded task applied it), collects its outputs and compares them with the
recorded ones bit for bit (a controller's commands, an identifier's models).
"""

from __future__ import annotations

import json
import queue
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt_target.recording.attribution import SUMMARY, miss_attribution
from rt_target.recording.live import FLUSH_S, RerunLayout, start_viewer
from rt_target.recording.messages import Loaded, all_task_timing, clock_columns, load, recorded_scenario
from rt_target.recording.reader import RecordingError

READY_TIMEOUT_S = 60.0
START_MARGIN_NS = 300_000_000
DRAIN_QUIET_S = 0.5  # after the node is done: collect commands until none came for this long
SAMPLE_LEAD_STEPS = 10  # the re-run node's inputs are sent this many of its periods early
MAX_SPEED_CHUNK_NS = 5_000_000_000  # as fast as possible: send 5 s of recording at a time


class ReplayUsageError(ValueError):
    """A replay the options or the recording do not allow; the message says why."""


# ====================================================================== playback
@dataclass
class _Stream:
    """One kind of recorded row, in log-time order, and how far playback has sent it."""

    log_ns: np.ndarray
    send: callable  # send(a, b): hand rows [a, b) to the layout
    cursor: int = 0

    def advance(self, cutoff_ns: float) -> int:
        end = int(np.searchsorted(self.log_ns, cutoff_ns, side="right"))
        if end > self.cursor:
            self.send(self.cursor, end)
            sent, self.cursor = end - self.cursor, end
            return sent
        return 0

    @property
    def done(self) -> bool:
        return self.cursor >= self.log_ns.size


class Player:
    """Feeds a recording's clock ticks, task timing and events to a RerunLayout."""

    def __init__(self, loaded: Loaded):
        self.loaded = loaded
        self.timing = all_task_timing(loaded)
        self.clock = loaded.clock
        self.clock_cls = None
        tick_ns = self.timing[self.clock].period_ns if self.clock in self.timing else loaded.tick_ns or 1_000_000
        self.dt_s = tick_ns / 1e9
        self.periods_ns = {task: self.timing[task].period_ns for task in loaded.tasks if task in self.timing}
        if self.clock is not None:
            self.periods_ns = {self.clock: tick_ns, **self.periods_ns}
        self.layout: RerunLayout | None = None
        self.streams: list[_Stream] = []
        self.rows = 0
        self.attribution, self.attribution_events = miss_attribution(loaded, self.timing, "replay")
        ticks = loaded.topics.get(loaded.clock_topic or "", [])
        self.flight_s = len(ticks) * self.dt_s if ticks else None  # what the views' time axes frame
        if ticks:
            try:
                self.clock_cls = recorded_scenario(loaded)[0].graph.task_class(self.clock)
            except RecordingError as exc:
                print(f"rt-target replay: warning: {exc}; the clock task's signals are not shown", file=sys.stderr)
        if self.clock_cls is not None and hasattr(self.clock_cls, "columns_from_ticks"):
            cols = clock_columns(loaded, self.clock_cls)
            log_ns = np.array(sorted(m.log_time_ns for m in ticks), dtype=np.int64)

            def send_clock(a, b, c=cols):
                self.layout.clock_rows({k: v[a:b] for k, v in c.items()})

            self.streams.append(_Stream(log_ns, send_clock))
        for task in self.periods_ns:
            messages = loaded.topics.get(f"/{task}/timing")
            if not messages:
                continue
            log = self.timing[task]
            # log_time is the release on the wall clock: one offset from the releases
            offset = messages[0].log_time_ns - int(messages[0].data["release_ns"])
            steps = np.arange(log.ran.size)
            first = int(np.flatnonzero(log.ran)[0])
            release = log.release_ns.copy()
            release[~log.ran] = log.release_ns[first] + (steps[~log.ran] - first) * log.period_ns  # skipped steps

            def send_timing(a, b, task=task, log=log, release=release, steps=steps):
                self.layout.timing(task, steps[a:b], release[a:b], log.start_ns[a:b], log.end_ns[a:b], log.ran[a:b])

            self.streams.append(_Stream(release + offset, send_timing))
        models = sorted((m for topic, ms in loaded.topics.items() if topic.endswith("/model") for m in ms),
                        key=lambda m: m.log_time_ns)  # fmt: skip
        if models:

            def send_models(a, b, models=models):
                for m in models[a:b]:
                    self.layout.model(int(m.data["effective_tick"]), m.data["A_d"], float(m.data["dt_s"]))

            self.streams.append(_Stream(np.array([m.log_time_ns for m in models], dtype=np.int64), send_models))
        events = sorted(loaded.topics.get("/events", []), key=lambda m: m.log_time_ns)
        if events:

            def send_events(a, b, events=events):
                for m in events[a:b]:  # an event of no tick (the launcher's) at its log time
                    self.layout.event(m.data, max(0.0, (m.log_time_ns - self.first_ns) / 1e9))

            self.streams.append(_Stream(np.array([m.log_time_ns for m in events], dtype=np.int64), send_events))
        if not self.streams:
            raise RecordingError(f"{loaded.path}: nothing to play (no ticks, timing or events)")
        starts = [s.log_ns[0] for s in self.streams if s.log_ns.size]
        ends = [s.log_ns[-1] for s in self.streams if s.log_ns.size]
        # the clock task's first tick is the run's t0; the launcher's start event comes a little before
        self.first_ns = int(min(m.log_time_ns for m in ticks)) if ticks else int(min(starts))
        self.last_ns = int(max(ends))

    def attach(self, layout: RerunLayout) -> None:
        self.layout = layout

    def advance_to(self, cutoff_ns: float) -> None:
        for stream in self.streams:
            self.rows += stream.advance(cutoff_ns)

    @property
    def done(self) -> bool:
        return all(s.done for s in self.streams)

    @property
    def span_s(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9


def _rerun_target(player: Player, loaded: Loaded, save: str | None, live: str | None, log_dir: Path):
    """(recording stream, layout, viewer process or None, URL or None)."""
    import rerun as rr

    viewer, url = None, None
    sinks = []
    if live:
        viewer, url = start_viewer(live, log_dir / "rerun-replay.log")
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{viewer.grpc_port}/proxy"))
    if save:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save)))
    rec = rr.RecordingStream("rt_target", recording_id=f"replay-{loaded.run.get('run_id', 'file')}")
    cpus = {task: (loaded.run_config().get("nodes", {}).get(task) or {}).get("cpu") for task in player.periods_ns}
    rec.set_sinks(*sinks, default_blueprint=RerunLayout.blueprint(list(player.periods_ns), player.clock_cls,
                                                                  player.flight_s, player.periods_ns,
                                                                  attributed=bool(player.attribution), cpus=cpus))  # fmt: skip
    layout = RerunLayout(rec, player.dt_s, player.periods_ns, player.clock, player.clock_cls, player.attribution,
                         cpus=cpus)  # fmt: skip
    for event in player.attribution_events:  # whose the misses were, said from the start of the flight
        layout.event(event, 0.0)
    player.attach(layout)
    return rec, layout, viewer, url


def play(player: Player, speed: float, on_step=None) -> float:
    """Play everything; returns the wall time it took. speed 0: as fast as possible."""
    started = time.monotonic()
    if speed == 0:
        cutoff = player.first_ns
        while not player.done:
            cutoff += MAX_SPEED_CHUNK_NS
            player.advance_to(cutoff)
            player.layout.flush(force=True)
    else:
        while not player.done:
            elapsed = time.monotonic() - started
            player.advance_to(player.first_ns + elapsed * speed * 1e9)
            player.layout.flush(force=True)
            if on_step is not None:
                on_step()
            time.sleep(max(0.0, FLUSH_S - (time.monotonic() - started - elapsed)))
    player.layout.finish()
    return time.monotonic() - started


# ====================================================================== re-running the MPC
@dataclass
class Comparison:
    """A task's recorded and re-run outputs of one signal, by step (values: `_values`)."""

    recorded: dict[int, tuple]
    rerun: dict[int, tuple]
    facts: dict = field(default_factory=dict)
    signal: str = "command"

    def result(self) -> dict:
        common = sorted(set(self.recorded) & set(self.rerun))
        differing = [s for s in common if not _bit_equal(self.recorded[s], self.rerun[s])]
        diffs = [max(abs(float(a) - float(b)) for a, b in zip(self.recorded[s], self.rerun[s])) for s in differing]
        only_recorded = sorted(set(self.recorded) - set(self.rerun))
        only_rerun = sorted(set(self.rerun) - set(self.recorded))
        equal = bool(common) and not differing and not only_recorded and not only_rerun
        return {
            "equal": equal,
            "signal": self.signal,
            f"recorded_{self.signal}s": len(self.recorded),
            f"rerun_{self.signal}s": len(self.rerun),
            "compared": len(common),
            "bit_identical": len(common) - len(differing),
            "different": len(differing),
            "first_different_step": differing[0] if differing else None,
            "max_abs_difference_rad": max(diffs) if diffs else 0.0,
            "only_recorded_steps": only_recorded[:50],
            "only_rerun_steps": only_rerun[:50],
            "first_step": common[0] if common else None,
            "last_step": common[-1] if common else None,
            **self.facts,
        }


def _bit_equal(a: tuple, b: tuple) -> bool:
    return len(a) == len(b) and all(np.float64(x).tobytes() == np.float64(y).tobytes() for x, y in zip(a, b))


def _values(signal: str, message) -> tuple:
    """What is compared of an output: a command's (da, dr, fallback), a model's A and B."""
    if signal == "command":
        return (float(message.command[0]), float(message.command[1]), bool(message.fallback))
    return tuple(np.concatenate([np.ravel(message.model.A), np.ravel(message.model.B)]).tolist())


def _recorded_values(signal: str, data: dict) -> tuple:
    if signal == "command":
        return (float(data["da"]), float(data["dr"]), bool(data["fallback"]))
    return tuple(np.concatenate([np.ravel(np.array(data["A_d"], float)), np.ravel(np.array(data["B_d"], float))]).tolist())


def _recorded_update(data: dict, effective: int):
    from rt_target.core.linear_model import LinearModel
    from rt_target.core.signals import ModelUpdate

    model = LinearModel(np.array(data["A_d"], dtype=float), np.array(data["B_d"], dtype=float), float(data["dt_s"]))
    return ModelUpdate(int(data["step"]), effective, model, data.get("report", {}))


class TaskRerun:
    """The real node process of one task, fed its recorded inputs over zenoh in real time,
    its outputs compared with the recorded ones bit for bit.

    Its trigger input (the clock task's samples or frames) is rebuilt from the recorded
    ticks (the clock task's `columns_from_ticks` and `output_from_columns`, which made them
    in the run); each of its "latest" inputs (a model) is played from the recorded outputs
    of its source, at the tick the recorded task applied it (its `<input>_applied` events),
    else at its effective tick. This process speaks for the clock task's I/O and for those
    sources."""

    def __init__(self, loaded: Loaded, out_dir: Path, node: str, realtime: bool | None = None):
        self.loaded = loaded
        self.out_dir = Path(out_dir)
        self.node = node
        clock = loaded.clock
        tasks = [t for t in loaded.tasks if t != clock]
        if node not in tasks:
            why = (f"{node} is the clock task: its ticks are the recording" if node == clock
                   else f"the recording's tasks are {', '.join(tasks) or 'none but the clock task'}")  # fmt: skip
            raise ReplayUsageError(f"--rerun-node {node}: {why}")
        if not loaded.topics.get(loaded.clock_topic or ""):
            raise ReplayUsageError(f"{loaded.path}: no {loaded.clock_topic} messages, so no inputs of {node} to replay")
        self.clock = clock
        self.scenario = recorded_scenario(loaded)[0]
        graph = self.scenario.graph
        entry, cls = graph[node], graph.task_class(node)
        self.period_ticks = entry.period_ticks
        self.trigger = next(n for n, spec in cls.inputs.items() if spec.how == "trigger")
        self.trigger_signal = cls.inputs[self.trigger].signal
        self.latest = {name: (entry.inputs[name], spec.signal) for name, spec in cls.inputs.items()
                       if spec.how == "latest" and entry.inputs.get(name)}  # fmt: skip
        self.outputs = dict(cls.outputs)
        # as the recorded run did, unless told otherwise
        run = loaded.run_config()
        self.realtime = bool(run.get("realtime", False)) if realtime is None else realtime
        clock_cls = graph.task_class(clock)
        rows = clock_columns(loaded, clock_cls)
        last_tick = int(rows["step"][-1])
        recorded_end = int(loaded.run.get("end_tick", last_tick + 1) or last_tick + 1)
        self.end_tick = min(recorded_end, last_tick + 1)
        self.n_steps = -(-self.end_tick // self.period_ticks)
        # Columns indexed by tick, NaN where the recording lacks a tick: a message made of one is not sent.
        columns, present = {}, np.zeros(last_tick + 1, dtype=bool)
        present[rows["step"]] = True
        for name, values in rows.items():
            if name != "step":
                column = np.zeros((last_tick + 1, *values.shape[1:]), dtype=values.dtype)
                column[rows["step"]] = values
                columns[name] = column
        self.inputs = {}
        for j in range(self.n_steps):
            tick = j * self.period_ticks
            first = max(0, tick - self.period_ticks + 1) if self.trigger_signal == "frame" else tick
            if present[first:tick + 1].all():
                self.inputs[tick] = clock_cls.output_from_columns(self.trigger_signal, columns, tick, self.period_ticks)
        self.handed = self._latest_inputs()
        self.recorded = {signal: {int(m.data["step"]): _recorded_values(signal, m.data)
                                  for m in loaded.topics.get(f"/{node}/{signal}", [])}
                         for signal in self.outputs.values()}  # fmt: skip
        timing = all_task_timing(loaded).get(node)
        self.recorded_skipped = [] if timing is None else np.flatnonzero(~timing.ran).tolist()
        self.recorded_missing = [e.get("tick") for e in loaded.events()
                                 if e.get("node") == node and e.get("kind") == f"missing_{self.trigger_signal}"]  # fmt: skip
        # Inputs the recorded task never received are withheld from the re-run too, so that
        # it sees the inputs the recorded one saw (its state then evolves the same way).
        # A step the recorded task skipped (overrun policy "skip") did not touch its state,
        # and neither does a step without its trigger: withholding it makes the re-run skip
        # it the same way.
        self.withheld = set(self.recorded_missing) | {s * self.period_ticks for s in self.recorded_skipped}

    def _latest_inputs(self) -> list:
        """(tick to hand over at, source, signal, message) for every recorded value of the
        task's "latest" inputs, sorted by tick."""
        out = []
        events = self.loaded.events()
        for name, (source, kind) in self.latest.items():  # kind: the input's signal
            if kind != "model":
                raise ReplayUsageError(f"--rerun-node {self.node}: its input {name} ({kind}s) cannot be replayed "
                                       "from a recording; only models can")  # fmt: skip
            applied = {int(e["source_step"]): int(e["tick"]) for e in events
                       if e.get("node") == self.node and e.get("kind") == f"{name}_applied" and "source_step" in e}  # fmt: skip
            for m in self.loaded.topics.get(f"/{source}/{kind}", []):
                effective = applied.get(int(m.data["step"]), int(m.data["effective_tick"]))
                out.append((effective, source, kind, _recorded_update(m.data, effective)))
        return sorted(out, key=lambda x: x[0])

    def _config(self):
        from rt_target.runtime.run_config import RunConfig, clock_io_name, make_private_dir
        from rt_target.transport import credentials
        from rt_target.transport.sessions import Endpoints

        self.out_dir.mkdir(parents=True, exist_ok=True)
        _, paths = recorded_scenario(self.loaded, self.out_dir / "scenario")
        layers = [str(p.resolve()) for p in paths]
        scenario_path = None if not layers else layers[0] if len(layers) == 1 else layers
        self.private_dir = make_private_dir("rt-replay-")
        self.player = clock_io_name(self.clock)
        credentials.create(self.private_dir, (self.player, self.node))
        endpoints = Endpoints.plan(self.private_dir, [self.node, self.player], "unix")
        nodes = self._node_settings(self.loaded.run_config())
        config = RunConfig(
            f"replay-{secrets.token_hex(3)}", str(self.out_dir.resolve()), self.private_dir, scenario_path,
            self.scenario.controller, self.scenario.noise.case, self.scenario.noise.seed, self.end_tick,
            endpoints.listen, nodes, self.realtime, False, None,
        )  # fmt: skip
        config.save(self.out_dir / "run.json")
        return config

    def _node_settings(self, run: dict) -> dict:
        """The recorded run's settings of its nodes, with CPUs this machine lacks dropped,
        or none of them without real-time settings; the graph's where the recording has none."""
        from rt_target.runtime.realtime import available_cpus
        from rt_target.runtime.run_config import NodeSettings

        recorded = run.get("nodes", {})
        offered = available_cpus()
        graph = self.scenario.graph

        def settings(name, role, period_ticks):
            r = dict(recorded.get(name, {}))
            entry = graph[name] if name in graph else None
            cpu = r.get("cpu", entry.core if entry else None)
            priority = r.get("fifo_priority", entry.priority if entry else None)
            return NodeSettings(cpu if self.realtime and cpu in offered else None, priority if self.realtime else None,
                                r.get("spin_us", entry.spin_us if entry else 0),
                                r.get("offset_us", entry.offset_us if entry else 0), role, period_ticks)  # fmt: skip

        return {self.clock: settings(self.clock, "clock", 1), self.node: settings(self.node, "task", self.period_ticks),
                self.player: settings(self.player, "clock_io", 1)}  # fmt: skip

    def run(self, on_step=None, status=None) -> Comparison:
        from rt_target.runtime.heartbeat import Heartbeat
        from rt_target.transport.credentials import Credentials
        from rt_target.transport.sessions import Topics, open_session
        from rt_target.transport.wire import SIGNAL_KINDS, WireError, decode, encode

        config = self._config()
        Heartbeat(config.heartbeat_path, len(config.nodes), create=True)
        topics = Topics(config.run_id)
        keys = Credentials.load(config.private_dir)
        session = open_session(self.player, config.endpoint_plan, keys)
        process = None
        rerun: dict[str, dict[int, tuple]] = {signal: {} for signal in self.outputs.values()}
        wire_errors = 0
        subscribers = {}

        def drain():
            nonlocal wire_errors
            for signal, subscriber in subscribers.items():
                while (sample := subscriber.try_recv()) is not None:
                    try:
                        message = decode(sample.payload.to_bytes(), SIGNAL_KINDS[signal], keys.key(self.node))[1]
                    except WireError:
                        wire_errors += 1
                        continue
                    if message.effective_tick >= 0:  # negative: the node's warm-up traffic
                        rerun[signal][message.step] = _values(signal, message)

        try:
            trigger_pub = session.declare_publisher(topics.output(self.clock, self.trigger_signal), express=True)
            latest_pubs = {(source, signal): session.declare_publisher(topics.output(source, signal), express=True)
                           for source, signal in self.latest.values()}  # fmt: skip
            subscribers = {signal: session.declare_subscriber(topics.output(self.node, signal))
                           for signal in self.outputs.values()}  # fmt: skip
            process, lines = self._spawn(config)
            ready = self._wait_for(process, lines, "ready", READY_TIMEOUT_S)
            deadline = time.monotonic() + 10
            while not all(p.matching_status.matching for p in (trigger_pub, *latest_pubs.values())):
                if time.monotonic() > deadline:
                    raise ReplayUsageError(f"the {self.node} node never subscribed to its inputs")
                time.sleep(0.005)
            period_ns = self.period_ticks * (1_000_000_000 // self.scenario.tick_hz)
            t0 = time.monotonic_ns() + START_MARGIN_NS
            process.stdin.write(json.dumps({"start_ns": t0}) + "\n")
            process.stdin.flush()
            handed = list(self.handed)
            last_status = 0.0
            for j in range(self.n_steps):
                read_tick = j * self.period_ticks
                # Inputs go out SAMPLE_LEAD_STEPS periods ahead: the node's mailbox keeps a
                # message for the step it belongs to, and an early one can never miss it.
                while handed and handed[0][0] <= read_tick + self.period_ticks:
                    _, source, signal, message = handed.pop(0)
                    latest_pubs[(source, signal)].put(encode(signal, message, keys.key(source)))
                release = t0 + (j - SAMPLE_LEAD_STEPS) * period_ns
                while (now := time.monotonic_ns()) < release:
                    time.sleep(min(0.002, (release - now) / 1e9))
                message = None if read_tick in self.withheld else self.inputs.get(read_tick)
                if message is not None:
                    trigger_pub.put(encode(self.trigger_signal, message, keys.key(self.clock)))
                drain()
                if on_step is not None:
                    on_step()
                if process.poll() is not None:
                    break
                if status is not None and time.monotonic() - last_status > 0.5:
                    last_status = time.monotonic()
                    status(f"{read_tick * self.scenario.tick_s:6.1f} / {self.end_tick * self.scenario.tick_s:.1f} s")
            done = self._wait_for(process, lines, "done", 30.0, drain)
            process.wait(10)
            # the node's last output can still be on its way when its "done" line arrives
            quiet_since, count = time.monotonic(), sum(map(len, rerun.values()))
            while time.monotonic() - quiet_since < DRAIN_QUIET_S:
                drain()
                if sum(map(len, rerun.values())) != count:
                    quiet_since, count = time.monotonic(), sum(map(len, rerun.values()))
                time.sleep(0.01)
        finally:
            if process is not None and process.poll() is None:
                _end(process)
            session.close()
            shutil.rmtree(getattr(self, "private_dir", ""), ignore_errors=True)
        if process.returncode != 0:
            raise ReplayUsageError(f"the {self.node} node exited with status {process.returncode}; its log: "
                                   f"{self.log_path}{_tail(self.log_path)}")  # fmt: skip
        facts = self._facts(done.get("summary", {}), ready, wire_errors)
        signal = self.compared_signal
        return Comparison(self.recorded[signal], rerun[signal], facts, signal)

    @property
    def compared_signal(self) -> str:
        """The output compared: its commands for a controller, else its first output."""
        signals = list(self.outputs.values())
        return "command" if "command" in signals else signals[0]

    @property
    def log_path(self) -> Path:
        return self.out_dir / f"{self.node}.log"

    def _facts(self, summary: dict, ready: dict, wire_errors: int) -> dict:
        from rt_target.reports.summary import load_node_arrays, task_timing

        signal = self.trigger_signal
        arrays = load_node_arrays(self.out_dir, self.node)
        timing = task_timing(arrays) if arrays is not None else None
        facts = {
            "node": self.node,
            "trigger": signal,
            f"{signal}s_sent": len(self.inputs) - len(self.withheld & set(self.inputs)),
            # Whole lists: the one step that explains a difference may be anywhere in them.
            f"{signal}s_withheld": sorted(self.withheld),
            "recorded_skipped_steps": self.recorded_skipped,
            f"recorded_missing_{signal}s": self.recorded_missing,
            "rerun_skipped_steps": [] if arrays is None else np.flatnonzero(~arrays["timing_ran"]).tolist(),
            f"rerun_missing_{signal}s": summary.get(f"missing_{signal}s"),
            f"rerun_missing_{signal}_ticks": [] if arrays is None else arrays[f"missing_{signal}_ticks"].tolist(),
            "period_ticks": self.period_ticks,
            "tick_s": self.scenario.tick_s,
            "recording_end_tick": self.end_tick,
            "control_start_tick": self.scenario.control_start_tick,
            "rerun_tet_us": None if timing is None else timing["tet_us"],
            "rerun_misses": None if timing is None else timing["misses"],
            "wire_errors": wire_errors,
            "rerun_realtime": ready.get("realtime"),
            "out_dir": str(self.out_dir),
        }
        for name, (source, input_signal) in self.latest.items():
            facts[f"{input_signal}s_sent"] = [{f"{source}_step": m.step, "at_tick": t}
                                              for t, s, _sig, m in self.handed if s == source]  # fmt: skip
            facts[f"rerun_{name}s_applied"] = summary.get(f"{name}s_applied")
        return facts

    def _spawn(self, config):
        from rt_target.runtime.spawn import child_env

        log = open(self.log_path, "w")
        process = subprocess.Popen(
            [sys.executable, "-m", "rt_target.runtime", "--config", str(self.out_dir / "run.json"), "--node", self.node],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True,
            env=child_env(),
        )  # fmt: skip
        log.close()
        lines: "queue.Queue[dict]" = queue.Queue()

        def read():
            for line in process.stdout:
                line = line.strip()
                if line.startswith("{"):
                    try:
                        lines.put(json.loads(line))
                    except json.JSONDecodeError:
                        pass

        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()
        return process, lines

    def _wait_for(self, process, lines, key: str, timeout_s: float, idle=None) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                message = lines.get(timeout=0.02)
                if key in message:
                    return message
            except queue.Empty:
                pass
            if idle is not None:
                idle()
            if process.poll() is not None and lines.empty():
                self._reader.join(2.0)  # the node's last lines may still be in the pipe
                while not lines.empty():
                    message = lines.get_nowait()
                    if key in message:
                        return message
                raise ReplayUsageError(f"the {self.node} node exited (status {process.returncode}) before it was "
                                       f"{key}; its log: {self.log_path}{_tail(self.log_path)}")  # fmt: skip
            if time.monotonic() > deadline:
                raise ReplayUsageError(f"the {self.node} node was not {key} after {timeout_s:.0f} s; its log: "
                                       f"{self.log_path}")  # fmt: skip


def _end(process: subprocess.Popen) -> None:
    """SIGTERM the node we started (by PID), SIGKILL if it has not gone in 5 s."""
    try:
        process.send_signal(signal.SIGTERM)
        process.wait(5)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    except ProcessLookupError:
        pass


def _tail(path: Path, lines: int = 6) -> str:
    try:
        tail = path.read_text().strip().splitlines()[-lines:]
    except OSError:
        return ""
    return ("\n    " + "\n    ".join(tail)) if tail else ""


def _listing(values: list, first_different: int | None = None, limit: int = 20) -> str:
    """At most `limit` of `values` (steps, or ticks scaled to steps by the caller), "…" when
    there are more, their count, and the last one at or before the first difference."""
    shown = values[:limit]
    text = "[" + ", ".join(map(str, shown)) + (", …]" if len(values) > limit else "]")
    if len(values) > limit:
        extra = f"{len(values)} in all"
        before = [v for v in values if first_different is not None and v <= first_different]
        if before and before[-1] not in shown:
            extra += f"; the last before the first difference: {before[-1]}"
        text += f" ({extra})"
    return text


def _nothing_compared(result: dict, node: str, signal: str) -> str:
    end, start, tick_s = result.get("recording_end_tick"), result.get("control_start_tick"), result.get("tick_s")
    why = f"neither the recording nor the re-run has a {signal} of {node}"
    if end is not None and tick_s:
        if start is not None and end <= start:
            why = (f"the recording ends at {end * tick_s:g} s (tick {end}), before its control phase (from "
                   f"{start * tick_s:g} s), and {node} wrote no {signal} before then, so neither the recording nor the "
                   "re-run has one")  # fmt: skip
        else:
            why += f" (the recording ends at {end * tick_s:g} s)"
    return f"NOTHING COMPARED: {why}; nothing compared proves nothing equal (exit status 1)"


def comparison_table(result: dict, loaded: Loaded) -> str:
    run = loaded.run
    node, signal = result["node"], result["signal"]
    trigger = result["trigger"]
    lines = [f"Re-run of {node} against {loaded.path}" + (f" (run {run['run_id']} '{run.get('scenario')}')"
                                                         if run.get("run_id") else "")]  # fmt: skip
    played = [f"{result[f'{trigger}s_sent']} {trigger}s rebuilt from {loaded.clock_topic}"]
    for key, sent in result.items():
        if key.endswith("s_sent") and isinstance(sent, list):
            what = key[: -len("s_sent")]
            played.append(f"{what}s: " + (", ".join(f"{k.replace('_step', '')} step {m[k]} at tick {m['at_tick']}"
                                                     for m in sent for k in m if k.endswith('_step')) or "none"))  # fmt: skip
    lines.append("  inputs played: " + "; ".join(played))
    period = result.get("period_ticks") or 1
    first_different = result["first_different_step"]
    first_tick = None if first_different is None else first_different * period
    if result[f"{trigger}s_withheld"]:
        lines.append(f"  withheld, as the recorded {node} never received them: the {trigger}s of ticks "
                     f"{_listing(result[f'{trigger}s_withheld'], first_tick)}")  # fmt: skip
    span = f" (steps {result['first_step']}..{result['last_step']})" if result["first_step"] is not None else ""
    recorded_topic = f"recorded /{node}/{signal}"
    lines.append("")
    lines.append(f"  {'':<24} {signal}s")
    lines.append(f"  {recorded_topic:<24}{result[f'recorded_{signal}s']:>6}")
    lines.append(f"  {'re-run ' + node:<24}{result[f'rerun_{signal}s']:>6}")
    lines.append(f"  {'compared':<24}{result['compared']:>6}{span}")
    lines.append(f"  {'  bit-identical':<24}{result['bit_identical']:>6}")
    lines.append(f"  {'  different':<24}{result['different']:>6}" + (
        f"  (first at step {result['first_different_step']}, max |difference| "
        f"{result['max_abs_difference_rad']:.3g})" if result["different"] else ""))  # fmt: skip
    lines.append(f"  {'only recorded':<24}{len(result['only_recorded_steps']):>6}")
    lines.append(f"  {'only re-run':<24}{len(result['only_rerun_steps']):>6}")
    lines.append("")
    if result["recorded_skipped_steps"]:
        lines.append(f"  the recorded {node} skipped steps {_listing(result['recorded_skipped_steps'], first_different)} "
                     f"(overrun policy 'skip'); their {trigger}s were withheld, so the re-run leaves its state alone "
                     "there too")  # fmt: skip
    extra = sorted(set(result[f"rerun_missing_{trigger}_ticks"]) - set(result[f"{trigger}s_withheld"]))
    lacked = [f"lacked the {trigger}s of ticks {_listing(extra, first_tick)}"] if extra else []
    if result["rerun_skipped_steps"]:
        lacked.append(f"skipped steps {_listing(result['rerun_skipped_steps'], first_different)}")
    if lacked:
        lines.append(f"  the re-run itself {' and '.join(lacked)} (a loaded machine): a difference from there on is "
                     "the re-run's, not the recording's")  # fmt: skip
    tet = result.get("rerun_tet_us") or {}
    if tet:
        lines.append(f"  re-run {node}: TET p50 {tet['p50']:.0f} us, p99 {tet['p99']:.0f} us, max {tet['max']:.0f} us, "
                     f"{result['rerun_misses']} misses, {result[f'rerun_missing_{trigger}s']} missing {trigger}s")  # fmt: skip
    if result["equal"]:
        verdict = f"EQUAL: the re-run {node}'s {signal}s equal the recorded ones bit for bit"
    elif not result[f"recorded_{signal}s"] and not result[f"rerun_{signal}s"]:
        verdict = _nothing_compared(result, node, signal)
    else:
        verdict = f"DIFFERENT: the re-run {node}'s {signal}s do not all equal the recorded ones"
    lines.append(f"  result: {verdict}")
    lines.append(f"  files: {result['out_dir']} (comparison.json, run.json, {node}.log, {node}.npz)")
    return "\n".join(lines)


# ====================================================================== the command
def run_replay(args) -> int:
    speed = 1.0 if args.speed is None else args.speed
    if args.rerun_node and args.speed is not None and args.speed != 1.0:
        raise ReplayUsageError(f"--speed {args.speed:g} with --rerun-node: the node runs on its own real-time "
                               "clock, so the recording plays at its original pace (--speed 1)")  # fmt: skip
    if args.save and not str(args.save).endswith(".rrd"):
        raise ReplayUsageError(f"--save {args.save}: the file name must end in .rrd")
    live = args.live
    if not (args.save or live or args.rerun_node):
        live = "auto"
    read_started = time.monotonic()
    loaded = load(args.recording)
    read_s = time.monotonic() - read_started
    if loaded.truncated:
        print(f"rt-target replay: warning: {loaded.path} is truncated (its writer did not finish it): "
              "playing the complete chunks that survived", file=sys.stderr)  # fmt: skip
    recording_dir = Path(args.recording).resolve().parent
    rerun_out = Path(args.out) if args.out else recording_dir / f"replay-{args.rerun_node or 'view'}"
    _check_writable(args.save, rerun_out if args.rerun_node else None)
    player = rec = viewer = None
    status = _status_line()
    try:
        if live or args.save:
            player = Player(loaded)
            rec, layout, viewer, url = _rerun_target(player, loaded, args.save, live, rerun_out if args.rerun_node else
                                                     Path(tempfile.gettempdir()))  # fmt: skip
            if url:
                print(f"rt-target replay: live view: {url}", file=sys.stderr, flush=True)
        if args.rerun_node:
            rerun = TaskRerun(loaded, rerun_out, args.rerun_node, realtime=False if args.no_realtime else None)
            on_step = None
            if player is not None:
                started = time.monotonic()

                def play_along():
                    player.advance_to(player.first_ns + (time.monotonic() - started) * 1e9)
                    player.layout.flush()

                on_step = play_along

            comparison = rerun.run(on_step, status if sys.stderr.isatty() else None)
            status("")
            if player is not None:
                player.advance_to(float("inf"))
                player.layout.finish()
            result = comparison.result()
            (rerun_out / "comparison.json").write_text(json.dumps(result, indent=2) + "\n")
            print(json.dumps(result, indent=2) if args.json else comparison_table(result, loaded))
            code = 0 if result["equal"] else 1
        else:
            wall = play(player, speed)
            rate = f"{player.span_s / wall:.1f}x real time" if wall > 0 else "instant"
            target = " and ".join(x for x in (args.save and f"saved to {args.save}", live and "sent to the viewer") if x)
            print(f"rt-target replay: {player.rows} rows ({player.span_s:.2f} s of recording) played in {wall:.2f} s "
                  f"({rate}) after {read_s:.2f} s reading the file; {target}")  # fmt: skip
            code = 0
        if rec is not None:
            rec.flush(timeout_sec=10.0)
            rec.disconnect()
            rec = None
        if viewer is not None and viewer.mode == "serve" and sys.stdin.isatty() and sys.stdout.isatty():
            print("rt-target replay: playback done; the web viewer stays up until Ctrl-C", file=sys.stderr)
            try:
                while viewer.process.poll() is None:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
        return code
    finally:
        if rec is not None:
            rec.disconnect()
        if viewer is not None and viewer.mode == "serve":
            viewer.stop()


def _check_writable(save: str | None, out_dir: Path | None) -> None:
    """A file or folder we cannot write is the user's to fix: say so before anything runs."""
    if out_dir is not None:
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / ".write-test").touch()
            (out_dir / ".write-test").unlink()
        except OSError as exc:
            raise ReplayUsageError(f"--out {out_dir}: cannot write there ({exc.strerror or exc})") from None
    if save:
        try:
            Path(save).parent.mkdir(parents=True, exist_ok=True)
            with open(save, "ab"):
                pass
        except OSError as exc:
            raise ReplayUsageError(f"--save {save}: cannot write there ({exc.strerror or exc})") from None


def _status_line():
    def show(text: str) -> None:
        if sys.stderr.isatty():
            sys.stderr.write("\r\033[K" + (f"rt-target replay: {text}" if text else ""))
            sys.stderr.flush()

    return show
