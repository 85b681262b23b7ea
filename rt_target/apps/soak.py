"""The soak test: the real-time target for a long time, with an assertion on misses.

What runs: one real-time run, not runs back to back (which would leave gaps of a few
seconds of process start-up between them). The scenario keeps its training and
validation phases and then repeats its control phase's roll manoeuvres, with the
control phase's own period (20 s by default), until the duration is up: the MPC flies
the whole time and the DMDc keeps its 10 Hz loop going.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from rt_target.reports.tables import beside_lines
from rt_target.config.scenario import Scenario, layers_of, load_scenario
from rt_target.runtime.realtime import dies_with_us

DURATION = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(s|m|min|h)?\s*$")


def parse_duration(text: str) -> float:
    """'30m', '1h', '90s' or '45' (seconds) -> seconds."""
    match = DURATION.match(str(text))
    if not match:
        raise ValueError(f"--duration {text!r}: use a number of seconds or a suffix s, m or h, e.g. 30m")
    value, unit = float(match.group(1)), match.group(2) or "s"
    seconds = value * {"s": 1, "m": 60, "min": 60, "h": 3600}[unit]
    if seconds <= 0:
        raise ValueError(f"--duration {text!r}: must be > 0")
    return seconds


def soak_overlay(base: Scenario, duration_s: float) -> str:
    """A scenario layer: the end moved to `duration_s`, the control phase's rolls repeated."""
    start, end = base.phases.validation_end_s, base.phases.end_s
    if duration_s <= start:
        raise ValueError(
            f"--duration {duration_s:g} s: a soak must reach the control phase, which starts at {start:g} s"
        )
    period = end - start
    lines = ["# Soak: the control phase's rolls repeated until the end.", "[phases]", f"end_s = {duration_s!r}", ""]
    repeat = 0
    while start + repeat * period < duration_s:
        for roll in base.rolls:
            roll_start = roll.start_s + repeat * period
            if roll_start + roll.duration_s <= duration_s:
                lines += ["[[control.roll]]", f"start_s = {roll_start!r}", f"duration_s = {roll.duration_s!r}",
                          f"p_com_dps = {roll.p_com_dps!r}", ""]  # fmt: skip
        repeat += 1
    if not any(line == "[[control.roll]]" for line in lines):
        lines += ["[control]", "roll = []"]  # too short for a manoeuvre: level flight under control
    return "\n".join(lines)


def write_soak_scenario(base_path, duration_s: float, run_dir: Path) -> list[str]:
    """The scenario layers of the soak run (the user's file, if any, then the soak layer)."""
    base = load_scenario(base_path)
    layer = run_dir / "soak.toml"
    layer.write_text(soak_overlay(base, duration_s))
    return [str(p) for p in layers_of(base_path)] + [str(layer)]


def start_load(duration_s: float) -> tuple[subprocess.Popen, str]:
    """stress-ng on every CPU at normal priority: CPU, memory and file-system pressure."""
    exe = shutil.which("stress-ng")
    if exe is None:
        raise FileNotFoundError("--load needs stress-ng, which is not installed (apt-get install stress-ng)")
    cmd = [exe, "--cpu", "0", "--cpu-load", "50", "--vm", "1", "--vm-bytes", "256M", "--hdd", "1",
           "--hdd-bytes", "64M", "--timeout", f"{int(duration_s) + 30}s", "--quiet"]  # fmt: skip
    return subprocess.Popen(dies_with_us(cmd), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), " ".join(cmd)


def miss_times(run_dir: Path, task: str) -> list[float]:
    """Time (s after the task's first release) of every step that missed its deadline or was skipped."""
    with np.load(run_dir / f"{task}.npz") as a:
        release, end, ran = a["timing_release_ns"], a["timing_end_ns"], a["timing_ran"]
        period = int(a["timing_period_ns"])
    steps = np.flatnonzero(~ran | (end > release + period))
    return (steps * (period / 1e9)).tolist()


def soak_report(summary: dict, run_dir: Path, load_command: str | None, cyclictest: dict | None,
                machine: dict | None = None) -> dict:  # fmt: skip
    tasks = {}
    for task, t in summary["tasks"].items():
        times = miss_times(run_dir, task)
        tasks[task] = {
            "steps": t["steps"], "misses": t["misses"], "miss_episodes": t["miss_episodes"],
            "late_wakeups": t["late_wakeups"], "late_wakeup_episodes": t["late_wakeup_episodes"],
            "tet_us_max": t["tet_us"]["max"], "tet_us_p99": t["tet_us"]["p99"],
            "latency_us_max": t["latency_us"]["max"], "latency_us_p99": t["latency_us"]["p99"],
            "miss_times_s": times,
        }  # fmt: skip
    return {
        "duration_s": summary["duration_s"], "run_dir": str(run_dir), "load": load_command,
        "what_ran": "one real-time run; the control phase's roll manoeuvres repeated after the validation phase",
        "tasks": tasks, "cores": summary.get("cores"), "cyclictest": cyclictest, "transfers": summary.get("transfers"),
        "interrupted": summary.get("interrupted"), "failure": summary.get("failure"),
        "machine": machine, "control": summary.get("control"),
    }  # fmt: skip


