"""`rt-target profile RUN.mcap`: a run's execution profile as a Chrome trace (JSON
`traceEvents`, which ui.perfetto.dev and chrome://tracing open).

From the recording alone:
- a track per task (a thread of the process "rt-target run <id>", its tid the task's node
  process's, from pids.json beside the recording): every step as a span from its start
  to its end (`/<task>/timing`), so a span's length is the step's TET exactly; before it,
  the wait for its input where it had one; its timed phases nested inside it (the MPC's QP
  solve, "solve"); its release and its deadline (the next release) as markers. A step that
  missed its deadline is named "step MISSED", with whose it was, "(ours)" or "(the
  machine's)", when the summary.json of a run with cyclictest beside its tasks (`--beside`)
  lies beside the recording (rt_target.recording.attribution); a skipped step is a marker
  "skipped" at its release;
- a track per CPU (the process "CPUs"): the steps of the tasks pinned there.

With the scheduler's events of the run (`rt-target run --trace`: sched_trace.npz beside):
- on each task's track, every stretch its thread was off its CPU inside a step, nested in
  the step: "preempted by <who>" (the thread was runnable; who: the thread switched in)
  or "blocked" (it slept, on a lock or for input), with every thread that ran meanwhile;
- on each CPU's track, what ran there during the steps of its tasks: each run of a thread,
  named by its task or by its command name and its process's.

Times are microseconds from the run's t0 (the clock task's first release) with three
decimals, so every stamp is the recorded nanosecond; args carry the recorded figures.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt_target.recording.attribution import miss_attribution, whose_steps
from rt_target.recording.messages import Loaded, all_task_timing, load
from rt_target.recording.reader import RecordingError
from rt_target.recording import sched_events

RUN_PID, CPU_PID = 1, 2  # the two processes of the trace: the run's tasks, the CPUs
CPU_TID = 1_000_000  # + the CPU's number: a CPU's track
TASK_TID = 2_000_000  # + the task's index: a task's track when its node's pid is not known
PIDS = "pids.json"  # the launcher's record of its nodes' pids, beside run.mcap
WHOSE = {"ours": " (ours)", "machine's": " (the machine's)", None: ""}


@dataclass
class Profile:
    """The trace's events and what they hold, for the command's report."""

    events: list = field(default_factory=list)
    tasks: dict = field(default_factory=dict)  # task -> figures
    cpus: dict = field(default_factory=dict)  # cpu -> tasks
    sched: dict | None = None  # what the scheduler's events added (None: none beside)
    attributed: bool = False
    notes: list = field(default_factory=list)

    def trace(self) -> dict:
        return {"traceEvents": self.events, "displayTimeUnit": "ns"}


def _us(ns: int, t0: int) -> float:
    return round((ns - t0) / 1e3, 3)


def _timing_rows(loaded: Loaded, task: str) -> dict[int, dict]:
    return {int(m.data["step"]): m.data for m in loaded.topics.get(f"/{task}/timing", ())}


def _meta(pid: int, tid: int | None, kind: str, value) -> dict:
    event = {"ph": "M", "pid": pid, "name": kind, "args": {"name" if "name" in kind else "sort_index": value}}
    if tid is not None:
        event["tid"] = tid
    return event


def build(path: str | Path, sched_path: str | Path | None = None, command: str = "profile") -> Profile:
    """The profile of a recording; `sched_path`: its scheduler events (default: beside it, if there)."""
    loaded = load(path)
    problems: list[str] = []
    timing = all_task_timing(loaded, problems)
    if not timing:
        raise RecordingError(f"{loaded.path}: no usable /<task>/timing messages to profile")
    profile = Profile(notes=problems)
    here = Path(loaded.path).resolve().parent
    nodes = loaded.run_config().get("nodes", {})
    pids = _pids(here / PIDS)
    clock = loaded.clock
    first = timing[clock] if clock in timing else next(iter(timing.values()))
    t0 = int(first.release_ns[int(np.flatnonzero(first.ran)[0])])
    attribution, _ = miss_attribution(loaded, timing, command)
    profile.attributed = bool(attribution)
    ev = profile.events
    run_id = loaded.run.get("run_id", "")
    ev += [_meta(RUN_PID, None, "process_name", f"rt-target run {run_id}".strip()),
           _meta(RUN_PID, None, "process_sort_index", 0),
           _meta(CPU_PID, None, "process_name", "CPUs"), _meta(CPU_PID, None, "process_sort_index", 1)]  # fmt: skip

    tids, cpu_of = {}, {}
    for index, task in enumerate(t for t in loaded.tasks if t in timing):
        tids[task] = int(pids.get(task, TASK_TID + index))
        cpu_of[task] = (nodes.get(task) or {}).get("cpu")
        rate = 1e9 / timing[task].period_ns
        where = f"CPU {cpu_of[task]}" if cpu_of[task] is not None else "unpinned"
        ev += [_meta(RUN_PID, tids[task], "thread_name", f"{task} ({rate:g} Hz, {where})"),
               _meta(RUN_PID, tids[task], "thread_sort_index", index)]  # fmt: skip
        if cpu_of[task] is not None:
            profile.cpus.setdefault(int(cpu_of[task]), []).append(task)
    for cpu in sorted(profile.cpus):
        ev += [_meta(CPU_PID, CPU_TID + cpu, "thread_name", f"CPU {cpu}"),
               _meta(CPU_PID, CPU_TID + cpu, "thread_sort_index", cpu)]  # fmt: skip

    windows, steps_of = {}, {}  # task -> (wake, end, start) of the steps that ran, and their numbers
    for task, log in timing.items():
        rows = _timing_rows(loaded, task)
        whose = whose_steps(log, attribution[task]) if task in attribution else {}
        figures = _task_events(ev, task, log, rows, whose, tids[task], cpu_of[task], t0, task in attribution)
        profile.tasks[task] = figures
        ran = np.flatnonzero(log.ran)
        windows[task] = (log.wake_ns[ran], log.end_ns[ran], log.start_ns[ran])
        steps_of[task] = ran

    sched_file = Path(sched_path) if sched_path else here / sched_events.FILE
    if sched_file.is_file():
        trace = sched_events.load_trace(sched_file)
        profile.sched = _sched_events(ev, trace, windows, steps_of, tids, cpu_of, pids, t0, profile)
    elif sched_path:
        raise RecordingError(f"{sched_file}: no such file (the scheduler's events of `rt-target run --trace`)")
    else:
        for task, (wake, end, start) in windows.items():  # the CPU tracks from the steps alone
            if cpu_of[task] is not None:
                tid = CPU_TID + int(cpu_of[task])
                for s, e in zip(start.tolist(), end.tolist()):
                    ev.append({"ph": "X", "pid": CPU_PID, "tid": tid, "name": task, "cat": "step",
                               "ts": _us(s, t0), "dur": round((e - s) / 1e3, 3)})  # fmt: skip
    return profile


def _pids(path: Path) -> dict[str, int]:
    try:
        return {k: int(v) for k, v in json.loads(path.read_text()).items()}
    except (OSError, ValueError, TypeError, AttributeError):
        return {}


def _task_events(ev: list, task: str, log, rows: dict, whose: dict, tid: int, cpu, t0: int,
                 attributed: bool) -> dict:  # fmt: skip
    """One task's spans and markers; its figures."""
    period = log.period_ns
    steps, misses, phases = 0, {"ours": 0, "machine's": 0, None: 0}, {}
    first_ran = int(np.flatnonzero(log.ran)[0])
    for step in range(log.ran.size):
        release = int(log.release_ns[step]) if log.ran[step] else int(log.release_ns[first_ran]) + (step - first_ran) * period
        ev.append({"ph": "i", "s": "t", "pid": RUN_PID, "tid": tid, "name": "release", "cat": "release",
                   "ts": _us(release, t0), "args": {"step": step}})  # fmt: skip
        ev.append({"ph": "i", "s": "t", "pid": RUN_PID, "tid": tid, "name": "deadline", "cat": "deadline",
                   "ts": _us(release + period, t0), "args": {"step": step}})  # fmt: skip
        verdict = whose.get(step) if attributed else None
        if not log.ran[step]:
            misses[verdict] += 1
            ev.append({"ph": "i", "s": "t", "pid": RUN_PID, "tid": tid, "name": "skipped" + WHOSE[verdict],
                       "cat": "miss", "ts": _us(release, t0), "args": {"step": step, "whose": verdict}})  # fmt: skip
            continue
        row = rows[step]
        wake, start, end = int(row["wake_ns"]), int(row["start_ns"]), int(row["end_ns"])
        missed = end > release + period
        if missed:
            misses[verdict] += 1
        if start > wake:
            ev.append({"ph": "X", "pid": RUN_PID, "tid": tid, "name": "input wait", "cat": "wait",
                       "ts": _us(wake, t0), "dur": round((start - wake) / 1e3, 3), "args": {"step": step}})  # fmt: skip
        args = {"step": step, "tick": row["tick"], "tet_us": row["tet_us"], "latency_us": row["latency_us"],
                "response_us": row["response_us"], "input_wait_us": row["input_wait_us"]}  # fmt: skip
        if "cpu_ns" in row:
            args["cpu_us_from_wake"] = row["cpu_ns"] / 1e3
            args["off_cpu_us_from_wake"] = round((end - wake - row["cpu_ns"]) / 1e3, 3)
            args["preemptions"] = row.get("involuntary_switches")
        if missed:
            args["missed"] = True
            args["whose"] = verdict if attributed else "not attributed (no summary.json of a --beside run beside)"
        ev.append({"ph": "X", "pid": RUN_PID, "tid": tid, "name": "step MISSED" + WHOSE[verdict] if missed else "step",
                   "cat": "step,miss" if missed else "step", "ts": _us(start, t0), "dur": round((end - start) / 1e3, 3),
                   "args": args})  # fmt: skip
        steps += 1
        for phase, span in (row.get("phases") or {}).items():
            phases[phase] = phases.get(phase, 0) + 1
            ev.append({"ph": "X", "pid": RUN_PID, "tid": tid, "name": phase, "cat": "phase",
                       "ts": _us(int(span["start_ns"]), t0), "dur": round((span["end_ns"] - span["start_ns"]) / 1e3, 3),
                       "args": {"step": step, "total_us": span["total_ns"] / 1e3}})  # fmt: skip
    return {"tid": tid, "cpu": cpu, "steps": steps, "skipped": int(np.count_nonzero(~log.ran)),
            "misses": {"ours": misses["ours"], "machine's": misses["machine's"], "unattributed": misses[None]},
            "phases": phases}  # fmt: skip


