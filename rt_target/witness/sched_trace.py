"""The kernel's scheduler events on the tasks' CPUs for a whole run, through tracefs
(`rt-target run --trace`, root): every sched_switch and sched_wakeup, so that an execution
profile shows, for each step, when its thread was off its CPU and who had the CPU then.

The capture is a tracefs instance of its own (instances/rt-target-<run id>), so it leaves
the machine's main trace buffer and any other tracer alone: the `mono` trace clock (the
CLOCK_MONOTONIC the loops stamp with), only the tasks' CPUs (tracing_cpumask), each
event with its thread group (record-tgid, to tell whose process a thread is), a buffer
per CPU sized for the run, and no overwriting: when the buffer fills, later events are
dropped and counted rather than the earliest lost, and the report says up to when the
trace is whole. Nothing reads the buffer during the run (a reader would be one more
thread on the tasks' CPUs); the kernel's text of it is parsed once the run is over.
Text timestamps are whole microseconds.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import time
from pathlib import Path

import numpy as np

from rt_target.recording.sched_events import SWITCH, WAKEUP, save_trace

TRACEFS = Path("/sys/kernel/tracing")
EVENTS = ("sched/sched_switch", "sched/sched_wakeup")
# Buffer per CPU and second of run, 60 bytes an event. Measured on the 2-core VM: 330 KB/s
# on a CPU with no task of ours beside light other work, the plant's 1 kHz about 180 KB/s
# more, and up to 5 MB/s (80 000 switches a second) while other work switched hard.
KB_PER_CPU_SECOND = 8192
MIN_BUFFER_KB, MAX_BUFFER_KB = 16 * 1024, 512 * 1024
MARGIN_S = 5.0  # the capture starts just before the run's t0 and stops once its nodes ended
MARKER = "rt-target monotonic_ns="

_LINE = re.compile(r"^\s*(?P<comm>.*?)-(?P<pid>\d+)\s+(?:\(\s*(?P<tgid>[\d-]+)\)\s+)?\[(?P<cpu>\d+)\]\s+\S+\s+"
                   r"(?P<s>\d+)\.(?P<us>\d{6}): (?P<event>[a-z_]+): (?P<rest>.*)$")  # fmt: skip
_SWITCH = re.compile(r"prev_comm=(.*) prev_pid=(\d+) prev_prio=(-?\d+) prev_state=(\S+) ==> "
                     r"next_comm=(.*) next_pid=(\d+) next_prio=(-?\d+)$")  # fmt: skip
_WAKEUP = re.compile(r"comm=(.*) pid=(\d+) prio=(-?\d+) target_cpu=(\d+)$")


class SchedTraceUnavailable(Exception):
    """Why scheduler events cannot be captured here, in a line."""


def check_available() -> None:
    """Raise SchedTraceUnavailable unless this process can make a tracefs instance with the events."""
    if os.geteuid() != 0:
        raise SchedTraceUnavailable("needs root (tracefs): run it as root, or leave --trace out")
    mount_tracefs()
    for event in EVENTS:
        if not (TRACEFS / "events" / event / "enable").exists():
            raise SchedTraceUnavailable(f"this kernel's tracefs has no {event} event")
    if not (TRACEFS / "instances").is_dir():
        raise SchedTraceUnavailable(f"{TRACEFS}/instances is missing: this kernel's tracefs has no instances")


def mount_tracefs() -> None:
    if (TRACEFS / "trace_clock").exists():
        return
    proc = subprocess.run(["mount", "-t", "tracefs", "nodev", str(TRACEFS)], capture_output=True, text=True)
    if proc.returncode != 0 or not (TRACEFS / "trace_clock").exists():
        why = (proc.stderr.strip().splitlines() or ["mount failed"])[-1]
        raise SchedTraceUnavailable(f"tracefs is not mounted at {TRACEFS} and mounting it failed ({why})")


def cpu_mask(cpus) -> str:
    return format(sum(1 << cpu for cpu in cpus), "x")


class SchedTrace:
    """One run's capture: `start()` before the nodes start, `stop(path)` after they ended."""

    def __init__(self, name: str, cpus, seconds: float):
        self.name = name
        self.cpus = sorted(set(cpus))
        self.seconds = seconds
        self.buffer_kb = int(min(MAX_BUFFER_KB, max(MIN_BUFFER_KB, math.ceil((seconds + MARGIN_S) * KB_PER_CPU_SECOND))))
        self.dir = TRACEFS / "instances" / name
        self.started = False

    def _write(self, name: str, value: str) -> None:
        (self.dir / name).write_text(value)

    def start(self) -> None:
        check_available()
        self.dir.mkdir()
        try:
            self._write("tracing_on", "0")
            self._write("trace_clock", "mono")
            self._write("tracing_cpumask", cpu_mask(self.cpus))
            self._write("buffer_size_kb", str(self.buffer_kb))
            self._write("options/overwrite", "0")
            self._write("options/record-tgid", "1")
            for event in EVENTS:
                self._write(f"events/{event}/enable", "1")
            self._write("tracing_on", "1")
            self.mark()
        except OSError:
            self._remove()
            raise
        self.started = True

    def mark(self) -> None:
        """A marker carrying CLOCK_MONOTONIC as this process reads it: the trace clock is checked against it."""
        self._write("trace_marker", f"{MARKER}{time.monotonic_ns()}")

    def stop(self, path: Path) -> dict:
        """Stop, parse the buffer into `path` (.npz), remove the instance; the capture's report."""
        if not self.started:
            return {"available": False, "reason": "not captured: the run never started"}
        try:
            self.mark()
            self._write("tracing_on", "0")
            stats = {cpu: per_cpu_stats((self.dir / "per_cpu" / f"cpu{cpu}" / "stats").read_text()) for cpu in self.cpus}
            with open(self.dir / "trace", errors="replace") as text:
                trace = parse_trace(text)
        finally:
            self._remove()
        save_trace(path, trace)
        switches = int(np.count_nonzero(trace["kind"] == SWITCH))
        return {
            "available": True, "file": path.name, "cpus": self.cpus, "buffer_kb_per_cpu": self.buffer_kb,
            "clock": "mono", "events": int(trace["kind"].size), "sched_switch": switches,
            "sched_wakeup": int(trace["kind"].size) - switches,
            "dropped_events": sum(s.get("dropped events", 0) + s.get("overrun", 0) for s in stats.values()),
            "marker_lag_us": trace["marker_lag_us"], "per_cpu": {str(cpu): s for cpu, s in stats.items()},
            "whole_until_ns": trace["whole_until_ns"],
        }  # fmt: skip

    def abandon(self) -> None:
        """The run ended by an exception: the instance goes, its events unread."""
        self._remove()

    def _remove(self) -> None:
        try:
            (self.dir / "tracing_on").write_text("0")
            for event in EVENTS:
                (self.dir / "events" / event / "enable").write_text("0")
        except OSError:
            pass
        for _ in range(50):  # the instance is busy for a moment after its files were read
            try:
                self.dir.rmdir()
                return
            except FileNotFoundError:
                return
            except OSError:
                time.sleep(0.1)


