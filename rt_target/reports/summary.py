"""summary.json of a real-time run: per-task timing, transfers, metrics, and the
comparison with the lockstep simulation of the same scenario."""

from __future__ import annotations

import errno
import os
import zipfile
from pathlib import Path

import numpy as np

from rt_target.reports.control_verdict import control_verdict
from rt_target.core.json_files import dumps, write_atomic
from rt_target.sim.lockstep import simulate
from rt_target.runtime.loop import timing_stats
from plant_node.metrics import control_metrics
from plant_node.trace import Trace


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


def plant_io_timing(arrays: dict, offset_us: int) -> dict:
    """The plant I/O process's steps, and how long after its plant tick's release each one's
    messages were out (the MPC reads the sample 1 ms after, the DMDc the frame 2 ms after)."""
    ran = arrays["timing_ran"].astype(bool)
    sent_us = (arrays["timing_end_ns"][ran] - arrays["timing_release_ns"][ran]) / 1e3 + offset_us
    sent = {"p50": None, "p99": None, "max": None}
    if sent_us.size:
        sent = {"p50": float(np.percentile(sent_us, 50)), "p99": float(np.percentile(sent_us, 99)),
                "max": float(sent_us.max())}  # fmt: skip
    return {**task_timing(arrays), "sent_after_tick_us": sent}


def plant_trace(arrays: dict, dt_s: float) -> Trace:
    n = arrays["state"].shape[0]
    return Trace(dt_s, np.arange(n, dtype=np.int64), arrays["phase"], arrays["state"], arrays["measurement"],
                 arrays["command"], arrays["reference"][:, 0], arrays["reference"][:, 1])  # fmt: skip


def lockstep_comparison(scenario, trace: Trace, should_stop=None) -> dict:
    """How the real-time plant state compares with the lockstep simulation's over every
    tick the real-time plant ran: bit for bit (the float64 bit patterns, so a NaN equals
    only the very same NaN), and the largest absolute difference among finite values."""

    def progress(done_s, total_s):
        if should_stop is not None and should_stop():
            raise ComparisonInterrupted

    reference = simulate(scenario, end_tick=len(trace), progress=progress if should_stop else None).trace
    ours, theirs = np.ascontiguousarray(trace.plant_state), np.ascontiguousarray(reference.plant_state)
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


def first_transfer_miss_tick(transfers: dict) -> int | None:
    """The first plant tick at which the real-time run's inputs left the lockstep
    simulation's: a command missing at its tick, a model taken by a later MPC step than the
    one it was due at, or the first model after a lost DMDc frame (discovered from other
    data than the simulation's) taking effect: the MPC's commands differ from then on."""
    command_miss = (transfers.get("plant") or {}).get("first_command_miss_tick")
    ticks = [effective for _, effective in (transfers.get("mpc") or {}).get("late_models", [])]
    if command_miss is not None:
        ticks.append(command_miss)
    dmdc = transfers.get("dmdc") or {}
    if dmdc.get("first_missing_frame_tick") is not None:
        lost = dmdc["first_missing_frame_tick"]
        ticks += [effective for _, effective in dmdc.get("models_published", []) if effective > lost][:1]
    return min(ticks, default=None)


def build_summary(result, compare: bool = True, should_stop=None) -> dict:
    run_dir = Path(result.config.run_dir)
    scenario = result.scenario
    summary = {
        "run_id": result.config.run_id,
        "run_dir": str(run_dir),
        "scenario": scenario.name,
        "controller": scenario.controller,
        "noise": {"case": scenario.noise.case, "seed": scenario.noise.seed},
        "duration_s": result.config.end_tick / scenario.rates.plant_hz,
        "interrupted": result.interrupted,
        "stopped_in": getattr(result, "phase_stopped", None),
        "failure": result.failure,
        "wall_s": result.wall_s,
        "tasks": {},
        "transfers": result.nodes,
        "realtime": result.realtime,
        "cores": {n: s.cpu for n, s in result.config.nodes.items() if n in result.nodes},
        "recording": (result.nodes.get("recorder") or None),
        "events": result.events,
    }
    plant = None
    for node in result.nodes:
        if node == "recorder":
            continue
        try:
            arrays = load_node_arrays(run_dir, node)
        except UnreadableLog as exc:  # the rest of the summary, and run.mcap, still stand
            summary.setdefault("unreadable_logs", {})[node] = f"{exc}; its steps are in run.mcap (rt-target tet)"
            continue
        if arrays is None:
            continue
        if node == "plant_io":  # not a task: the plant's messages, judged by how soon they go out
            summary["plant_io"] = plant_io_timing(arrays, result.config.nodes["plant_io"].offset_us)
            continue
        summary["tasks"][node] = task_timing(arrays)
        if node == "plant":
            plant = arrays
    ident = (result.nodes.get("dmdc") or {}).get("identification")
    if ident is not None:
        summary["identification"] = ident
    if plant is not None:
        trace = plant_trace(plant, scenario.plant_dt_s)
        plant_done = result.nodes.get("plant") or {}
        if "supervision" in plant_done:
            departure = plant_done.get("departure")
            summary["control"] = control_verdict(
                scenario, scenario.controller, len(trace), plant_done["supervision"],
                None if departure is None else tuple(departure), (result.nodes.get("mpc") or {}).get("report"), ident,
            )  # fmt: skip
        if np.any(trace.phase == 2) and np.count_nonzero(trace.phase == 2) > 1:
            summary["metrics"] = control_metrics(trace)
        if compare:
            try:
                summary.update(lockstep_comparison(scenario, trace, should_stop))
                summary["first_transfer_miss_tick"] = first_transfer_miss_tick(result.nodes)
            except ComparisonInterrupted:
                summary["lockstep_skipped"] = "a stop was asked for while the lockstep simulation ran"
    return summary


SUMMARY_RESERVE = ".summary-reserve"
SUMMARY_RESERVE_BYTES = 1 << 20


def reserve_summary_space(run_dir: Path) -> None:
    """Hold space for summary.json from the start: a disk the run fills (its recording, its
    logs) still takes the summary, which frees the reserve just before it is written."""
    fd = os.open(Path(run_dir) / SUMMARY_RESERVE, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.posix_fallocate(fd, 0, SUMMARY_RESERVE_BYTES)
    finally:
        os.close(fd)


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