def _sched_events(ev: list, trace: dict, windows: dict, steps_of: dict, tids: dict, cpu_of: dict, pids: dict,
                  t0: int, profile: Profile) -> dict:  # fmt: skip
    """Each step's stretches off the CPU, and what ran on the tasks' CPUs during their steps."""
    threads = trace["threads"]
    node_of_pid = {pid: node for node, pid in pids.items()}

    named: dict[int, str] = {}

    def name_of(pid: int) -> str:
        if pid not in named:
            named[pid] = _name_of(pid)
        return named[pid]

    def _name_of(pid: int) -> str:
        task = next((t for t, tid in tids.items() if tid == pid), None)
        if task is not None:
            return task
        if pid in node_of_pid:  # a node's main thread (the recorder, the clock task's I/O process)
            return node_of_pid[pid]
        comm, tgid = (threads.get(pid) or [f"pid {pid}", -1])[:2]
        if pid == 0:
            return "idle"
        owner = node_of_pid.get(tgid) or (threads.get(tgid) or [None])[0]
        return f"{comm} ({owner})" if owner and tgid != pid else comm

    runs = sched_events.runs(trace)
    on_cpu = sched_events.OnCpu(runs)
    whole_until = int(trace["ts_ns"][-1]) if trace["ts_ns"].size else 0
    out = {"events": int(trace["kind"].size), "tasks": {}}
    for task, (wake, end, start) in windows.items():
        tid = tids[task]
        if tid not in threads and not np.any(runs.pid == tid):
            profile.notes.append(f"{task}: its thread {tid} is not in the scheduler's events (another run's file?)")
            continue
        off_start, off_end, state, cpu, taker = sched_events.off_cpu(runs, tid)
        stretches, preempted, blocked = 0, 0, 0
        for step, w, e, s in zip(steps_of[task].tolist(), wake.tolist(), end.tolist(), start.tolist()):
            if e > whole_until:
                break
            i = int(np.searchsorted(off_end, w, side="right"))
            while i < off_start.size and off_start[i] < e:
                a, b = max(int(off_start[i]), w), min(int(off_end[i]), e)
                if b > a:
                    kind = "preempted" if str(state[i]).startswith("R") else "blocked"
                    ran = on_cpu.who_ran(int(cpu[i]), a, b, tid)
                    name = f"preempted by {name_of(int(taker[i]))}" if kind == "preempted" else "blocked"
                    args = {"step": step, "state": str(state[i]), "off_cpu_us": round((b - a) / 1e3, 3),
                            "switched_in": name_of(int(taker[i])),
                            "ran_meanwhile": [{"thread": name_of(p), "pid": p, "us": round(ns / 1e3, 3)} for p, ns in ran]}  # fmt: skip
                    for lo, hi in ((a, min(b, s)), (max(a, s), b)):  # within the input wait, within the step
                        if hi > lo:
                            ev.append({"ph": "X", "pid": RUN_PID, "tid": tid, "name": name, "cat": "sched," + kind,
                                       "ts": _us(lo, t0), "dur": round((hi - lo) / 1e3, 3), "args": args})  # fmt: skip
                    stretches += 1
                    preempted += kind == "preempted"
                    blocked += kind == "blocked"
                i += 1
        out["tasks"][task] = {"off_cpu_stretches": stretches, "preempted": preempted, "blocked": blocked}
    # What ran on each task CPU while a step of a task there was under way.
    for cpu_number, tasks in profile.cpus.items():
        spans = sorted((w, e) for t in tasks if t in windows for w, e in zip(*(x.tolist() for x in windows[t][:2])))
        if not spans:
            continue
        tid = CPU_TID + cpu_number
        shown = 0
        for w, e in _merged(spans):
            for a, b, who in zip(*(x.tolist() for x in on_cpu.between(cpu_number, w, e))):
                if who != 0 and b > a:
                    ev.append({"ph": "X", "pid": CPU_PID, "tid": tid, "name": name_of(who), "cat": "cpu",
                               "ts": _us(a, t0), "dur": round((b - a) / 1e3, 3), "args": {"pid": who}})  # fmt: skip
                    shown += 1
        out.setdefault("cpu_runs_shown", {})[str(cpu_number)] = shown
    return out


