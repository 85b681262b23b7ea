"""What `rt-target run --trace` costs the plant: interleaved runs with and without it.

    flock /tmp/rt-target.lock python tools/trace_cost.py [--pairs 3] [--duration 20] [--out DIR]

Runs `rt-target run --duration D` and `rt-target run --duration D --trace` in turns (the
order swapped every pair, so a drift of the machine's load falls on both), as root, and
prints the plant's TET and release latency (p50, p99, max, from each run's summary.json)
and its misses, each run's and the median of each kind, as a Markdown table
(docs/profile.md). The machine is shared: hold the lock, and read the figures as what
they are, a few runs on a busy VM.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def one_run(out: Path, duration_s: float, trace: bool, scenario: str | None) -> dict:
    command = [sys.executable, "-m", "rt_target.cli", "run", "--duration", str(duration_s), "--out", str(out)]
    command += ["--scenario", scenario] if scenario else []
    command += ["--trace"] if trace else []
    proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=duration_s * 4 + 300)
    summary = json.loads((out / "summary.json").read_text())
    plant = summary["tasks"][summary.get("clock") or "plant"]
    traced = summary.get("sched_trace") or {}
    return {"trace": trace, "exit": proc.returncode, "tet": plant["tet_us"], "latency": plant["latency_us"],
            "misses": plant["misses"], "events": traced.get("events"), "dropped": traced.get("dropped_events")}  # fmt: skip


def table(runs: list[dict]) -> str:
    lines = ["| run | `--trace` | plant TET p50 / p99 / max [µs] | release latency p50 / p99 / max [µs] | misses | "
             "scheduler events (dropped) |", "|---|---|---|---|---|---|"]  # fmt: skip
    for i, r in enumerate(runs, 1):
        tet, lat = r["tet"], r["latency"]
        events = f"{r['events']} ({r['dropped']})" if r["trace"] else "-"
        lines.append(f"| {i} | {'yes' if r['trace'] else 'no'} | {tet['p50']:.1f} / {tet['p99']:.1f} / {tet['max']:.0f} "
                     f"| {lat['p50']:.1f} / {lat['p99']:.1f} / {lat['max']:.0f} | {r['misses']} | {events} |")  # fmt: skip
    for trace in (False, True):
        kind = [r for r in runs if r["trace"] == trace]
        if not kind:
            continue

        def med(key, stat):
            return statistics.median(r[key][stat] for r in kind)

        lines.append(f"| median | {'yes' if trace else 'no'} | {med('tet', 'p50'):.1f} / {med('tet', 'p99'):.1f} / "
                     f"{med('tet', 'max'):.0f} | {med('latency', 'p50'):.1f} / {med('latency', 'p99'):.1f} / "
                     f"{med('latency', 'max'):.0f} | {statistics.median(r['misses'] for r in kind):g} | |")  # fmt: skip
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=3, help="pairs of runs (default 3)")
    parser.add_argument("--duration", type=float, default=20.0, metavar="S", help="seconds of each run (default 20)")
    parser.add_argument("--scenario", help="the runs' scenario (default: the built-in one)")
    parser.add_argument("--out", metavar="DIR", help="keep the runs here (default: a temporary directory)")
    args = parser.parse_args(argv)
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="rt-trace-cost-"))
    runs = []
    for pair in range(args.pairs):
        for trace in ((False, True) if pair % 2 == 0 else (True, False)):
            out = work / f"pair{pair + 1}-{'trace' if trace else 'plain'}"
            runs.append(one_run(out, args.duration, trace, args.scenario))
            print(f"trace_cost: pair {pair + 1}, --trace {'yes' if trace else 'no'}: plant TET p99 "
                  f"{runs[-1]['tet']['p99']:.1f} us (exit {runs[-1]['exit']})", file=sys.stderr)  # fmt: skip
    print(f"{args.pairs} pairs of {args.duration:g} s runs, interleaved:\n")
    print(table(runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
