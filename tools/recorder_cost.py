"""What the recorder costs a plant tick, and the plant's TET, in real runs of two trees
interleaved (say, before and after a change to the recording): same machine, same moment.

    python tools/recorder_cost.py --tree A=PATH_A --tree B=PATH_B [--duration 30] [--repeats 3]

Each tree is a checkout with its own .venv (`make test` or `make run` makes it). Each run
is `rt-target run --duration D` of that tree; the recorder process's CPU time is read from
/proc over the middle of the flight (from SETTLE_S after the nodes started to SETTLE_S
before the end: its start-up, imports and viewer, and the file's index, left out) and
divided by the plant's ticks in that window (1 kHz); the plant's TET comes from the run's
summary.json. Prints, per tree, the median
over its runs of: recorder CPU per plant tick (us), plant TET p50 / p99 (us), and the
recording's size.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import psutil

POLL_S = 0.1
SETTLE_S = 4.0


def one_run(tree: Path, duration_s: float, out: Path) -> dict:
    proc = subprocess.Popen([str(tree / ".venv" / "bin" / "rt-target"), "run", "--duration", str(duration_s),
                             "--out", str(out)], cwd=tree, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    recorder, started, window = None, None, []
    while proc.poll() is None:
        if recorder is None and (out / "pids.json").exists():
            try:
                recorder = psutil.Process(json.loads((out / "pids.json").read_text())["recorder"])
                started = time.monotonic()
            except (json.JSONDecodeError, KeyError, psutil.Error):
                recorder = None
        if recorder is not None and SETTLE_S <= time.monotonic() - started <= duration_s - SETTLE_S:
            try:
                times = recorder.cpu_times()
                window.append((time.monotonic(), times.user + times.system))
            except psutil.Error:
                pass
        time.sleep(POLL_S)
    _, err = proc.communicate()
    summary = json.loads((out / "summary.json").read_text())
    if summary.get("failure"):
        raise SystemExit(f"{tree}: the run failed: {summary['failure']}\n{err[-2000:]}")
    plant = summary["tasks"]["plant"]  # the default graph's clock task
    if len(window) < 2:
        raise SystemExit(f"--duration {duration_s:g}: too short to measure; give at least {3 * SETTLE_S:g} s")
    (t_a, cpu_a), (t_b, cpu_b) = window[0], window[-1]
    ticks = (t_b - t_a) * plant["rate_hz"]
    return {"recorder_us_per_tick": (cpu_b - cpu_a) / ticks * 1e6, "tet_p50_us": plant["tet_us"]["p50"],
            "tet_p99_us": plant["tet_us"]["p99"], "mcap_mb": (out / "run.mcap").stat().st_size / 1e6}  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tree", action="append", required=True, metavar="NAME=PATH",
                        help="a checkout with its .venv; give two or more")  # fmt: skip
    parser.add_argument("--duration", type=float, default=30.0, help="each run's length (s; default 30)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per tree, interleaved (default 3)")
    args = parser.parse_args(argv)
    trees = {}
    for spec in args.tree:
        name, _, path = spec.partition("=")
        if not path or not (Path(path) / ".venv" / "bin" / "rt-target").exists():
            parser.error(f"--tree {spec!r}: give NAME=PATH of a checkout with a .venv (run `make test` in it first)")
        trees[name] = Path(path).resolve()
    rows = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            for name, tree in trees.items():
                out = Path(tmp) / f"{name}-{i}"
                rows[name].append(one_run(tree, args.duration, out))
                r = rows[name][-1]
                print(f"  {name} run {i + 1}: recorder {r['recorder_us_per_tick']:.1f} us/tick, plant TET p50 "
                      f"{r['tet_p50_us']:.1f} p99 {r['tet_p99_us']:.1f} us, run.mcap {r['mcap_mb']:.1f} MB", flush=True)
    print(f"\n{args.duration:g} s runs, {args.repeats} per tree interleaved; medians:")
    print(f"{'tree':<12}{'recorder us/tick':>18}{'plant TET p50':>15}{'p99':>8}{'run.mcap MB':>13}")
    for name, runs in rows.items():
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        print(f"{name:<12}{med['recorder_us_per_tick']:>18.1f}{med['tet_p50_us']:>15.1f}{med['tet_p99_us']:>8.1f}"
              f"{med['mcap_mb']:>13.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
