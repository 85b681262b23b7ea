"""Figures of a real `rt-target run`: each task's TET as a fraction of its period, and
the end-to-end delay from a plant sample to the command that answers it.

The run is the default one (`rt-target run`: the built-in scenario, pinned processes,
unix-socket transport, the recorder) or, for --quick, a 6 s scenario with the same three
phases. From summary.json (`tasks.*.tet_us`, `rate_hz`) come the TET fractions; from the
node arrays come the MPC's control-phase TET, the DMDc's TET at its discovery step, and
the delay: the plant's I/O process keeps when it sent the sample of each MPC release
(`sample_sent_ns`) and when the command computed from it landed in the plant's command
slot (`command_arrived_ns`), and the MPC keeps its release, wake-up, start and end per step.
"""

from __future__ import annotations

import json
import shutil
import signal
import tempfile
import time
from pathlib import Path

import numpy as np

from rt_target.apps.bench import BenchError
from rt_target.apps.bench.timing import spread

# A short run with the default's three phases (training, validation with the discovery
# at its start, control with one roll), for --quick.
QUICK_SCENARIO = """\
# rt-target bench --quick: the default run in 6 s (3 s training, 1 s validation, 2 s control).
name = "bench-quick"

[phases]
training_end_s = 3.0
validation_end_s = 4.0
end_s = 6.0

[[training.sweep]]
surface = "da"
start_s = 0.0
duration_s = 1.5
f0_hz = 0.5
f1_hz = 2.0
amplitude_deg = 2.5

[[training.sweep]]
surface = "dr"
start_s = 1.5
duration_s = 1.5
f0_hz = 0.5
f1_hz = 2.0
amplitude_deg = 6.0

[[validation.pulse]]
surface = "dr"
start_s = 3.2
duration_s = 0.3
amplitude_deg = 3.0

[[control.roll]]
start_s = 4.5
duration_s = 1.0
p_com_dps = 30.0
"""

TASKS = ("plant", "mpc", "dmdc")
ATTEMPTS = 2  # a run the launcher fails (a node stalled past its heartbeat limit) is tried once more


class RunFailed(BenchError):
    """A real-time run of the benchmark failed every attempt; the message says why."""


def _pct(values) -> dict:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return {"p50": None, "p99": None, "max": None, "count": 0}
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)),
            "max": float(values.max()), "count": int(values.size)}  # fmt: skip


def real_run(run_dir: Path, quick: bool, progress=None) -> dict:
    """One real-time run into `run_dir`; returns its summary (also written as summary.json)."""
    from rt_target.runtime.launch import Launcher
    from rt_target.reports.summary import build_summary

    run_dir.mkdir(parents=True, exist_ok=True)
    scenario = None
    if quick:
        layer = run_dir / "bench-quick.toml"
        layer.write_text(QUICK_SCENARIO)
        scenario = [str(layer)]
    status = (lambda text: progress(f"real-time run: {text}")) if progress else None
    launcher = Launcher(scenario, out_dir=run_dir, status=status)
    launcher.command = "bench"
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, lambda signum, frame: launcher.request_stop(signal.Signals(signum).name))
        except ValueError:  # not the main thread: no handlers
            pass
    try:
        result = launcher.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if result.failure:
        raise RunFailed(result.failure.splitlines()[0])
    if result.interrupted:
        raise KeyboardInterrupt
    summary = build_summary(result, compare=False)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _arrays(run_dir: Path, node: str) -> dict:
    with np.load(run_dir / f"{node}.npz") as data:
        return {k: data[k] for k in data.files}


def end_to_end(run_dir: Path, scenario) -> dict:
    """Sample sent -> command in the plant's slot, per MPC step that answered, split into
    its parts (us), and how many plant ticks early the command was."""
    plant, mpc = _arrays(run_dir, "plant"), _arrays(run_dir, "mpc")
    plant_io = _arrays(run_dir, "plant_io")
    sent, seen = plant_io["sample_sent_ns"], plant_io["command_arrived_ns"]
    n = min(sent.size, mpc["timing_release_ns"].size)
    ran = mpc["timing_ran"][:n]
    j = np.flatnonzero((sent[:n] > 0) & (seen[:n] > 0) & ran)
    release, wake = mpc["timing_release_ns"][j], mpc["timing_wake_ns"][j]
    start, end = mpc["timing_start_ns"][j], mpc["timing_end_ns"][j]
    # The plant tick under way when the command landed; it was due at 10j + 10.
    plant_wake = plant["timing_wake_ns"]
    seen_tick = np.searchsorted(plant_wake, seen[j], side="right") - 1
    due_tick = (j + 1) * scenario.period_ticks("mpc")
    parts = {
        "total": seen[j] - sent[j],
        "sample_sent_to_mpc_release": release - sent[j],
        "mpc_release_latency": wake - release,
        "mpc_input_wait": start - wake,
        # The command is received on the MPC's CPU, by a thread that outranks the MPC: it
        # can be in its slot before the MPC's step has logged its own end.
        "mpc_work_to_command_in_slot": seen[j] - start,
        "mpc_tet": end - start,  # of the above
    }
    return {
        "commands": int(j.size),
        "us": {name: _pct(values / 1e3) for name, values in parts.items()},
        "ticks_to_spare": _spare(due_tick - seen_tick),
        "mpc_offset_us": _mpc_offset_us(run_dir),
    }


