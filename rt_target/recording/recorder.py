"""The recorder process: every record, event and output of a run into one run.mcap.

Why a process of its own rather than each node writing a file: compression and file I/O
then never run in a real-time loop. It reads the clock task's ticks from its shared
columns, a file mapping the clock task writes each tick anyway (shared_columns.py:
publishing them cost the plant's tick hundreds of microseconds), and subscribes over
zenoh to the other tasks' record batches (a few microseconds of copying in loops of 10
and 100 ms), to every node's events and to every task's outputs (commands, models).
It runs at normal priority, niced, off the clock task's CPU, and the transport drops
rather than blocks if it ever falls behind (each batch carries its first step, so a lost
one shows as a gap event).

The file is chunked (64 KiB, zstd): a recorder killed with SIGKILL leaves every complete
chunk readable, about 0.1 s of data at most lost (tests/test_recording.py kills one). Ended normally or by
SIGTERM, it writes the summary and index, so readers can seek.

A writer thread does the file's writes, so the recorder's loop (and its heartbeat) never
waits on the disk. If the disk falls behind by more than WRITE_QUEUE_BATCHES, batches are
dropped and counted as a gap; a full or failing disk stops the file where it is (every
complete chunk stays readable) and the recorder says so in its summary. A message that
does not decode or authenticate is dropped and counted, whatever its bytes.
"""

from __future__ import annotations

import json
import os
import queue
import sys
import threading
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rt_target.runtime.heartbeat import Heartbeat
from rt_target.runtime.node import NodeRuntime
from rt_target.runtime.run_config import RECORDER
from rt_target.runtime.realtime import other_cpus, pin_thread
from rt_target.recording import schemas
from rt_target.recording.foxglove import CHANNEL_NOTES, FoxgloveChannels
from rt_target.recording.messages import TASK_FILE_PREFIX
from rt_target.reports.provenance import provenance, version
from rt_target.core.flight import PHASE_NAMES
from rt_target.core.phases import timed_phases
from rt_target.runtime.records import clock_columns, decode_batch, task_columns
from rt_target.runtime.shared_columns import SharedColumns
from rt_target.transport.wire import KIND_EVENT, KIND_RECORD, SIGNAL_KINDS, WireError, decode

CHUNK_BYTES = 64 * 1024
WRITE_QUEUE_BATCHES = 4096  # each a loop's worth of messages: tens of seconds of a run
IDLE_SLEEP_S = 0.002
DRAIN_QUIET_S = 0.3  # after "finish": stop once nothing has arrived for this long
CLOCK_ROWS_AT_ONCE = 50


def provenance_metadata() -> dict[str, str]:
    """What ran and where, as MCAP metadata (string to string; the packages as JSON)."""
    p = provenance()
    return {k: json.dumps(v) if isinstance(v, dict) else str(v) for k, v in p.items()}


TIME_COLUMNS = ("release_ns", "wake_ns", "start_ns", "end_ns")  # CLOCK_MONOTONIC stamps of a record


class McapRecording:
    """The MCAP writer with our channels registered, and per-topic counts."""

    def __init__(self, path: Path, metadata: dict[str, str], attachments: dict[str, str],
                 channels: dict[str, str], extra_schemas: dict[str, dict],
                 binary_channels: dict[str, tuple[str, str, bytes]] | None = None,
                 channel_notes: dict[str, str] | None = None):  # fmt: skip
        """`channels`: topic -> schema name; `extra_schemas`: the schemas beyond schemas.SCHEMAS
        (the clock task's ticks); `binary_channels`: topic -> (schema name, encoding, schema
        data) of channels in another encoding (Foxglove's protobuf), `channel_notes` their
        description (channel metadata)."""
        self.path = path
        self._file = open(path, "wb")
        self.writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=f"rt-target {version()}")
        schema_ids = {
            name: self.writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            for name, schema in {**schemas.SCHEMAS, **extra_schemas}.items()
        }
        self.channels = {
            topic: self.writer.register_channel(topic, "json", schema_ids[schema]) for topic, schema in channels.items()
        }
        for topic, (name, encoding, data) in (binary_channels or {}).items():
            schema_id = self.writer.register_schema(name, encoding, data)
            notes = {"description": (channel_notes or {}).get(topic, "")}
            self.channels[topic] = self.writer.register_channel(topic, encoding, schema_id, notes)
        self.counts = dict.fromkeys(self.channels, 0)
        self.writer.add_metadata("run", metadata)
        self.writer.add_metadata("provenance", provenance_metadata())
        now = time.time_ns()
        for name, text in attachments.items():
            self.writer.add_attachment(now, now, name, "text/plain", text.encode())

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        count = self.counts[topic]
        self.writer.add_message(self.channels[topic], log_time_ns, data, publish_time_ns or log_time_ns, count)
        self.counts[topic] = count + 1

    def close(self) -> None:
        self.writer.finish()
        self._file.close()


