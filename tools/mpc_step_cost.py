"""CPU cost of `MpcTask.step` over a recorded lockstep flight, per QP solver, and of the solve alone.

    .venv/bin/python tools/mpc_step_cost.py                    # both solvers, default scenario, clean
    .venv/bin/python tools/mpc_step_cost.py --solver daqp --noise high --seed 1 --method robust
    .venv/bin/python tools/mpc_step_cost.py --profile 25       # cProfile's 25 costliest functions too

The case is flown once in lockstep (the study's cases: rt_target/apps/study/cases.py) and every
control step's (state, inputs) is recorded. Each recorded step is then replayed, `--passes`
times over the sequence, back to back, and timed with the thread's CPU clock
(time.thread_time_ns: what the step costs the MPC's process, not what another engineer's job
costs it), with the collector off as in a real-time node. The step is a function of (state,
inputs), so a replay is the step as flown. The steps that take a model update (a QP build,
milliseconds) are left out: the figures are the control steps'. "solve" is the QP solve
alone (`MpcQp.solve`, the solver's own update and result included) on the same QP, timed
right after the step (gradient and bounds computed outside the clock), so step - solve is
the cost outside the solver. Each figure is the median over `--repeats` repeats, the solvers
interleaved, with the repeats' min and max: on a shared machine the spread is the other jobs'.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import gc
import inspect
import json
import os
import pstats
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc_node.task import MpcTask  # noqa: E402
from rt_target.apps.study.cases import scenario_for  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402

clock_ns = time.thread_time_ns


def case_scenario(noise: str, seed: int, method: str, solver: str):
    scenario = scenario_for(load_scenario(), noise, seed, method)
    config = scenario.config_of("mpc")
    if "solver" in {f.name for f in fields(config)}:
        scenario = scenario.with_config("mpc", replace(config, solver=solver))
    elif solver != "clarabel":
        raise SystemExit(f"--solver {solver}: this tree's MPC has no [mpc] solver (Clarabel only)")
    return scenario


def record(scenario) -> tuple[MpcTask, list]:
    """The MPC task and every control step's (state, inputs) of one lockstep flight."""
    task = MpcTask(scenario)
    steps = []
    step = task.step

    def recording(state, inputs):
        if inputs.get("model") is None and state.controller is not None:
            if inputs["release"].effective_tick >= task.control_start_tick:
                steps.append((state, inputs))
        return step(state, inputs)

    task.step = recording
    simulate(scenario, "mpc", tasks={"mpc": task})
    task.step = step
    return task, steps


def qp_of(task: MpcTask, state, inputs):
    """(qp, f, b, memory) the step solves, computed as the controller does."""
    controller = state.controller
    sample = inputs["sample"]
    _, x = task._estimate(state, sample)
    memory = controller.start(sample.applied_command) if state.memory is None else controller.follow(
        state.memory, sample.applied_command)  # fmt: skip
    x = np.asarray(x, float)
    reference = controller.reference(sample.p_com, sample.beta_com)
    u_int = controller.integral.step(memory.u_int, reference, x)
    f = controller.qp.gradient(x, memory.u_mpc, reference)
    return controller.qp, f, controller.bounds(memory, u_int), memory


def solve_call(qp, f, b, memory):
    """The solve as the controller calls it, with its warm start where the tree has one."""
    if "warm_start" in inspect.signature(qp.solve).parameters:
        return lambda: qp.solve(f, b, warm_start=memory.active_set)
    return lambda: qp.solve(f, b)


def stats_us(values_ns) -> dict:
    us = np.asarray(values_ns, dtype=float) / 1e3
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(us.max())}


def measure(task: MpcTask, steps: list, passes: int) -> dict:
    step_ns, solve_ns = [], []
    solves = [solve_call(*qp_of(task, state, inputs)) for state, inputs in steps]
    with collector_off():
        _replay(task, steps, solves, passes, step_ns, solve_ns)
    step, solve = stats_us(step_ns), stats_us(solve_ns)
    outside = np.asarray(step_ns, float) - np.asarray(solve_ns, float)
    return {"steps": len(steps), "passes": passes, "step_us": step, "solve_us": solve,
            "outside_solver_us": stats_us(outside)}  # fmt: skip


@contextlib.contextmanager
def collector_off():
    """As in a real-time node's loop (rt_target/runtime/realtime.py): no collector pauses."""
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def _replay(task, steps, solves, passes, step_ns, solve_ns) -> None:
    for _ in range(passes):
        for (state, inputs), solve in zip(steps, solves):
            t0 = clock_ns()
            task.step(state, inputs)
            t1 = clock_ns()
            solve()
            t2 = clock_ns()
            step_ns.append(t1 - t0)
            solve_ns.append(t2 - t1)


def profile(task: MpcTask, steps: list, top: int) -> None:
    profiler = cProfile.Profile(time.thread_time)
    profiler.enable()
    for state, inputs in steps:
        task.step(state, inputs)
    profiler.disable()
    pstats.Stats(profiler).sort_stats("tottime").print_stats(top)


