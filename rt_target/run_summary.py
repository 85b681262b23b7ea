"""summary.json of a real-time run: per-task timing, transfers, metrics, and the
comparison with the lockstep simulation of the same scenario."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from rt_target.lockstep import simulate
from rt_target.loop import timing_stats
from rt_target.metrics import control_metrics
from rt_target.trace import Trace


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


def lockstep_comparison(scenario, trace: Trace) -> dict:
    """Largest absolute difference between the real-time plant state and the lockstep
    simulation's, over every tick the real-time plant ran."""
    reference = simulate(scenario, end_tick=len(trace)).trace
    diff = np.abs(trace.plant_state - reference.plant_state)
    per_tick = diff.max(axis=1) if diff.size else np.zeros(0)
    differing = np.flatnonzero(per_tick > 0)
    return {
        "lockstep_match": float(per_tick.max()) if per_tick.size else None,
        "compared_ticks": int(len(trace)),
        "bit_identical": bool(differing.size == 0),
        "first_differing_tick": int(differing[0]) if differing.size else None,
    }


def first_transfer_miss_tick(transfers: dict) -> int | None:
    """The first plant tick at which the real-time run's inputs left the lockstep
    simulation's: a command missing at its tick, or a model taken by a later MPC step than
    the one it was due at (the MPC's commands differ from then on)."""
    command_miss = (transfers.get("plant") or {}).get("first_command_miss_tick")
    ticks = [effective for _, effective in (transfers.get("mpc") or {}).get("late_models", [])]
    if command_miss is not None:
        ticks.append(command_miss)
    return min(ticks, default=None)


def build_summary(result, compare: bool = True) -> dict:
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
    if plant is not None:
        trace = plant_trace(plant, scenario.plant_dt_s)
        if np.any(trace.phase == 2) and np.count_nonzero(trace.phase == 2) > 1:
            summary["metrics"] = control_metrics(trace)
        if compare:
            summary.update(lockstep_comparison(scenario, trace))
            summary["first_transfer_miss_tick"] = first_transfer_miss_tick(result.nodes)
    ident = (result.nodes.get("dmdc") or {}).get("identification")
    if ident is not None:
        summary["identification"] = ident
    return summary