class WriterThread(threading.Thread):
    """Writes the recorder's batches of messages into the file, in order, off its loop."""

    def __init__(self, recording: McapRecording):
        super().__init__(daemon=True, name="mcap-writer")
        self.recording = recording
        self.queue: "queue.Queue[list | None]" = queue.Queue(maxsize=WRITE_QUEUE_BATCHES)
        self.error: str | None = None
        self.dropped_messages = 0

    def put(self, batch: list) -> bool:
        """Queue a batch; False (and counted) when the disk is that far behind or failed."""
        if self.error is None:
            try:
                self.queue.put_nowait(batch)
                return True
            except queue.Full:
                pass
        self.dropped_messages += len(batch)
        return False

    def run(self) -> None:
        while (batch := self.queue.get()) is not None:
            if self.error is not None:
                continue
            try:
                for message in batch:
                    self.recording.write(*message)
            except OSError as exc:
                self.error = f"the recording stopped: {exc.strerror or exc}"
        if self.error is None:
            try:
                self.recording.close()
            except OSError as exc:
                self.error = f"the recording's index was not written: {exc.strerror or exc}"

    def finish(self, timeout_s: float = 60.0) -> None:
        self.queue.put(None)
        self.join(timeout_s)
        if self.is_alive():
            self.error = self.error or f"the disk did not take the rest of the recording within {timeout_s:.0f} s"


