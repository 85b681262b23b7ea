"""What every node process shares: joining a run, going real-time, the start handshake,
stopping on a signal, and handing its results back.

The handshake with the launcher runs over the node's stdin and stdout, one JSON object
per line: the node prints {"ready": ...} when it is set up and connected, then reads
{"start_ns": t0}; at the end it writes its arrays to <run_dir>/<node>.npz and prints
{"done": ...}. Diagnostics go to stderr, which the launcher keeps in <run_dir>/<node>.log.

A node never outlives its launcher: the kernel sends it SIGTERM when the launcher dies
(PR_SET_PDEATHSIG, even by SIGKILL), and SIGTERM, SIGINT and SIGHUP all end its loop
cleanly. An orphaned node still writes its results, then removes the run's private
directory (its shared memory), which no launcher is left to remove. Process exit gives
back the real-time settings (SCHED_FIFO, locked memory, the cpu_dma_latency request).
"""

from __future__ import annotations

import atexit
import ctypes
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

import numpy as np

from rt_target.core.json_files import replace_atomically
from rt_target.transport.credentials import Credentials
from rt_target.runtime.heartbeat import Heartbeat
from rt_target.runtime.spawn import LAUNCHER_PID_ENV
from rt_target.runtime.realtime import RealtimeRequest, apply_realtime, available_cpus, other_cpus, pin_thread, tune_helper_threads
from rt_target.runtime.run_config import IO_THREAD_PRIORITY, RunConfig
from rt_target.transport.sessions import Topics, open_session
from rt_target.transport.wire import Forged, WireError, decode, encode_event

PR_SET_PDEATHSIG = 1


def die_with_launcher() -> bool:
    """Ask for SIGTERM when the launcher dies; False if it is gone already."""
    expected = os.environ.get(LAUNCHER_PID_ENV)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        pass
    return expected is None or os.getppid() == int(expected)