def machine_lines(machine: dict | None) -> list[str]:
    """What the machine was doing over the soak, as measured (rt_target.apps.bench.machine.LoadOver)."""
    if not machine:
        return []
    start, end = machine["loadavg_start"][0], machine["loadavg_end"][0]
    return [f"- The machine over the soak: load average {start:.2f} at the start and {end:.2f} at the end (1 min, "
            f"{machine['cpus']} CPUs); all CPUs {100 * machine['busy_fraction']:.0f} % busy, "
            f"{100 * machine['other_fraction']:.0f} % of them with work other than the soak's processes; the "
            f"hypervisor's steal {100 * machine['steal_fraction']:.0f} %."]  # fmt: skip


def control_line(control: dict | None) -> str:
    if not control or control.get("ok") is None:
        why = "; ".join((control or {}).get("why") or ["no verdict"])
        return f"Control phase: not flown ({why})."
    if control["ok"]:
        return f"Control phase: OK, flown by {control.get('flown_by', 'its controller')} throughout."
    return "Control phase: NOT OK: " + "; ".join(control["why"]) + "."


def soak_markdown(report: dict) -> str:
    lines = [
        f"# Soak report: {report['duration_s'] / 60:.1f} min",
        "",
        f"- What ran: {report['what_ran']}.",
        f"- Load: {'`' + report['load'] + '` (`--load`)' if report['load'] else 'none added (no `--load`)'}.",
        *machine_lines(report.get("machine")),
        f"- {control_line(report.get('control'))}",
        f"- Run directory: `{report['run_dir']}` (run.mcap, summary.json, soak.json).",
        "",
        "| task | steps | misses (steps) | miss episodes | wake-ups later than a period (episodes) | TET p99 / max [us] | latency p99 / max [us] |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, t in report["tasks"].items():
        lines.append(
            f"| {task} | {t['steps']} | {t['misses']} | {t['miss_episodes']} | {t['late_wakeups']} ({t['late_wakeup_episodes']}) "
            f"| {t['tet_us_p99']:.0f} / {t['tet_us_max']:.0f} | {t['latency_us_p99']:.0f} / {t['latency_us_max']:.0f} |"
        )
    ct = report.get("cyclictest") or {}
    if "before" in ct:
        lines += ["", "cyclictest at 1 kHz on the clock task's CPU, for comparison (the floor this machine gives a C program):", "",
                  "| when | samples | latency p50 / p99 / max [us] | wake-ups later than 1 ms (episodes) |", "|---|---|---|---|"]  # fmt: skip
        for when in ("before", "after"):
            c = ct.get(when) or {}
            if c.get("available"):
                lat = c["latency_us"]
                lines.append(f"| {when} | {c['samples']} | {lat['p50']:.0f} / {lat['p99']:.0f} / {lat['max']:.0f} "
                             f"| {c['later_than_period']} ({c['late_episodes']}) |")  # fmt: skip
    during = ct.get("during")
    if during:
        lines += ["", "cyclictest beside the tasks for the whole soak, on each of their CPUs, one priority above all of ours there:", "",
                  *(line.strip() for line in beside_lines(during))]  # fmt: skip
    # The clock task (the first, the fastest) has the most steps to miss: its misses in time.
    clock, first = next(iter(report["tasks"].items()), (None, None))
    if first and first["miss_times_s"]:
        per_minute = np.bincount((np.asarray(first["miss_times_s"]) // 60).astype(int))
        lines += ["", f"{clock} misses per minute of the run: " + ", ".join(map(str, per_minute.tolist())),
                  "", f"Times of the {clock}'s misses (s since the start; all of them in soak.json): "
                  + ", ".join(f"{t:.3f}" for t in first["miss_times_s"][:200])
                  + (" ..." if len(first["miss_times_s"]) > 200 else "")]  # fmt: skip
    return "\n".join(lines) + "\n"


def write_report(report: dict, run_dir: Path) -> Path:
    (run_dir / "soak.json").write_text(json.dumps(report, indent=2) + "\n")
    path = run_dir / "soak.md"
    path.write_text(soak_markdown(report))
    return path