def per_cpu_stats(text: str) -> dict:
    """per_cpu/cpuN/stats: its counters (entries, overrun, dropped events, ...) as numbers."""
    out = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        try:
            out[key.strip()] = int(value.strip())
        except ValueError:
            continue
    return out


def parse_trace(lines) -> dict:
    """The kernel's text of sched_switch and sched_wakeup (and our markers) as columns.

    Per event: `ts_ns`, `cpu`, `kind` (SWITCH, WAKEUP), `pid` (the thread switched out, or
    woken), `other` (the thread switched in, or the waker), `prio` and `other_prio` (kernel
    priorities: 0-99 real-time, 100-139 normal), `state` (of the thread switched out: R
    preempted, S sleeping, D ...), `target_cpu` (of a wake-up); `threads`: pid -> [comm,
    tgid or -1]; `marker_lag_us`: each of our markers' trace time less the CLOCK_MONOTONIC it
    carries, read just before it was written (a few to a few hundred microseconds, never
    less than 0 on one clock)."""
    ts, cpu, kind, pid, other, prio, other_prio, state, target = ([] for _ in range(9))
    threads: dict[int, list] = {}
    offsets = []

    def seen(p: int, comm: str, tgid: int = -1) -> None:
        known = threads.get(p)
        if known is None:
            threads[p] = [comm, tgid]
        elif tgid >= 0:
            known[1] = tgid

    for line in lines:
        if line.startswith("#"):
            continue
        m = _LINE.match(line.rstrip("\n"))
        if m is None:
            continue
        t_ns = (int(m["s"]) * 1_000_000 + int(m["us"])) * 1000
        event, rest = m["event"], m["rest"]
        tgid = int(m["tgid"]) if m["tgid"] and m["tgid"].isdigit() else -1
        seen(int(m["pid"]), m["comm"], tgid)
        if event == "sched_switch" and (f := _SWITCH.match(rest)):
            ts.append(t_ns), cpu.append(int(m["cpu"])), kind.append(SWITCH)
            pid.append(int(f[2])), other.append(int(f[6])), prio.append(int(f[3])), other_prio.append(int(f[7]))
            state.append(f[4]), target.append(-1)
            seen(int(f[2]), f[1]), seen(int(f[6]), f[5])
        elif event == "sched_wakeup" and (f := _WAKEUP.match(rest)):
            ts.append(t_ns), cpu.append(int(m["cpu"])), kind.append(WAKEUP)
            pid.append(int(f[2])), other.append(int(m["pid"])), prio.append(int(f[3])), other_prio.append(-1)
            state.append(""), target.append(int(f[4]))
            seen(int(f[2]), f[1])
        elif event == "tracing_mark_write" and MARKER in rest:
            offsets.append((t_ns - int(rest.split(MARKER)[1].split()[0])) / 1e3)
    order = np.argsort(np.asarray(ts, dtype=np.int64), kind="stable")
    columns = {
        "ts_ns": np.asarray(ts, dtype=np.int64), "cpu": np.asarray(cpu, dtype=np.int16),
        "kind": np.asarray(kind, dtype=np.int8), "pid": np.asarray(pid, dtype=np.int32),
        "other": np.asarray(other, dtype=np.int32), "prio": np.asarray(prio, dtype=np.int16),
        "other_prio": np.asarray(other_prio, dtype=np.int16), "state": np.asarray(state, dtype="<U4"),
        "target_cpu": np.asarray(target, dtype=np.int16),
    }  # fmt: skip
    columns = {k: v[order] for k, v in columns.items()}
    return {**columns, "threads": threads, "marker_lag_us": offsets,
            "whole_until_ns": int(columns["ts_ns"][-1]) if order.size else None}  # fmt: skip
