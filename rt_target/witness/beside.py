"""cyclictest beside the tasks of a real-time run, for the whole run: each task's misses
told the machine's (cyclictest, above all of ours on that CPU, stalled at the same time)
or ours (it did not)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rt_target.witness.cyclictest import CyclictestBeside, attribute_misses
from rt_target.runtime.run_config import IO_THREAD_PRIORITY, RELEASE_PHASE_US
from rt_target.reports.summary import UnreadableLog, load_node_arrays


# A witness wakes four times in the shortest period of the tasks on its CPU, and never less
# often than every 1 ms nor more often than every 250 us: fine enough to place a stall
# within a quarter of a deadline, and no finer, because each wake-up preempts the tasks
# there. Every 200 us beside the MPC (period 10 ms) made its TET p99 2.09 ms against
# 1.29 ms with no witness (two default runs, one with `--beside`, one without).
WITNESS_INTERVAL_US = (250, 1000)
# And it wakes in step with the tasks, never as they wake: the run's releases fall
# RELEASE_PHASE_US past whole milliseconds of CLOCK_MONOTONIC (the launcher aligns t0), and
# the witness wakes 125 us after that phase and every interval from there (cyclictest
# --secaligned). Beside the plant, which sleeps until 100 us before its release, spins, and
# runs 25-120 us from it (CPU time p50 29, p99 118), the witness's wake-ups (20-40 us each
# here) then fall 125, 375, 625 and 875 us past each release, clear of the plant's. At the
# phase chance gave it, waking every 200 us, the witness made the plant's release latency
# p50 31 us where it is 0; 75 us past the release it preempted 8 % of the plant's ticks
# (their involuntary switches, in a 12-minute soak), and a preempted tick loses 20-30 us
# and its caches.
WITNESS_PHASE_US = (RELEASE_PHASE_US + 125) % 1000


def witness_interval_us(period_us: float) -> int:
    """How often the witness on a CPU wakes, for the shortest task period there."""
    shortest, longest = WITNESS_INTERVAL_US
    return int(min(max(period_us / 4, shortest), longest))


def start_beside(launcher) -> dict:
    """cyclictest on every CPU a real-time task runs on, one priority above all of ours there
    (the tasks, and the transport's I/O threads off the clock task's CPU)."""
    config = launcher.config
    nodes = config.nodes
    clock_cpu = nodes[config.clock].cpu
    tick_us = 1e6 / launcher.scenario.tick_hz
    period_us = {name: tick_us * nodes[name].period_ticks for name in config.task_nodes}
    top: dict[int, int] = {}
    shortest: dict[int, float] = {}
    for name in launcher.node_names:
        settings = nodes[name]
        if settings.cpu is not None and settings.fifo_priority is not None:
            io = IO_THREAD_PRIORITY if settings.cpu != clock_cpu else 0
            top[settings.cpu] = max(top.get(settings.cpu, 0), settings.fifo_priority, io)
            # The clock task's I/O process has no deadline of its own to judge; it follows the clock's ticks.
            shortest[settings.cpu] = min(shortest.get(settings.cpu, float("inf")), period_us.get(name, float("inf")))
    witnesses = {cpu: CyclictestBeside(cpu, priority=min(99, prio + 1), interval_us=witness_interval_us(shortest[cpu]),
                                       phase_us=WITNESS_PHASE_US)
                 for cpu, prio in sorted(top.items())}  # fmt: skip
    for witness in witnesses.values():
        witness.start()
    return witnesses


def beside_report(by_cpu: dict, config) -> dict:
    """What cyclictest saw on each CPU, and each task's misses told the machine's or ours."""
    run_dir = Path(config.run_dir)
    (run_dir / "cyclictest_beside.json").write_text(json.dumps(by_cpu) + "\n")  # every spike, for later study
    cpus = {cpu: {k: v for k, v in seen.items() if k not in ("spike_end_ns", "spike_latency_us")}
            for cpu, seen in by_cpu.items()}  # fmt: skip
    tasks = {}
    for task in config.task_nodes:
        cpu = config.nodes[task].cpu
        if cpu not in by_cpu or not by_cpu[cpu].get("available"):
            continue
        try:
            log = load_node_arrays(run_dir, task, [f"timing_{k}" for k in ("release_ns", "end_ns", "ran", "period_ns")])
        except UnreadableLog:
            continue
        if log is None:
            continue
        timing = (log["timing_release_ns"], log["timing_end_ns"], log["timing_ran"], int(log["timing_period_ns"]))
        told = {"cpu": cpu, **attribute_misses(*timing, by_cpu[cpu])}
        told["ours_explained"] = explain_ours(run_dir, task, told["ours_first_steps"], by_cpu[cpu])
        # Ours, but at a stall of another CPU: reached through something shared (a lock, the GIL).
        ours = set(told["ours_at_s"])
        for other, seen in by_cpu.items():
            if other != cpu and seen.get("available") and ours:
                ours &= set(attribute_misses(*timing, seen)["ours_at_s"])
        told["ours_while_another_cpu_stalled"] = len(told["ours_at_s"]) - len(ours)
        tasks[task] = told
    return {"cpus": {str(cpu): seen for cpu, seen in cpus.items()}, "tasks": tasks}


def explain_ours(run_dir: Path, task: str, first_steps: list[int], seen: dict) -> list[dict]:
    """Where the time of each miss left ours went: the first missed step's wake-up latency,
    its work's wall time (TET), its CPU time from wake-up against the task's usual (p50),
    how often it was preempted, and the latest wake-up cyclictest had around it (from its
    release less an interval and a period until the step's end), even one below the stall
    bar."""
    if not first_steps:
        return []
    names = ["release_ns", "wake_ns", "start_ns", "end_ns", "period_ns", "cpu_ns", "involuntary_switches"]
    try:
        log = load_node_arrays(Path(run_dir), task, [f"timing_{k}" for k in names])
    except UnreadableLog:
        return []
    if log is None:
        return []
    t = {k: np.asarray(log[f"timing_{k}"]) for k in names}
    usual_cpu_us = float(np.median(t["cpu_ns"])) / 1e3
    late_us = np.asarray(seen.get("spike_latency_us", []), dtype=np.int64)
    late_end = np.asarray(seen.get("spike_end_ns", []), dtype=np.int64)
    reach_ns = (int(seen.get("interval_us", 0)) * 1000) + int(t["period_ns"])
    explained = []
    for step in first_steps:
        release, end = int(t["release_ns"][step]), int(t["end_ns"][step])
        near = (late_end >= release - reach_ns) & (late_end - late_us * 1000 <= end)
        explained.append({
            "step": step, "at_s": round(step * int(t["period_ns"]) / 1e9, 3),
            "latency_us": (int(t["wake_ns"][step]) - release) / 1e3,
            "tet_us": (end - int(t["start_ns"][step])) / 1e3, "cpu_us": int(t["cpu_ns"][step]) / 1e3,
            "usual_cpu_us": usual_cpu_us, "preempted": int(t["involuntary_switches"][step]),
            "overrun_us": (end - release - int(t["period_ns"])) / 1e3,
            "witness_latest_wakeup_us": int(late_us[near].max()) if near.any() else None,
        })  # fmt: skip
    return explained