class Recorder:
    """Turns what the nodes send into the recording's messages, for the graph that runs."""

    def __init__(self, rt: NodeRuntime):
        self.rt = rt
        config = rt.config
        scenario = rt.scenario
        graph = scenario.graph
        self.clock = config.clock
        self.clock_cls = graph.task_class(self.clock)
        self.dt_s = scenario.tick_s
        self.tick_ns = 1_000_000_000 // scenario.tick_hz
        tasks = config.task_nodes
        self.periods = {name: (self.tick_ns * config.nodes[name].period_ticks, config.nodes[name].period_ticks)
                        for name in tasks}  # fmt: skip
        self.offsets_ns = {name: config.nodes[name].offset_us * 1000 for name in tasks}
        # What each task but the clock writes (the clock task's samples and frames are its ticks).
        self.outputs = {name: dict(graph.task_class(name).outputs) for name in tasks if name != self.clock}
        # Each task's record batch layout: its timing, accounting and timed phases (the MPC's solve).
        self.phases = {name: timed_phases(graph.task_class(name)) for name in tasks if name != self.clock}
        self.layouts = {name: task_columns(phases) for name, phases in self.phases.items()}
        self.epoch_offset_ns = time.time_ns() - time.monotonic_ns()
        # A node on another host stamps with that host's clock: made master time on arrival.
        self.to_master_ns = {name: config.to_master_ns(name) for name in config.node_names}
        self.t0_ns = None
        self.next_step = {}
        self.last_phase = None
        self.gaps = []
        self.dropped = 0
        schema_name, schema = self.clock_cls.tick_schema
        self.foxglove = FoxgloveChannels(self.write, self.clock_cls, self.dt_s)
        self.file = McapRecording(
            Path(config.run_dir) / "run.mcap",
            {"run_id": config.run_id, "scenario": scenario.name, "controller": scenario.controller,
             "noise_case": scenario.noise.case, "seed": str(scenario.noise.seed),
             "tick_ns": str(self.tick_ns), "end_tick": str(config.end_tick),
             "run_config": json.dumps(_config_dict(config))},
            scenario_attachments(config.scenario_path),
            schemas.channels(self.clock, schema_name, tasks, self.outputs), {schema_name: schema},
            self.foxglove.topics, CHANNEL_NOTES,
        )  # fmt: skip
        self.writer = WriterThread(self.file)
        self.writer.start()
        self._batch: list = []
        self.live = None
        if config.live:
            from rt_target.recording.live import LiveView

            self.live = LiveView(config.live, scenario, Path(config.run_dir), tasks=tasks,
                                 cpus={name: config.nodes[name].cpu for name in tasks})  # fmt: skip

    def epoch(self, monotonic_ns: int) -> int:
        return monotonic_ns + self.epoch_offset_ns

    def tick_time(self, tick: int) -> int:
        return self.epoch(self.t0_ns + tick * self.tick_ns)

    def release_time(self, task: str, step: int) -> int:
        """A task's step's release, as its loop plans it."""
        return self.epoch(self.t0_ns + self.offsets_ns[task] + step * self.periods[task][0])

    def subscriptions(self) -> list[str]:
        """The key expressions it records: every node's records and events, and every output
        of a task but the clock's."""
        prefix = self.rt.topics.prefix
        keys = [f"{prefix}/*/record", f"{prefix}/*/event"]
        for task, outs in self.outputs.items():
            keys += [self.rt.topics.output(task, signal) for signal in outs.values() if signal in schemas.OUTPUT_SCHEMAS]
        return keys

    # ---------------------------------------------------------------- messages
    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """A message for the file: gathered, and handed to the writer thread by `flush`."""
        self._batch.append((topic, log_time_ns, data, publish_time_ns))

    def flush(self) -> None:
        if self._batch:
            self.writer.put(self._batch)
            self._batch = []

    def on_sample(self, sample) -> None:
        """A record batch, an event or an output; anything that does not decode, authenticate
        or parse is dropped and counted, with an event saying why."""
        key = str(sample.key_expr)
        try:
            owner = self.rt.topics.owner(key)
            leaf = key.rsplit("/", 1)[-1]
            kind = _KINDS.get(leaf)
            if owner is None or kind is None:
                raise WireError(f"no recording of {key}")
            header, message = decode(sample.payload.to_bytes(), kind, self.rt.owner_key(key))
            if kind == KIND_RECORD:
                if owner not in self.periods or owner == self.clock:
                    raise WireError(f"a record batch from {owner}, which is no task of this run that sends them")
                self.on_rows(owner, decode_batch(message, self.layouts[owner]))
            elif kind == KIND_EVENT:
                self.event(message)
            elif message.effective_tick >= 0:  # tick -1: warm-up traffic
                self.on_output(owner, leaf, header, message)
        except Exception as exc:  # noqa: BLE001 - no payload may stop the recorder
            self.dropped += 1
            self.rt.count_dropped(key, exc if isinstance(exc, WireError) else WireError(f"{type(exc).__name__}: {exc}"))
            if self.dropped <= 100:
                self.event({"node": "recorder", "kind": "dropped_message", "tick": -1, "detail": f"{key}: {exc}"})

    def on_output(self, task: str, signal: str, header, message) -> None:
        if task not in self.outputs:
            raise WireError(f"an output of {task}, which is no task of this run")
        if signal == "command":
            period_ns, period_ticks = self.periods[task]
            self.write(f"/{task}/command", self.release_time(task, message.step),
                       schemas.command_message(message, period_ticks),
                       self.epoch(header.sender_time_ns + self.to_master_ns.get(task, 0)))  # fmt: skip
        elif signal == "model":
            self.write(f"/{task}/model", self.tick_time(header.tick), schemas.model_message(message))
            if self.live is not None:
                self.live.on_model(message.effective_tick, message.model.A, message.model.dt_s)

    def on_rows(self, node: str, rows: dict) -> None:
        """Consecutive steps of one node's records, from a batch or from the clock task's columns."""
        first = int(rows["step"][0])
        expected = self.next_step.get(node, 0)
        if first != expected:
            gap = {"node": "recorder", "kind": "gap", "tick": -1, "task": node, "from_step": expected, "to_step": first}
            self.gaps.append(gap)
            self.event(gap)
        self.next_step[node] = first + len(rows["step"])
        shift = self.to_master_ns.get(node, 0)
        if shift:
            rows = {k: (v + shift if k in TIME_COLUMNS else v) for k, v in rows.items()}
        period_ns, ticks_per_step = self.periods[node]
        if node == self.clock:
            topic = f"/{node}/tick"
            for tick, message, end in zip(rows["step"].tolist(), self.clock_cls.tick_messages(rows, self.dt_s),
                                          rows["end_ns"].tolist()):  # fmt: skip
                self.write(topic, self.tick_time(tick), message, self.epoch(end))
            if "phase" in rows:
                self._phase_events(node, rows)
            self.foxglove.clock_rows(rows, self.tick_time)
        for i, message in schemas.timing_messages(node, rows, period_ns, ticks_per_step, self.phases.get(node, ())):
            self.write(f"/{node}/timing", self.epoch(int(rows["release_ns"][i])), message, self.epoch(int(rows["end_ns"][i])))
        if self.live is not None:
            self.live.on_rows(node, rows)

    def _phase_events(self, node: str, rows) -> None:
        for tick, phase in zip(rows["step"].tolist(), rows["phase"].tolist()):
            if phase != self.last_phase:
                self.last_phase = phase
                self.event({"node": node, "kind": "phase", "tick": tick, "phase": PHASE_NAMES[phase]})

    def event(self, event: dict) -> None:
        tick = int(event.get("tick", -1))
        when = self.tick_time(tick) if tick >= 0 and self.t0_ns is not None else time.time_ns()
        run_time_s = (time.monotonic_ns() - self.t0_ns) / 1e9 if self.t0_ns is not None else None
        self.write("/events", when, schemas.event_message(event, self.dt_s, run_time_s))
        self.foxglove.event(event, when)
        if self.live is not None:
            self.live.on_event(event)

    def close(self) -> dict:
        if self.live is not None:
            self.live.close()
        if self.writer.dropped_messages:  # said in the file too, while it can still be
            self.event({"node": "recorder", "kind": "gap", "tick": -1, "task": "recorder",
                        "detail": f"{self.writer.dropped_messages} messages dropped: the disk fell behind"})  # fmt: skip
        self.flush()
        self.writer.finish()
        out = {"file": str(self.file.path), "messages": self.file.counts, "gaps": len(self.gaps),
               "dropped_messages": self.dropped, "lost_to_the_disk": self.writer.dropped_messages}  # fmt: skip
        if self.writer.error:
            out["error"] = self.writer.error
        return out


