"""The choice behind `rt-target study --cluster`, measured: Dask distributed against Ray
and the local process pool, on this machine, on the same work.

    python tools/cluster_bench.py [--workers 2] [--seeds 2]
    python tools/cluster_bench.py --scaling 1 2 4 [--seeds 4] [--out BENCHMARKS.md]

For each engine, with `--workers` local worker processes: the time to bring the cluster
up, the round trip of 200 empty tasks (the per-unit overhead), and a small study (the clean
and medium cases, `--seeds` seeds, no margins: the same units `rt-target study` runs),
its wall time and whether its results equal the process pool's bit for bit (wall-clock
figures left out: they are how long each unit took). Needs
`pip install distributed ray` (Ray is measured, not a dependency).

--scaling W ...: the small study (medium noise only, every seed one unit) on a local Dask
cluster of W worker processes each, its wall time and speed-up against one worker; with
--out, written into BENCHMARKS.md between its markers (rt-target bench keeps the section).
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rt_target.apps.bench.sections import write_section  # noqa: E402
from rt_target.apps.study.cluster import without_timing  # noqa: E402
from rt_target.apps.study.runner import ProgressLine, StudyPlan, run_plan  # noqa: E402


def _nothing(i):
    return i


class _Quiet:
    def write(self, _):
        pass

    def flush(self):
        pass

    def isatty(self):
        return False


def _empty_round_trip(executor, n: int = 200) -> float:
    started = time.perf_counter()
    assert sorted(f.result() for f in as_completed([executor.submit(_nothing, i) for i in range(n)])) == list(range(n))
    return (time.perf_counter() - started) / n


class _RayExecutor:
    """Ray's tasks as concurrent.futures futures (ObjectRef.future())."""

    def __init__(self, ray):
        self.ray = ray
        self.remote = {}

    def submit(self, fn, *args):
        if fn not in self.remote:
            self.remote[fn] = self.ray.remote(fn)
        return self.remote[fn].remote(*args).future()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _study(plan, executor):
    units = plan.units()
    raw = run_plan(plan, ProgressLine(units, stream=_Quiet()), executor=executor)
    return raw["wall_s"], pickle.dumps(without_timing(raw["seeds"]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    parser.add_argument("--seeds", type=int, default=2, help="seeds of the small study (default 2)")
    parser.add_argument("--scaling", type=int, nargs="+", metavar="W", help="Dask worker counts to compare instead")
    parser.add_argument("--out", metavar="FILE", help="with --scaling: write the table into FILE (BENCHMARKS.md)")
    args = parser.parse_args(argv)
    if args.scaling:
        return scaling(args.scaling, args.seeds, args.out)
    plan = StudyPlan(None, tuple(range(1, args.seeds + 1)), ("clean", "medium"), margin_seeds=0, margin_cases=(),
                     workers=args.workers)  # fmt: skip
    rows = {}

    started = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        pool.submit(_nothing, 0).result()
        up = time.perf_counter() - started
        trip = _empty_round_trip(pool)
    wall, reference = _study(plan, None)
    rows["process pool"] = (up, trip, wall, True)

    from distributed import Client, LocalCluster

    started = time.perf_counter()
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:  # fmt: skip
        up = time.perf_counter() - started
        with client.get_executor(pure=False) as executor:
            trip = _empty_round_trip(executor)
            wall, result = _study(plan, executor)
    rows["Dask distributed"] = (up, trip, wall, result == reference)

    import ray

    started = time.perf_counter()
    ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(ROOT)}})  # fmt: skip
    try:
        executor = _RayExecutor(ray)
        executor.submit(_nothing, 0).result()
        up = time.perf_counter() - started
        trip = _empty_round_trip(executor)
        wall, result = _study(plan, executor)
        rows["Ray"] = (up, trip, wall, result == reference)
    finally:
        ray.shutdown()

    print(f"{args.workers} local workers; small study: clean and medium, {args.seeds} seed(s), no margins "
          f"({len(plan.units())} units)")  # fmt: skip
    print(f"{'engine':<18}{'start s':>9}{'empty task ms':>15}{'study s':>9}  same results as the pool")
    for name, (up, trip, wall, same) in rows.items():
        print(f"{name:<18}{up:>9.2f}{trip * 1e3:>15.2f}{wall:>9.1f}  {'yes' if same else 'NO'}")
    return 0


SECTION_BEGIN = "<!-- cluster-scaling: tools/cluster_bench.py writes this section; rt-target bench keeps it -->"
SECTION_END = "<!-- /cluster-scaling -->"


def scaling(worker_counts: list[int], seeds: int, out: str | None = None) -> int:
    import os

    from distributed import Client, LocalCluster

    plan = StudyPlan(None, tuple(range(1, seeds + 1)), ("medium",), margin_seeds=0, margin_cases=())
    walls = {}
    for workers in worker_counts:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client, client.get_executor(pure=False) as executor:  # fmt: skip
            walls[workers], _ = _study(plan, executor)
    cores = os.cpu_count()
    lines = [f"| Dask workers | wall (s) | speed-up against {worker_counts[0]} |", "|---|---|---|"]
    lines += [f"| {w} | {wall:.1f} | {walls[worker_counts[0]] / wall:.2f}x |" for w, wall in walls.items()]
    print("\n".join(lines))
    if out:
        text = "\n".join([
            SECTION_BEGIN, "## 9. Studies on a Dask cluster: scaling", "",
            f"Generated by `python tools/cluster_bench.py --scaling {' '.join(map(str, worker_counts))} --seeds {seeds} "
            f"--out BENCHMARKS.md`: `rt-target study`'s work units (medium noise, {seeds} seeds, no margins: "
            f"{len(plan.units())} units of every controller and method) on a local Dask cluster of worker processes, "
            f"one thread each, on this machine's {cores} cores (more workers than cores share them). The results are "
            "the process pool's bit for bit (tests/test_study_cluster.py); the speed-up is what more workers buy "
            "on this machine, not on a cluster of many.", "", *lines, SECTION_END])  # fmt: skip
        write_section(Path(out), SECTION_BEGIN, SECTION_END, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