def _merged(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    out: list[list[int]] = []
    for a, b in spans:
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def write(profile: Profile, out: Path) -> Path:
    from rt_target.core.json_files import replace_atomically

    text = json.dumps(profile.trace(), separators=(",", ":")).encode()
    out.parent.mkdir(parents=True, exist_ok=True)
    replace_atomically(out, lambda f: f.write(text))
    return out


def report_lines(profile: Profile, out: Path) -> list[str]:
    lines = [f"rt-target profile: wrote {out} (open it in ui.perfetto.dev or chrome://tracing)"]
    for task, f in profile.tasks.items():
        m = f["misses"]
        phases = ", ".join(f"{n} {phase} spans" for phase, n in f["phases"].items())
        machines = m["machine's"]
        whose = (f"{m['ours']} ours, {machines} the machine's" if profile.attributed
                 else f"{m['unattributed']} (not attributed: no summary.json of a --beside run beside)")  # fmt: skip
        lines.append(f"  {task}: {f['steps']} step spans" + (f", {phases}" if phases else "")
                     + f", {f['skipped']} skipped; misses: {whose}")  # fmt: skip
    if profile.sched is None:
        lines.append("  no scheduler events beside (rt-target run --trace captures them): no preemptions shown")
    else:
        for task, s in profile.sched["tasks"].items():
            lines.append(f"  {task}: {s['off_cpu_stretches']} stretches off the CPU inside steps "
                         f"({s['preempted']} preempted, {s['blocked']} blocked)")  # fmt: skip
    return lines
