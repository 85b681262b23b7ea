"""How fast each task can go on this machine: real runs with one task's rate raised, and
cyclictest beside every task, each miss told the machine's or ours.

    python tools/rate_headroom.py [--duration 60] [--out BENCHMARKS.md] [--json FILE]
    python tools/rate_headroom.py --plant 1000 2000 --mpc 100 --duration 20    # a quick look

Each configuration is `rt-target run --beside --duration D` of the default graph with one
rate changed (the plant at 1, 2, 5 and 10 kHz with the MPC at 100 Hz; the MPC at 100, 200,
500 and 1000 Hz with the plant at 1 kHz), on a flight that reaches the control phase at
4 s and repeats its roll manoeuvres to the end (so the MPC solves its QPs for nearly the
whole run). Per task: the misses of ours (those cyclictest beside it did not suffer too),
the machine's, TET / period p99 and release latency p99; and the highest rate of each task
with no miss of ours. `--out` writes the table into BENCHMARKS.md between its markers
(rt-target bench keeps the section).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rt_target.apps.bench.sections import write_section  # noqa: E402
from rt_target.apps.soak import soak_overlay  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402

PLANT_HZ, MPC_HZ = (1000, 2000, 5000, 10000), (100, 200, 500, 1000)
SECTION_BEGIN = "<!-- rate-headroom: tools/rate_headroom.py writes this section; rt-target bench keeps it -->"
SECTION_END = "<!-- /rate-headroom -->"
# The default flight compressed: 3 s of training sweeps, 1 s of validation pulses, control
# from 4 s (a model to fly with from the start of the control phase).
FLIGHT = """name = "headroom"
[phases]
training_end_s = 3.0
validation_end_s = 4.0
end_s = 10.0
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
[[validation.pulse]]
surface = "da"
start_s = 3.6
duration_s = 0.2
amplitude_deg = -2.0
[[control.roll]]
start_s = 4.5
duration_s = 1.0
p_com_dps = 30.0
[[control.roll]]
start_s = 7.0
duration_s = 1.0
p_com_dps = -30.0
"""


def one_run(tmp: Path, task: str, rate_hz: int, duration_s: float) -> dict:
    flight = tmp / "flight.toml"
    flight.write_text(FLIGHT)
    soak = tmp / "soak.toml"
    soak.write_text(soak_overlay(load_scenario([str(flight)]), duration_s))
    rate = tmp / f"{task}-{rate_hz}.toml"
    rate.write_text(f"[tasks.{task}]\nrate_hz = {rate_hz}\n")
    out = tmp / f"run-{task}-{rate_hz}"
    command = [sys.executable, "-m", "rt_target.cli", "run", "--beside", "--no-record", "--out", str(out),
               *(a for layer in (flight, soak, rate) for a in ("--scenario", str(layer)))]  # fmt: skip
    proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    summary_path = out / "summary.json"
    if not summary_path.exists():
        return {"task": task, "rate_hz": rate_hz, "error": (proc.stderr.strip().splitlines() or ["no summary"])[-1]}
    summary = json.loads(summary_path.read_text())
    beside = (summary.get("cyclictest") or {}).get("during", {}).get("tasks", {})
    tasks = {}
    for name, t in summary["tasks"].items():
        if name not in beside:
            continue
        period_us = 1e6 / t["rate_hz"]
        tasks[name] = {"rate_hz": t["rate_hz"], "steps": t["steps"], "misses": t["misses"] + t.get("skipped", 0),
                       "ours": beside[name]["ours"], "machine": beside[name]["machine"],
                       "tet_over_period_p99": t["tet_us"]["p99"] / period_us,
                       "latency_p99_us": t["latency_us"]["p99"]}  # fmt: skip
    return {"task": task, "rate_hz": rate_hz, "failure": summary.get("failure"), "tasks": tasks,
            "lockstep_match": summary.get("lockstep_match")}  # fmt: skip


def table(results: list[dict], duration_s: float) -> list[str]:
    lines = [
        "| raised | rate | task | steps | misses: ours / machine's | TET/period p99 | latency p99 (µs) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['task']} | {r['rate_hz']} Hz | — | — | the run did not start: {r['error']} | — | — |")
            continue
        for name, t in r["tasks"].items():
            lines.append(f"| {r['task']} | {r['rate_hz']} Hz | {name} ({t['rate_hz']:g} Hz) | {t['steps']} | "
                         f"{t['ours']} / {t['machine']} | {t['tet_over_period_p99']:.3f} | {t['latency_p99_us']:.0f} |")
    best = {}  # per task, the highest rate it ran at in a run with no miss of ours anywhere
    for r in results:
        if "error" in r or r.get("failure") or any(t["ours"] for t in r["tasks"].values()):
            continue
        for name, t in r["tasks"].items():
            best[name] = max(best.get(name, 0), t["rate_hz"])
    tried = sorted({r["task"] for r in results})
    lines += ["", f"Highest rate with no miss of ours (in any task of the run) in a {duration_s:g} s run: "
              + "; ".join(f"{task} {best[task]:g} Hz" if task in best else f"{task}: none" for task in tried) + "."]
    return lines


def section(results: list[dict], duration_s: float, command: str) -> str:
    return "\n".join([
        SECTION_BEGIN,
        "## 8. Rate headroom: how fast each task can go",
        "",
        f"Generated by `{command}`: real runs of the default graph, one task's rate raised per run, "
        f"{duration_s:g} s each, cyclictest beside every task (`--beside`): a miss is ours when cyclictest on the "
        "task's CPU did not stall at the same time. TET/period p99 is the raised task's work against its period; "
        "latency is release to wake-up. The flight reaches the control phase at 4 s and repeats its rolls to the end, "
        "so the MPC solves its QPs for nearly the whole run.",
        "",
        *table(results, duration_s),
        SECTION_END,
    ])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="each run's length (s; default 60)")
    parser.add_argument("--plant", type=int, nargs="*", default=list(PLANT_HZ), metavar="HZ", help="plant rates")
    parser.add_argument("--mpc", type=int, nargs="*", default=list(MPC_HZ), metavar="HZ", help="MPC rates")
    parser.add_argument("--out", metavar="FILE", help="write the section into FILE (BENCHMARKS.md)")
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--from-json", metavar="FILE", help="render the results of an earlier --json instead of running")
    args = parser.parse_args(argv)
    if args.duration < 10:
        parser.error(f"--duration {args.duration:g}: at least 10 s (the control phase starts at 4 s)")
    # The MPC at 100 Hz is the plant's 1 kHz run: flown once.
    configurations = [("plant", hz) for hz in args.plant] + [("mpc", hz) for hz in args.mpc
                                                             if not (hz == 100 and 1000 in args.plant)]  # fmt: skip
    results = json.loads(Path(args.from_json).read_text()) if args.from_json else []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (task, hz) in enumerate([] if args.from_json else configurations):
            print(f"rate_headroom: {i + 1}/{len(configurations)}: {task} at {hz} Hz, {args.duration:g} s ...",
                  file=sys.stderr, flush=True)  # fmt: skip
            results.append(one_run(Path(tmp), task, hz, args.duration))
    lines = table(results, args.duration)
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    if args.out:
        command = "python tools/rate_headroom.py" + (f" --duration {args.duration:g}" if args.duration != 60 else "")
        write_section(Path(args.out), SECTION_BEGIN, SECTION_END,
                      section(results, args.duration, command + " --out BENCHMARKS.md"))
        print(f"rate_headroom: wrote section 8 into {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