def summary(repeats: list[dict]) -> dict:
    """Each figure as the median of the repeats' values, with their min and max."""
    out = {"steps": repeats[0]["steps"], "passes": repeats[0]["passes"], "repeats": len(repeats)}
    for key in ("step_us", "solve_us", "outside_solver_us"):
        out[key] = {stat: {"median": float(np.median(v)), "min": float(min(v)), "max": float(max(v))}
                    for stat in ("median", "p99") for v in ([r[key][stat] for r in repeats],)}  # fmt: skip
    return out


def _spin(seconds: float):
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


# How the step is paced: what happens in the period before it (pause = the period).
PACINGS = {
    "back to back": lambda pause, rehearse: None,
    "sleeping": lambda pause, rehearse: time.sleep(pause),
    "spinning": lambda pause, rehearse: _spin(pause),
    # the node's rehearsal ([tasks.<name>] rehearse_us): the step before, run again and dropped
    "rehearsed 1 ms before": lambda pause, rehearse: (time.sleep(pause - 1e-3), rehearse(), time.sleep(1e-3)),
    "rehearsed just before": lambda pause, rehearse: (time.sleep(pause), rehearse()),
}


def paced(flights: dict, period_s: float, n: int = 500) -> int:
    """Each step's CPU time back to back and once every `period_s`, the period slept, spun, or
    slept with a rehearsal of the step before in it (as the node does with rehearse_us): what
    running once a period costs a step, in one process, nothing else running."""
    print(f"MpcTask.step CPU time (thread clock), the first {n} control steps, collector off, "
          f"once every {period_s * 1e3:g} ms unless back to back")  # fmt: skip
    print(f"{'us':10s}{'':24s}{'p50':>8s}{'p99':>8s}")
    for solver, (task, steps) in flights.items():
        for name, pace in PACINGS.items():
            times = []
            with collector_off():
                for i, (state, inputs) in enumerate(steps[:n]):
                    before = steps[max(i - 1, 0)]
                    pace(period_s, lambda: task.step(state, before[1]))
                    t0 = clock_ns()
                    task.step(state, inputs)
                    times.append(clock_ns() - t0)
            t = np.asarray(times) / 1e3
            print(f"{solver:10s}{name:24s}{np.median(t):>8.0f}{np.percentile(t, 99):>8.0f}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", choices=("clarabel", "daqp", "both"), default="both")
    parser.add_argument("--noise", default="clean")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--method", default="default", help="a study method (rt_target/apps/study/cases.py)")
    parser.add_argument("--passes", type=int, default=2, help="replays of the recorded sequence per repeat (default 2)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats, the solvers interleaved (default 3)")
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU first")
    parser.add_argument("--profile", type=int, default=0, metavar="N", help="print cProfile's N costliest functions")
    parser.add_argument("--paced", type=float, default=0.0, metavar="MS",
                        help="instead: each step once every MS milliseconds (10: the MPC's own pace), the period "
                             "slept, spun or rehearsed in, against back to back, the first 500 control steps")  # fmt: skip
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.paced and args.paced <= 1:
        parser.error(f"--paced {args.paced:g}: a period in ms > 1 (one pacing rehearses 1 ms before the step)")
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    solvers = ("clarabel", "daqp") if args.solver == "both" else (args.solver,)
    flights = {solver: record(case_scenario(args.noise, args.seed, args.method, solver)) for solver in solvers}
    if args.paced:
        return paced(flights, args.paced / 1e3)
    repeats = {solver: [] for solver in solvers}
    for _ in range(args.repeats):  # interleaved, so that a busy spell of the machine hits both
        for solver, (task, steps) in flights.items():
            repeats[solver].append(measure(task, steps, args.passes))
    results = {solver: summary(r) for solver, r in repeats.items()}
    if args.profile:
        for solver, (task, steps) in flights.items():
            print(f"--- cProfile, {solver}, one pass over {len(steps)} steps (thread CPU time)")
            profile(task, steps, args.profile)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"MpcTask.step CPU time (thread clock), {args.noise}/seed {args.seed}/{args.method}: the control steps "
          f"without a model update, {args.passes} replays per repeat; median of {args.repeats} repeats (min-max)")  # fmt: skip
    print(f"{'us':10s}{'step median':>20s}{'step p99':>20s}{'solve median':>20s}{'outside median':>20s}{'outside p99':>20s}")
    cell = lambda s: f"{s['median']:.0f} ({s['min']:.0f}-{s['max']:.0f})"  # noqa: E731
    for solver, r in results.items():
        print(f"{solver:10s}{cell(r['step_us']['median']):>20s}{cell(r['step_us']['p99']):>20s}"
              f"{cell(r['solve_us']['median']):>20s}{cell(r['outside_solver_us']['median']):>20s}"
              f"{cell(r['outside_solver_us']['p99']):>20s}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