def _spare(ticks) -> dict:
    """Plant ticks between the one that saw a command and the one it was due at (0: just in time)."""
    if ticks.size == 0:
        return {"min": None, "p50": None, "max": None}
    return {"min": int(ticks.min()), "p50": float(np.median(ticks)), "max": int(ticks.max())}


def _mpc_offset_us(run_dir: Path) -> float | None:
    try:
        config = json.loads((run_dir / "run.json").read_text())
        return float(config["nodes"]["mpc"]["offset_us"])
    except (OSError, KeyError, ValueError):
        return None


def tet_fractions(summary: dict, run_dir: Path, scenario) -> dict:
    """TET / period per task (p50, p99, max), plus the MPC in the control phase alone and
    the DMDc at its discovery step."""
    out = {}
    arrays = {task: _arrays(run_dir, task) for task in TASKS}
    for task in TASKS:
        t = summary["tasks"][task]
        period_us = 1e6 / t["rate_hz"]
        a = arrays[task]
        tet_all = np.where(a["timing_ran"], a["timing_end_ns"] - a["timing_start_ns"], -1)
        out[task] = {
            "rate_hz": t["rate_hz"],
            "period_us": period_us,
            "steps": t["steps"],
            "misses": t["misses"],
            "tet_us": {k: t["tet_us"][k] for k in ("p50", "p99", "max")},
            "fraction": {k: t["tet_us"][k] / period_us for k in ("p50", "p99", "max")},
            "max_at_s": float(np.argmax(tet_all) * period_us / 1e6),  # the step's release, s after t0
        }
    mpc = arrays["mpc"]
    steps = np.arange(mpc["timing_ran"].size)
    control = mpc["timing_ran"] & ((steps + 1) * scenario.period_ticks("mpc") >= scenario.control_start_tick)
    tet_control = (mpc["timing_end_ns"][control] - mpc["timing_start_ns"][control]) / 1e3
    period_us = out["mpc"]["period_us"]
    control_stats = _pct(tet_control)
    fraction = {k: v / period_us for k, v in control_stats.items() if k != "count" and v is not None}
    out["mpc_control_phase"] = {"tet_us": control_stats, "fraction": fraction}
    dmdc = arrays["dmdc"]
    discovery_step = -(-scenario.training_end_tick // scenario.period_ticks("dmdc"))
    if discovery_step < dmdc["timing_ran"].size and dmdc["timing_ran"][discovery_step]:
        tet = float(dmdc["timing_end_ns"][discovery_step] - dmdc["timing_start_ns"][discovery_step]) / 1e3
        out["dmdc_discovery_step"] = {"step": int(discovery_step), "tet_us": tet,
                                      "fraction": tet / out["dmdc"]["period_us"]}  # fmt: skip
    return out


def cyclictest_baseline(seconds: float) -> dict:
    """cyclictest on the default core map's plant CPU (a C program's wake-up latency here)."""
    from rt_target.witness.cyclictest import run_cyclictest
    from rt_target.runtime.realtime import available_cpus
    from rt_target.config.scenario import load_scenario

    scenario = load_scenario()
    cpu = scenario.graph.clock.core
    if cpu not in available_cpus():
        return {"available": False, "reason": f"CPU {cpu} is not offered here"}
    return {"cpu": cpu, "seconds": seconds, **run_cyclictest(cpu, seconds)}


def run(runs: int, quick: bool, keep_dir: Path | None = None, progress=None) -> dict:
    """`runs` real-time runs one after the other (never two at once); figures per run and
    their spread across runs."""
    from rt_target.config.scenario import load_scenario

    base = Path(keep_dir) if keep_dir else Path(tempfile.mkdtemp(prefix="rt-bench-run-"))
    per_run, failures = [], []
    try:
        for i in range(runs):
            for attempt in range(ATTEMPTS):
                run_dir = base / (f"run-{i + 1}" + ("" if attempt == 0 else f"-retry{attempt}"))
                if progress:
                    what = "6 s quick scenario" if quick else "default 70 s scenario"
                    progress(f"real-time run {i + 1}/{runs} ({what}){' again' if attempt else ''}")
                started = time.monotonic()
                try:
                    summary = real_run(run_dir, quick, progress)
                    break
                except RunFailed as exc:
                    failures.append(f"run {i + 1}, attempt {attempt + 1}: {exc}")
                    if attempt + 1 == ATTEMPTS:
                        raise RunFailed(f"the real-time run failed {ATTEMPTS} times; last: {exc}") from None
            scenario = load_scenario([str(run_dir / "bench-quick.toml")] if quick else None)
            per_run.append({
                "run_dir": str(run_dir) if keep_dir else None,
                "scenario": summary["scenario"],
                "duration_s": summary["duration_s"],
                "cores": summary["cores"],
                "discovery_s": -(-scenario.training_end_tick // scenario.period_ticks("dmdc")) * scenario.period_ticks("dmdc")
                * scenario.tick_s,
                "control_start_s": scenario.control_start_tick * scenario.tick_s,
                "wall_s": time.monotonic() - started,
                "tet": tet_fractions(summary, run_dir, scenario),
                "end_to_end": end_to_end(run_dir, scenario),
                "missing_commands": summary["transfers"]["plant"].get("missing_commands", 0),
                "late_commands": summary["transfers"]["plant"].get("late_commands", 0),
            })  # fmt: skip
    finally:
        if not keep_dir:
            shutil.rmtree(base, ignore_errors=True)
    return {"runs": per_run, "failed_attempts": failures, "summary": summarise(per_run)}


def summarise(per_run: list[dict]) -> dict:
    """Across runs: median and min-max of each run's figure."""

    def across(get):
        return spread([get(r) for r in per_run])

    tet = {}
    for task in TASKS:
        tet[task] = {k: across(lambda r, t=task, k=k: r["tet"][t]["fraction"][k]) for k in ("p50", "p99", "max")}
        tet[task]["tet_us"] = {k: across(lambda r, t=task, k=k: r["tet"][t]["tet_us"][k]) for k in ("p50", "p99", "max")}
        tet[task]["misses"] = [r["tet"][task]["misses"] for r in per_run]
        tet[task]["max_at_s"] = [r["tet"][task]["max_at_s"] for r in per_run]
    tet["mpc_control_phase"] = {k: across(lambda r, k=k: r["tet"]["mpc_control_phase"]["fraction"].get(k))
                                for k in ("p50", "p99", "max")}  # fmt: skip
    tet["mpc_control_phase"]["tet_us"] = {k: across(lambda r, k=k: r["tet"]["mpc_control_phase"]["tet_us"][k])
                                          for k in ("p50", "p99", "max")}  # fmt: skip
    if all("dmdc_discovery_step" in r["tet"] for r in per_run):
        tet["dmdc_discovery_step"] = {
            "fraction": across(lambda r: r["tet"]["dmdc_discovery_step"]["fraction"]),
            "tet_us": across(lambda r: r["tet"]["dmdc_discovery_step"]["tet_us"]),
        }
    parts = per_run[0]["end_to_end"]["us"].keys()
    e2e = {part: {k: across(lambda r, p=part, k=k: r["end_to_end"]["us"][p][k]) for k in ("p50", "p99", "max")}
           for part in parts}  # fmt: skip
    spare = {k: across(lambda r, k=k: r["end_to_end"]["ticks_to_spare"][k]) for k in ("min", "p50", "max")}
    return {
        "runs": len(per_run),
        "scenario": per_run[0]["scenario"],
        "duration_s": per_run[0]["duration_s"],
        "cores": per_run[0]["cores"],
        "discovery_s": per_run[0]["discovery_s"],
        "control_start_s": per_run[0]["control_start_s"],
        "tet": tet,
        "end_to_end_us": e2e,
        "ticks_to_spare": spare,
        "commands_per_run": [r["end_to_end"]["commands"] for r in per_run],
        "missing_commands": [r["missing_commands"] for r in per_run],
        "late_commands": [r["late_commands"] for r in per_run],
        "mpc_offset_us": per_run[0]["end_to_end"]["mpc_offset_us"],
    }