class NodeRuntime:
    def __init__(self, name: str, config_path: str, speaks_for: str | None = None):
        """`speaks_for`: the task whose key tags what this node publishes (the clock task's
        I/O process speaks for the clock task); its own name by default."""
        self.name = name
        self.config = RunConfig.load(config_path)
        self.index = self.config.index(name)
        self.scenario = self.config.scenario()
        self.settings = self.config.nodes[name]
        self.topics = Topics(self.config.run_id)
        self.credentials = Credentials.load(self.config.private_dir)
        self.key = self.credentials.key(speaks_for or name)  # tags what this node publishes
        self._owner_keys: dict[str, bytes] = {}
        self.forged = 0  # messages whose tag did not verify (dropped)
        self.heartbeat = Heartbeat(self.config.heartbeat_path, len(self.config.nodes))
        self.session = None
        self.stop_requested = False
        self.loop = None
        self.wire_errors = 0
        self.realtime_report = None
        self.launcher_gone = False
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, self._on_signal)
        if not die_with_launcher():
            self._on_signal(signal.SIGTERM, None)

    def _on_signal(self, signum, frame):
        self.stop_requested = True
        if self.loop is not None:
            self.loop.stop_requested = True

    @property
    def orphaned(self) -> bool:
        """The launcher that started this node is gone (it died, or its pipe broke)."""
        expected = os.environ.get(LAUNCHER_PID_ENV)
        return self.launcher_gone or (expected is not None and os.getppid() != int(expected))

    def task_timing(self, period_ticks: int) -> tuple[int, int]:
        """(steps, period in ns) of a task that runs every `period_ticks` ticks of the clock task."""
        n_steps = -(-self.config.end_tick // period_ticks)
        return n_steps, period_ticks * 1_000_000_000 // self.scenario.tick_hz

    def publish_recording(self, publishers: dict, records: bool = True) -> tuple:
        """Declare the record and event publishers (when the run records) and wait until every
        publisher in `publishers`, and those, has a subscriber. `records` False: events only,
        for a node whose records the recorder reads from shared columns."""
        pub_record, pub_event = self.recording_publishers(records)
        if pub_event is not None:
            publishers = {**publishers, "event": pub_event}
        if pub_record is not None:
            publishers = {**publishers, "record": pub_record}
        self.wait_for_subscribers(publishers)
        return pub_record, pub_event

    def log(self, message: str) -> None:
        try:
            print(f"[{self.name}] {message}", file=sys.stderr, flush=True)
        except OSError:  # a full disk under the node's log: the message is lost, the node goes on
            pass

    def open_transport(self):
        """Zenoh's I/O threads start here, before this thread is pinned, and inherit the
        affinity it has now: every CPU but the plant's, which stays the plant's alone."""
        plant_cpu = self.config.nodes[self.config.clock].cpu
        if self.config.realtime and plant_cpu is not None:
            try:
                pin_thread(other_cpus({plant_cpu}))
            except OSError:
                pass  # go_realtime reports what could not be applied
        self.session = open_session(self.name, self.config.endpoint_plan, self.credentials, self.config.tls())
        atexit.register(self.close_session)  # however the node ends: an open zenoh session can hang the interpreter's exit
        return self.session

    def close_session(self) -> None:
        session, self.session = self.session, None
        if session is not None:
            try:
                session.close()
            except Exception:  # noqa: BLE001 - closing on the way out; nothing left to tell
                pass

    def recording_publishers(self, records: bool = True) -> tuple:
        """(record publisher, event publisher), or None for what the run does not record."""
        if not self.config.record:
            return None, None
        record = self.session.declare_publisher(self.topics.record(self.name), express=True) if records else None
        self._event_publisher = self.session.declare_publisher(self.topics.event(self.name), express=True)
        return record, self._event_publisher

    def event(self, kind: str, tick: int, **detail) -> None:
        """One event for the recording (rare: a miss, a fallback, a model)."""
        publisher = getattr(self, "_event_publisher", None)
        if publisher is not None:
            publisher.put(encode_event(tick, {"node": self.name, "kind": kind, "tick": tick, **detail}, self.key))

    def wait_for_subscribers(self, publishers: dict, timeout_s: float = 30.0) -> None:
        """Block until every publisher has a matching subscriber, so no early message is lost."""
        deadline = time.monotonic() + timeout_s
        for name, publisher in publishers.items():
            while not publisher.matching_status.matching:
                if time.monotonic() > deadline or self.stop_requested:
                    raise RuntimeError(f"no subscriber for {name} after {timeout_s:.0f} s")
                time.sleep(0.005)

    def go_realtime(self) -> dict:
        """Call once the transport is connected (its threads exist) and the node is warm."""
        if not self.config.realtime:
            self.realtime_report = {"applied": [], "not_applied": ["real-time settings (disabled with --no-realtime)"]}
            return self.realtime_report
        request = RealtimeRequest(cpu=self.settings.cpu, fifo_priority=self.settings.fifo_priority)
        report = apply_realtime(request)
        plant_cpu = self.config.nodes[self.config.clock].cpu
        io_cpus = other_cpus({plant_cpu}) if plant_cpu is not None else available_cpus()
        problems = tune_helper_threads(io_cpus, IO_THREAD_PRIORITY if self.settings.fifo_priority else None)
        if problems:
            report.not_applied.append(f"I/O thread priority ({problems[0]})")
        else:
            report.applied.append(f"I/O threads on CPUs {sorted(io_cpus)} at SCHED_FIFO {IO_THREAD_PRIORITY}")
        self.realtime_report = report.to_dict()
        return self.realtime_report

    def ready_and_wait_start(self) -> int:
        self.heartbeat.set_phase(self.index, Heartbeat.READY)
        self._emit({"ready": self.name, "realtime": self.realtime_report})
        line = sys.stdin.readline()
        if not line or self.stop_requested:
            self.launcher_gone = not line
            self.close_session()
            self.remove_private_dir_if_orphaned()
            raise SystemExit(f"[{self.name}] the launcher went away (or stopped the run) before the start")
        t0_ns = int(json.loads(line)["start_ns"])
        self.heartbeat.set_phase(self.index, Heartbeat.LOOPING)
        return t0_ns

    def owner_key(self, key_expr) -> bytes:
        """The message key of the node that owns `key_expr` (an unknown owner: no key verifies)."""
        owner = self.topics.owner(key_expr) or ""
        if owner not in self._owner_keys:
            self._owner_keys[owner] = self.credentials.key(owner) if owner else b"\0" * 32
        return self._owner_keys[owner]

    def decode(self, sample, kind: int):
        """Decode and authenticate a received zenoh sample; a bad message is counted and None
        returned, whatever its bytes."""
        try:
            return decode(sample.payload.to_bytes(), kind, self.owner_key(sample.key_expr))[1]
        except WireError as exc:
            self.count_dropped(sample.key_expr, exc)
            return None

    def count_dropped(self, key_expr, exc: WireError) -> None:
        self.wire_errors += 1
        self.forged += isinstance(exc, Forged)
        if self.wire_errors <= 3:
            self.log(f"dropped a message on {key_expr}: {exc}")

    def finish(self, arrays: dict[str, np.ndarray], summary: dict) -> None:
        """Write the node's arrays and report; a full or failing disk is reported, not raised."""
        summary = {**summary, "wire_errors": self.wire_errors, "forged_messages": self.forged,
                   "stopped_early": self.stop_requested}  # fmt: skip
        path = Path(self.config.run_dir) / f"{self.name}.npz"
        self.heartbeat.set_phase(self.index, Heartbeat.WRITING)
        self.wait_for_the_other_loops()
        try:
            save_arrays(path, arrays)
        except OSError as exc:
            summary["log_error"] = f"{path.name} not written ({exc.strerror or exc})"
            self.log(summary["log_error"])
        self.heartbeat.set_phase(self.index, Heartbeat.FINISHED)
        self._emit({"done": self.name, "summary": summary, "file": str(path)})
        self.close_session()
        self.remove_private_dir_if_orphaned()

    def tell_launcher(self, message: dict) -> None:
        """A line for the launcher at once (a departure: the run must end)."""
        self._emit(message)

    def remove_private_dir_if_orphaned(self) -> None:
        """With the launcher gone, nobody else removes the run's shared memory."""
        if self.orphaned:
            shutil.rmtree(self.config.private_dir, ignore_errors=True)

    def wait_for_the_other_loops(self, timeout_s: float = 2.0) -> None:
        """Tear nothing down while another task still flies. Closing a session sets every
        peer's transport threads working, and on the shared CPU those outrank the MPC: the
        DMDc, done 100 ms before the end, woke the MPC's last step 10 ms late (in three
        default runs of four, always at the same tick)."""
        others = [self.config.index(n) for n in self.config.task_nodes if n != self.name]
        deadline = time.monotonic() + timeout_s
        while not self.stop_requested and time.monotonic() < deadline:
            if all(self.heartbeat.phase(i) != Heartbeat.LOOPING for i in others):
                return
            time.sleep(0.001)

    def _emit(self, obj: dict) -> None:
        try:
            sys.stdout.write(json.dumps(obj) + "\n")
            sys.stdout.flush()
        except (BrokenPipeError, OSError):  # the launcher is gone; finish without it
            self.launcher_gone = True


def to_master_time(path: Path, shift_ns: int) -> None:
    """A node's .npz from another host, its loop's stamps moved into master time (what was
    never stamped, a skipped step's 0, stays 0)."""
    from rt_target.runtime.loop import TIMES

    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    for name in TIMES:
        key = f"timing_{name}"
        if key in arrays:
            stamps = arrays[key]
            arrays[key] = np.where(stamps != 0, stamps + shift_ns, 0).astype(stamps.dtype)
    save_arrays(path, arrays)


def save_arrays(path: Path, arrays: dict) -> None:
    """np.savez through a temporary file: a full disk leaves no torn .npz behind."""
    replace_atomically(path, lambda f: np.savez(f, **arrays))
