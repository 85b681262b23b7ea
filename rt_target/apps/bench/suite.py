"""The benchmark suite in order: the transport and the real-time run(s) first (other work
disturbs them most, so they get the quiet moment the suite was started in), then the
compute benchmarks (MPC grid, DMDc, plant, lockstep); the machine is described, its load
checked before each part and the other work during each part measured."""

from __future__ import annotations

import gc
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import rt_target.runtime.realtime  # noqa: F401  (reads the process's CPUs at import, before anything else runs)
from rt_target.apps.bench import checks, dmdc, machine, mpc, peers, plant, realtime, transport
from rt_target.apps.bench.timing import single_blas_thread


@dataclass(frozen=True)
class Profile:
    repeats: int
    mpc_steps: int  # timed MPC steps per grid cell and repeat
    mpc_warmup: int
    dmdc_budget_s: float  # per DMDc grid cell and repeat (at least 3 calls)
    plant_ticks: int
    transport_messages: int  # per message size and repeat
    realtime_runs: int
    cyclictest_s: float  # on the plant's CPU just before the real-time runs (0: none)


FULL = Profile(repeats=5, mpc_steps=600, mpc_warmup=100, dmdc_budget_s=0.1, plant_ticks=5000,
               transport_messages=2000, realtime_runs=3, cyclictest_s=10.0)  # fmt: skip
QUICK = Profile(repeats=2, mpc_steps=120, mpc_warmup=30, dmdc_budget_s=0.01, plant_ticks=1000,
                transport_messages=300, realtime_runs=1, cyclictest_s=0.0)  # fmt: skip


class _Quiet:
    def __call__(self, text: str) -> None:
        pass

    def section(self, text: str) -> None:
        pass


def run_suite(quick: bool = False, progress=None, keep_runs: Path | None = None) -> dict:
    """Every figure of the suite as one JSON-ready dict (report.markdown renders it)."""
    profile = QUICK if quick else FULL
    progress = progress or _Quiet()
    started = time.monotonic()
    results = {
        "suite": {"quick": quick, "repeats": profile.repeats, "profile": asdict(profile),
                  "started": time.strftime("%Y-%m-%d %H:%M %Z")},
        "machine": machine.describe(),
    }  # fmt: skip
    progress.section("checking the machine's load")
    results["load"] = {"before_the_suite": machine.load_now()}
    results["other_work"] = {}
    # The real-time figures first, while the quiet moment the suite was started in lasts:
    # other work disturbs them most.
    progress.section("zenoh one-way latency between two processes")
    with machine.OtherWork() as other:
        results["transport"] = transport.run(profile.repeats, profile.transport_messages, progress=progress)
    results["other_work"]["transport"] = other.result
    progress.section("the transport's floor: a raw AF_UNIX datagram between two processes")
    results["peers"] = {"transport_floor": peers.unix_datagram_floor(transport.message_bytes(),
                                                                     count=profile.transport_messages)}  # fmt: skip
    if profile.cyclictest_s:
        progress.section(f"cyclictest for {profile.cyclictest_s:g} s on the plant's CPU: this machine's wake-up floor")
        results["cyclictest"] = realtime.cyclictest_baseline(profile.cyclictest_s)
    results["load"]["before_the_real_run"] = machine.load_now()
    progress.section(f"real-time run{'s' if profile.realtime_runs > 1 else ''} ({profile.realtime_runs})")
    with machine.OtherWork() as other:
        results["realtime"] = realtime.run(profile.realtime_runs, quick, keep_runs, progress=progress)
    results["other_work"]["real-time runs"] = other.result
    results["load"]["before_the_compute_benchmarks"] = machine.load_now()
    was_enabled = gc.isenabled()
    with single_blas_thread() as threads, machine.OtherWork() as compute:
        results["suite"]["blas_threads"] = threads
        gc.collect()
        gc.disable()  # as in a node's loop: no collector pauses inside the timings
        try:
            progress.section(f"MPC grid: {len(mpc.grid_cells())} horizon pairs x {profile.repeats} repeats")
            results["mpc"] = mpc.run(profile.repeats, profile.mpc_steps, profile.mpc_warmup, progress=progress)
            gc.collect()
            progress.section("DMDc: discovery time against snapshots and states, and the task's discovery step")
            results["dmdc"] = dmdc.run(profile.repeats, profile.dmdc_budget_s, progress=progress)
            gc.collect()
            progress.section("peers: Clarabel, DAQP and OSQP on the MPC's QPs of a clean flight")
            results["peers"]["qp"] = peers.qp_peers(steps=200, passes=profile.repeats)
            gc.collect()
            progress.section("peers: PyDMD's DMDc and numpy least squares on the same snapshots")
            results["peers"]["dmdc"] = peers.dmdc_peers(profile.dmdc_budget_s)
            gc.collect()
            progress.section("plant step and the lockstep scenario")
            results["plant"] = plant.run(profile.repeats, profile.plant_ticks, progress=progress)
            gc.collect()
            progress.section("the safety checks: message tags and the plant's supervision")
            results["checks"] = checks.run(profile.repeats, profile.dmdc_budget_s * 2, progress=progress)
        finally:
            if was_enabled:
                gc.enable()
    results["other_work"]["compute benchmarks"] = compute.result
    results["suite"]["wall_s"] = time.monotonic() - started
    return results
