"""summary.json of a real-time run: per-task timing, transfers, metrics, and the
comparison with the lockstep simulation of the same scenario.

Its keys follow the graph that ran: `tasks` and `transfers` have one entry per node,
the clock task's I/O process its own timing entry; the clock task's class says what its
arrays are (`trace_from_columns`), what must be bit for bit the lockstep simulation's
(`comparable`) and the figures of its control phase (`metrics`)."""

from __future__ import annotations

import errno
import os
import zipfile
from pathlib import Path

import numpy as np

from rt_target.reports.provenance import provenance

from rt_target.reports.control_verdict import control_verdict
from rt_target.reports.tables import change_report
from rt_target.core.json_files import dumps, write_atomic
from rt_target.core.task_failure import TaskFailed
from rt_target.runtime.loop import timing_stats
from rt_target.runtime.run_config import RECORDER, SUMMARY_RESERVE, clock_io_name
from rt_target.sim.engine import simulate


class ComparisonInterrupted(Exception):
    """A stop was asked for while the lockstep simulation for the comparison ran."""


class UnreadableLog(Exception):
    """A node's log file is missing pieces (for instance the node was killed writing it)."""


def load_node_arrays(run_dir: Path, node: str, keys=None) -> dict | None:
    """A node's logged arrays (only `keys`, when given: an npz member is read on demand)."""
    path = Path(run_dir) / f"{node}.npz"
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            return {k: data[k] for k in (data.files if keys is None else keys)}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise UnreadableLog(f"{path.name} cannot be read ({exc})") from None


def task_timing(arrays: dict) -> dict:
    t = {k[len("timing_"):]: v for k, v in arrays.items() if k.startswith("timing_")}
    return timing_stats(t["release_ns"], t["wake_ns"], t["start_ns"], t["end_ns"], t["ran"], int(t["period_ns"]))


def clock_io_timing(arrays: dict, offset_us: int) -> dict:
    """The clock task's I/O process's steps, and how long after the release of their tick
    each one's messages were out (what a reader released with its tick waits for)."""
    ran = arrays["timing_ran"].astype(bool)
    sent_us = (arrays["timing_end_ns"][ran] - arrays["timing_release_ns"][ran]) / 1e3 + offset_us
    sent = {"p50": None, "p99": None, "max": None}
    if sent_us.size:
        sent = {"p50": float(np.percentile(sent_us, 50)), "p99": float(np.percentile(sent_us, 99)),
                "max": float(sent_us.max())}  # fmt: skip
    return {**task_timing(arrays), "sent_after_tick_us": sent}


def lockstep_comparison(scenario, clock_cls, trace, should_stop=None) -> dict:
    """How the real-time clock task compares with the lockstep simulation's over every
    tick it ran (what its class's `comparable` says: the plant's full state): bit for bit
    (the float64 bit patterns, so a NaN equals only the very same NaN), and the largest
    absolute difference among finite values."""

    def progress(done_s, total_s):
        if should_stop is not None and should_stop():
            raise ComparisonInterrupted

    reference = simulate(scenario, end_tick=len(trace), progress=progress if should_stop else None).trace
    ours = np.ascontiguousarray(clock_cls.comparable(trace), dtype=np.float64)
    theirs = np.ascontiguousarray(clock_cls.comparable(reference), dtype=np.float64)
    ours, theirs = ours.reshape(len(ours), -1), theirs.reshape(len(theirs), -1)
    n = min(len(ours), len(theirs))  # a departure ends both at the same tick, unless they differ
    differs = (ours[:n].view(np.uint64) != theirs[:n].view(np.uint64)).any(axis=1) if n else np.zeros(0, bool)
    differing = np.flatnonzero(differs)
    if len(ours) != len(theirs):
        differing = np.append(differing, n)
    finite = np.isfinite(ours[:n]) & np.isfinite(theirs[:n])
    both_nonfinite = ~np.isfinite(ours[:n]) | ~np.isfinite(theirs[:n])
    diff = np.where(finite, np.abs(ours[:n] - theirs[:n]), 0.0)
    result = {
        "lockstep_match": float(diff.max()) if diff.size else None,
        "compared_ticks": int(len(trace)),
        "bit_identical": bool(differing.size == 0),
        "first_differing_tick": int(differing[0]) if differing.size else None,
    }
    if both_nonfinite.any():
        result["lockstep_note"] = (f"{int(both_nonfinite.any(axis=1).sum())} ticks hold non-finite states; "
                                   "lockstep_match is over the finite ones")  # fmt: skip
    return result


def first_transfer_miss_tick(config, scenario, transfers: dict) -> int | None:
    """The first clock tick at which the real-time run's inputs left the lockstep
    simulation's: an input of the clock task missing or late at its tick (a command), a
    "latest" input taken by a later step than the one it was due at (a model), or the first
    output, after a task's trigger was lost (a DMDc frame), of a task that steps on it
    (discovered from other data than the simulation's) taking effect: the run differs from
    then on."""
    graph = scenario.graph
    clock = config.clock
    ticks = []
    clock_done = transfers.get(clock) or {}
    if clock_done.get("first_input_miss_tick") is not None:
        ticks.append(clock_done["first_input_miss_tick"])
    for node in config.nodes_of("task"):
        done = transfers.get(node) or {}
        cls = graph.task_class(node)
        for name, spec in cls.inputs.items():
            if spec.how == "latest":
                ticks += [effective for _, effective in done.get(f"late_{name}s", [])]
            if spec.how == "trigger" and done.get(f"first_missing_{spec.signal}_tick") is not None:
                lost = done[f"first_missing_{spec.signal}_tick"]
                for out in cls.outputs:
                    ticks += [effective for _, effective in done.get(f"{out}s_published", []) if effective > lost][:1]
    return min(ticks, default=None)


