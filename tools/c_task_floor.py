"""The floor this machine gives a C task of the plant's shape, told like the plant's misses.

cyclictest does no work between its wake-ups, so it sees what the machine does to a CPU
(a vCPU stall) but not what it does to a task that works: on a VM, work can run many
times slower than usual for a moment without any stall that a sleeping thread would
notice. This builds tools/c_task.c (a 1 kHz C loop that touches as many pages a tick as a
plant tick does), runs it where and as the plant runs (its CPU and SCHED_FIFO priority,
cyclictest one priority above it waking every 200 us), and sets each of its deadline
misses beside cyclictest's stalls exactly as `rt-target run --beside` does for the plant.
Its rate of misses without a stall is the figure to set the plant's beside: a Python
plant missing more often than this C task is slower to recover than it need be.

    python tools/c_task_floor.py                   # 60 s on the plant's CPU
    python tools/c_task_floor.py --seconds 600 --json
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rt_target.apps.bench.timing import call_stats_us
from rt_target.witness.cyclictest import CyclictestBeside, attribute_misses
from rt_target.runtime.realtime import available_cpus
from rt_target.config.scenario import load_scenario

SOURCE = Path(__file__).with_name("c_task.c")
PERIOD_US = 1000


def build(workdir: Path) -> Path:
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise SystemExit("c_task_floor: no C compiler (cc) on PATH; install one (apt-get install gcc)")
    exe = workdir / "c_task"
    subprocess.run([compiler, "-O2", "-o", str(exe), str(SOURCE)], check=True)
    return exe


def measure(cpu: int, priority: int, pages: int, seconds: int) -> dict:
    """Run the C task beside cyclictest; its timing and its misses told the machine's or not."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = build(Path(tmp))
        witness = CyclictestBeside(cpu, priority=min(99, priority + 1))
        witness.start()
        try:
            out = Path(tmp) / "c_task.bin"
            subprocess.run([str(exe), str(cpu), str(priority), str(pages), str(PERIOD_US), str(seconds), str(out)],
                           check=True)  # fmt: skip
            log = np.fromfile(out, dtype=np.int64).reshape(-1, 3)
        finally:
            seen = witness.stop()
    release, latency, work = log[:, 0], log[:, 1], log[:, 2]
    report = {
        "cpu": cpu, "priority": priority, "pages": pages, "seconds": len(log) * PERIOD_US / 1e6,
        "work_us": call_stats_us(work), "latency_us": call_stats_us(latency),
        "misses": int(np.count_nonzero(latency + work > PERIOD_US * 1000)),
        "cyclictest": {k: v for k, v in seen.items() if k not in ("spike_end_ns", "spike_latency_us")},
    }  # fmt: skip
    if seen.get("available"):
        told = attribute_misses(release, release + latency + work, np.ones(len(log), bool), PERIOD_US * 1000, seen)
        report["told"] = told
        report["unexplained_per_minute"] = round(told["ours"] / (report["seconds"] / 60), 2)
    return report


def main(argv: list[str] | None = None) -> int:
    scenario = load_scenario()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    clock = scenario.graph.clock
    parser.add_argument("--cpu", type=int, default=clock.core, help=f"CPU (default: the {clock.name}'s)")
    parser.add_argument("--priority", type=int, default=clock.priority,
                        help=f"SCHED_FIFO priority (default: the {clock.name}'s); cyclictest runs one above it")  # fmt: skip
    parser.add_argument("--pages", type=int, default=1024, help="pages touched a tick (default 1024, a plant tick's)")
    parser.add_argument("--seconds", type=int, default=60, help="how long, whole seconds (default 60)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    args = parser.parse_args(argv)
    if args.cpu not in available_cpus():
        parser.error(f"--cpu {args.cpu}: this machine offers CPUs {sorted(available_cpus())}")
    if not 1 <= args.priority <= 98:
        parser.error(f"--priority {args.priority}: must be 1..98 (cyclictest runs one above it)")
    if args.pages < 1 or args.seconds < 1:
        parser.error("--pages and --seconds must be at least 1")
    report = measure(args.cpu, args.priority, args.pages, args.seconds)
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    w, lat = report["work_us"], report["latency_us"]
    print(f"C task, {args.pages} pages a tick at 1 kHz on CPU {args.cpu} (SCHED_FIFO {args.priority}), "
          f"{report['seconds']:.0f} s")  # fmt: skip
    print(f"  work p50/p99/max {w['median']:.1f}/{w['p99']:.1f}/{w['max']:.1f} us, wake-up latency p50/p99/max "
          f"{lat['median']:.1f}/{lat['p99']:.1f}/{lat['max']:.1f} us, deadline misses {report['misses']}")  # fmt: skip
    told = report.get("told")
    if told is None:
        print(f"  cyclictest beside: {report['cyclictest'].get('reason', 'unavailable')}")
        return 0
    print(f"  miss episodes {told['miss_episodes']}: with cyclictest stalled at the same time (the machine's) "
          f"{told['machine']}, without {told['ours']} ({report['unexplained_per_minute']} a minute; a miss would be "
          f"excused by coincidence {100 * told['chance_of_a_false_excuse']:.1f} % of the time)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