_KINDS = {"record": KIND_RECORD, "event": KIND_EVENT, **SIGNAL_KINDS}


def scenario_attachments(path) -> dict[str, str]:
    """The default scenario and every layer laid over it, so the file tells what ran; and a
    layer's own task modules, so that a replay elsewhere re-runs the same code."""
    from rt_target.config.bundle import bundle
    from rt_target.config.scenario import default_scenario_text

    texts = {"default.toml": default_scenario_text()}
    for i, layer in enumerate(bundle(path)):
        texts[f"layer{i + 1}-{layer['name']}"] = layer["text"]
        for module, text in layer["modules"].items():
            texts[f"{TASK_FILE_PREFIX}{module}"] = text
    return texts


def _config_dict(config) -> dict:
    from dataclasses import asdict

    return asdict(config)


def run(config_path: str) -> int:
    rt = NodeRuntime(RECORDER, config_path)
    clock_cpu = rt.config.nodes[rt.config.clock].cpu
    if clock_cpu is not None:
        try:
            pin_thread(other_cpus({clock_cpu}))
        except OSError:
            pass
    os.nice(10)  # below the transport's own threads, which share the CPU
    recorder = Recorder(rt)
    session = rt.open_transport()
    subscribers = [session.declare_subscriber(key) for key in recorder.subscriptions()]
    rt.realtime_report = {"applied": ["nice 10, off the clock task's CPU"], "not_applied": []}

    from_launcher: "queue.Queue[dict]" = queue.Queue()
    rt.heartbeat.set_phase(rt.index, 1)
    live_url = getattr(recorder.live, "url", None)
    rt._emit({"ready": rt.name, "realtime": rt.realtime_report, "live_url": live_url})
    start = json.loads(sys.stdin.readline() or "{}")
    if "start_ns" not in start:
        raise SystemExit("[recorder] the launcher went away before the start")
    recorder.t0_ns = int(start["start_ns"])
    rt.heartbeat.set_phase(rt.index, 2)
    threading.Thread(target=_read_launcher, args=(from_launcher,), daemon=True).start()

    clock = rt.config.clock
    clock_rows = SharedColumns(clock_columns(recorder.clock_cls), rt.config.end_tick, rt.config.columns_path(clock),
                               create=False)  # fmt: skip
    finishing_since = None
    last_arrival = time.monotonic()
    beats = 0
    while True:
        got = 0
        # In batches as before (a message per tick either way); all that is left once finishing.
        if (rows := clock_rows.take(1 if finishing_since else CLOCK_ROWS_AT_ONCE)) is not None:
            recorder.on_rows(clock, rows)
            got += len(rows["step"])
        for subscriber in subscribers:
            while (sample := subscriber.try_recv()) is not None:
                recorder.on_sample(sample)
                got += 1
        while not from_launcher.empty():
            message = from_launcher.get_nowait()
            if "event" in message:
                recorder.event(message["event"])
            if message.get("finish") or message.get("eof"):
                finishing_since = finishing_since or time.monotonic()
        now = time.monotonic()
        if got:
            last_arrival = now
        if rt.stop_requested and finishing_since is None:
            finishing_since = now
        if finishing_since is not None and now - max(last_arrival, finishing_since) > DRAIN_QUIET_S:
            break
        recorder.flush()
        if recorder.live is not None:
            recorder.live.flush()
        beats += 1
        rt.heartbeat.beat(rt.index, beats)
        if not got:
            time.sleep(IDLE_SLEEP_S)
    rt.heartbeat.set_phase(rt.index, Heartbeat.WRITING)  # the file's index can take a while to write
    summary = recorder.close()
    rt.finish({}, summary)
    return 0


def _read_launcher(messages: "queue.Queue[dict]") -> None:
    for line in sys.stdin:
        try:
            messages.put(json.loads(line))
        except json.JSONDecodeError:
            continue
    messages.put({"eof": True})