def build_summary(result, compare: bool = True, should_stop=None) -> dict:
    config = result.config
    run_dir = Path(config.run_dir)
    scenario = result.scenario
    graph = scenario.graph
    clock = config.clock
    clock_cls = graph.task_class(clock)
    controller = scenario.controller
    summary = {
        "run_id": config.run_id,
        "run_dir": str(run_dir),
        "scenario": scenario.name,
        "controller": controller,
        "noise": {"case": scenario.noise.case, "seed": scenario.noise.seed},
        "duration_s": config.end_tick / scenario.tick_hz,
        "interrupted": result.interrupted,
        "stopped_in": getattr(result, "phase_stopped", None),
        "failure": result.failure,
        "provenance": provenance(),
        "wall_s": result.wall_s,
        "tasks": {},
        "transfers": result.nodes,
        "realtime": result.realtime,
        "cores": {n: s.cpu for n, s in config.nodes.items() if n in result.nodes},
        "recording": (result.nodes.get(RECORDER) or None),
        "events": result.events,
        **({"hosts": result.hosts} if getattr(result, "hosts", None) else {}),
    }
    clock_arrays = None
    for node in sorted(result.nodes, key=lambda n: n != clock):  # the clock task first
        if node == RECORDER or node not in config.nodes:
            continue
        try:
            arrays = load_node_arrays(run_dir, node)
        except UnreadableLog as exc:  # the rest of the summary, and run.mcap, still stand
            summary.setdefault("unreadable_logs", {})[node] = f"{exc}; its steps are in run.mcap (rt-target tet)"
            continue
        if arrays is None:
            continue
        if config.nodes[node].role == "clock_io":  # not a task: the clock task's messages, judged by how soon they go out
            summary[node] = clock_io_timing(arrays, config.nodes[node].offset_us)
            continue
        summary["tasks"][node] = task_timing(arrays)
        if node == clock:
            clock_arrays = arrays
    ident = identification(config, graph, result.nodes)
    if ident is not None:
        summary["identification"] = ident
    if clock_arrays is not None:
        trace = clock_cls.trace_from_columns(clock_arrays, scenario.tick_s)
        clock_done = result.nodes.get(clock) or {}
        if hasattr(clock_cls, "metrics") and np.count_nonzero(trace.phase == 2) > 1:
            summary["metrics"] = clock_cls.metrics(trace)
            if scenario.change is not None:
                summary["change"] = change_report(scenario, trace)
        if "supervision" in clock_done:
            controller_report = (result.nodes.get(controller) or {}).get("report")
            summary["control"] = control_verdict(scenario, controller, len(trace), clock_done, controller_report, ident,
                                                 summary.get("metrics"))  # fmt: skip
        if compare:
            try:
                summary.update(lockstep_comparison(scenario, clock_cls, trace, should_stop))
                summary["first_transfer_miss_tick"] = first_transfer_miss_tick(config, scenario, result.nodes)
            except ComparisonInterrupted:
                summary["lockstep_skipped"] = "a stop was asked for while the lockstep simulation ran"
            except TaskFailed as exc:  # the same step fails in lockstep: the run's own failure, told once more
                summary["lockstep_skipped"] = f"the lockstep simulation failed too: {exc}"
    return summary


def identification(config, graph, transfers: dict) -> dict | None:
    """The report of the task whose models the controller flies on (else of the first task
    writing models): the identification object of summary.json."""
    writers = [n for n in config.nodes_of("task") if "model" in graph.task_class(n).outputs.values()]
    controller = graph.controller()
    if controller in graph:
        source = [graph[controller].inputs.get(name) for name, spec in graph.task_class(controller).inputs.items()
                  if spec.signal == "model"]  # fmt: skip
        writers = [s for s in source if s in writers] + writers
    for node in writers:
        report = (transfers.get(node) or {}).get("report")
        if report is not None:
            return report
    return None


def write_summary(run_dir: Path, summary: dict) -> str | None:
    """Write summary.json (valid JSON, atomically); None, or why it could not be written.

    The space reserved at the start is given back first. On a full disk the run's torn or
    empty logs (useless, and the only space there is to win) are removed and the write
    tried once more: the small summary comes first."""
    path = Path(run_dir) / "summary.json"
    (Path(run_dir) / SUMMARY_RESERVE).unlink(missing_ok=True)
    text = dumps(summary) + "\n"
    try:
        write_atomic(path, text)
        return None
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            return f"{path} not written ({exc.strerror or exc})"
    freed = [f for f in Path(run_dir).glob("*") if f.is_file() and (f.name.startswith(".") or f.stat().st_size == 0)]
    for f in freed:
        f.unlink(missing_ok=True)
    try:
        write_atomic(path, text)
        return f"the disk is full: {path} written after removing {len(freed)} empty or partial files; other files may be missing"
    except OSError as exc:
        return f"the disk is full: {path} not written ({exc.strerror or exc}); nothing of the run's summary is on disk"
