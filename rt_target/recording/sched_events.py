"""A run's scheduler events (`rt-target run --trace`: sched_trace.npz beside run.mcap) and
what a profile reads off them: when each thread ran on its CPU, and when it was off it.

The file holds one row per event, sorted by time (rt_target.witness.sched_trace writes it):
`ts_ns` (CLOCK_MONOTONIC, whole microseconds), `cpu`, `kind` (SWITCH, WAKEUP), `pid` (the
thread switched out, or woken), `other` (the thread switched in, or the waker), `prio`,
`other_prio` (the kernel's: 0-99 real-time, 100-139 normal), `state` (the switched-out
thread's: R preempted, S or D blocked), `target_cpu` (a wake-up's), and `threads_json`:
pid -> [comm, thread group id or -1].
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SWITCH, WAKEUP = 0, 1
FILE = "sched_trace.npz"


def save_trace(path: Path, trace: dict) -> None:
    from rt_target.core.json_files import replace_atomically

    arrays = {k: v for k, v in trace.items() if isinstance(v, np.ndarray)}
    arrays["threads_json"] = np.asarray(json.dumps({str(k): v for k, v in trace["threads"].items()}))
    replace_atomically(Path(path), lambda f: np.savez_compressed(f, **arrays))


def load_trace(path: Path) -> dict:
    """A saved capture: its columns and `threads` (pid -> [comm, tgid])."""
    with np.load(path) as data:
        out = {k: data[k] for k in data.files if k != "threads_json"}
        out["threads"] = {int(k): v for k, v in json.loads(str(data["threads_json"])).items()}
    return out


@dataclass
class Runs:
    """Every stretch a thread held a CPU: `pid`, `cpu`, `start_ns`, `end_ns`, one row each,
    and the state each run ended in (`ended`: R preempted, S/D blocked; "" when the trace
    ended first)."""

    pid: np.ndarray
    cpu: np.ndarray
    start_ns: np.ndarray
    end_ns: np.ndarray
    ended: np.ndarray
    next_pid: np.ndarray  # who took the CPU when the run ended (-1: the trace ended first)


def runs(trace: dict) -> Runs:
    """The runs of every thread on every CPU, from the switches: a thread switched in at
    t0 and out at t1 on a CPU ran there over [t0, t1). A CPU's first switch starts the
    runs seen there; the trace's end closes those still open."""
    switch = trace["kind"] == SWITCH
    ts, cpu = trace["ts_ns"][switch], trace["cpu"][switch]
    nxt, state = trace["other"][switch], trace["state"][switch]
    end_of_trace = int(trace["ts_ns"][-1]) if trace["ts_ns"].size else 0
    rows = []
    for c in np.unique(cpu).tolist():
        on = np.flatnonzero(cpu == c)
        t, p_in, st = ts[on], nxt[on], state[on]
        # run k: the thread switched in at switch k, until switch k+1 (whose prev should be it)
        starts, ends = t, np.r_[t[1:], end_of_trace]
        ended = np.concatenate([st[1:], np.array([""], dtype="<U4")])
        takers = np.concatenate([p_in[1:], [-1]])
        rows.append((p_in, np.full(on.size, c), starts, ends, ended, takers))
    if not rows:
        empty = np.zeros(0, dtype=np.int64)
        return Runs(empty.astype(np.int32), empty.astype(np.int16), empty, empty, np.zeros(0, "<U4"), empty)
    cols = [np.concatenate(parts) for parts in zip(*rows)]
    order = np.lexsort((cols[2], cols[0]))  # by thread, then time
    return Runs(*(c[order] for c in cols))


def off_cpu(runs_of: Runs, pid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(start, end, state, cpu, taker) arrays of a thread's stretches off the CPU, between
    consecutive runs of it."""
    mine = np.flatnonzero(runs_of.pid == pid)
    if mine.size < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0, "<U4"), empty, empty
    a, b = mine[:-1], mine[1:]
    return (runs_of.end_ns[a], runs_of.start_ns[b], runs_of.ended[a], runs_of.cpu[a].astype(np.int64),
            runs_of.next_pid[a].astype(np.int64))  # fmt: skip


class OnCpu:
    """The runs on each CPU in time order (they do not overlap), for looking up who ran when."""

    def __init__(self, runs_of: Runs):
        self.by_cpu = {}
        for cpu in np.unique(runs_of.cpu).tolist():
            on = np.flatnonzero(runs_of.cpu == cpu)
            on = on[np.argsort(runs_of.start_ns[on], kind="stable")]
            self.by_cpu[cpu] = (runs_of.start_ns[on], runs_of.end_ns[on], runs_of.pid[on])

    def between(self, cpu: int, start_ns: int, end_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(start, end, pid) of the runs on `cpu` that overlap [start, end), clipped to it."""
        starts, ends, pids = self.by_cpu.get(cpu, (np.zeros(0, np.int64),) * 2 + (np.zeros(0, np.int32),))
        a = int(np.searchsorted(ends, start_ns, side="right"))
        b = int(np.searchsorted(starts, end_ns, side="left"))
        return np.maximum(starts[a:b], start_ns), np.minimum(ends[a:b], end_ns), pids[a:b]

    def who_ran(self, cpu: int, start_ns: int, end_ns: int, but: int) -> list[tuple[int, int]]:
        """(pid, ns on the CPU) of every thread but `but` that ran on `cpu` within [start, end), longest first."""
        took: dict[int, int] = {}
        for s, e, p in zip(*(x.tolist() for x in self.between(cpu, start_ns, end_ns))):
            if p != but and e > s:
                took[p] = took.get(p, 0) + e - s
        return sorted(took.items(), key=lambda kv: -kv[1])
