"""`rt-target study`: the thesis's chapter 5 from our own runs, beside its figures.

Wired into `rt_target.cli` by `add_parser(subparsers)`. User mistakes raise
`rt_target.cli.UsageError` (one line, exit status 2), like every other command.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shlex
import sys
import time
from pathlib import Path

from rt_target.apps.study.cases import METHOD_KEYS, NOISES
from rt_target.apps.study.sampling import DEFAULT_FLIGHT_SEEDS, DEFAULT_INTERVALS_S, SAMPLING_METHODS


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "study",
        help="the thesis study (chapter 5): every noise case, both controllers, each DMDc method; a report beside the thesis",
    )
    p.add_argument("--out", metavar="DIR", help="where to write study.md, study.json and the figures "
                   "(default: runs/study-<time>)")  # fmt: skip
    p.add_argument("--seeds", type=int, default=20, metavar="N", help="noise seeds per noisy case (default 20)")
    p.add_argument("--first-seed", type=int, default=1, metavar="S", help="the seeds are S .. S+N-1 (default 1)")
    p.add_argument("--margin-seeds", type=int, default=2, metavar="M",
                   help="seeds of each noisy case whose margins are searched (default 2; clean: always its one run)")
    p.add_argument("--no-margins", action="store_true", help="skip the robustness margins (the slow part)")
    p.add_argument("--noise", nargs="+", choices=NOISES, metavar="CASE", help="noise cases (default: all three)")
    p.add_argument("--methods", nargs="+", metavar="M",
                   help=f"identification methods for the MPC (default: all: {', '.join(METHOD_KEYS)})")
    p.add_argument("--sampling", action="store_true",
                   help="also the DMDc's sampling interval (Appendix A, Figure A.1): each identification method's "
                        "eigenvalue errors at each interval, and the MPC flying each interval's model")
    p.add_argument("--sampling-intervals", type=float, nargs="+", metavar="S",
                   help="the intervals [s] (implies --sampling; default: "
                        f"{' '.join(f'{s:g}' for s in DEFAULT_INTERVALS_S)})")
    p.add_argument("--sampling-flights", type=int, metavar="N",
                   help=f"the first N seeds of each noisy case fly the MPC at every interval (clean: its one run; "
                        f"0: identification only; implies --sampling; default {DEFAULT_FLIGHT_SEEDS})")
    p.add_argument("--scenario", metavar="FILE", action="append",
                   help="scenario TOML or a built-in name (aileron_damage, airspeed_change: the aircraft changes in "
                        "flight) laid over the default; repeat it to lay several on in order (default: the built-in one)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="W",
                   help=f"worker processes (default: the {os.cpu_count()} cores)")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="run the work units on the Dask scheduler at ADDRESS (tcp://HOST:PORT) instead of a local "
                        "process pool; every worker needs this rt-target installed (pip install 'rt-target[cluster]')")
    p.set_defaults(func=cmd_study, parser=p)


def command_line(parser, args) -> str:
    """`rt-target study` with every option of `args` that is not its default, in the
    parser's order: the command that makes the same study again."""
    words = ["rt-target", "study"]
    for action in parser._actions:
        if not action.option_strings or action.dest in ("help", "func", "parser"):
            continue
        value = getattr(args, action.dest, action.default)
        if value == action.default or value is None:
            continue
        option = action.option_strings[-1]
        values = [f"{v:g}" if isinstance(v, float) else str(v) for v in (value if isinstance(value, list) else [value])]
        if isinstance(action, argparse._StoreTrueAction):
            words.append(option)
        elif isinstance(action, argparse._AppendAction):  # --scenario A --scenario B
            words += [w for v in values for w in (option, v)]
        else:
            words += [option, *values]
    return shlex.join(words)


def plan_from_args(args):
    from rt_target.core.errors import UsageError
    from rt_target.config.scenario import load_scenario
    from rt_target.apps.study.runner import StudyPlan

    for name, value, low in (("--seeds", args.seeds, 1), ("--first-seed", args.first_seed, 0),
                             ("--margin-seeds", args.margin_seeds, 0), ("--workers", args.workers, 1)):  # fmt: skip
        if value < low:
            raise UsageError(f"{name} {value}: must be an integer >= {low}")
    methods = tuple(args.methods or METHOD_KEYS)
    unknown = [m for m in methods if m not in METHOD_KEYS]
    if unknown:
        raise UsageError(f"--methods {unknown[0]}: not a method; valid: {', '.join(METHOD_KEYS)}")
    scenario = load_scenario(args.scenario)  # a bad scenario fails here, in one line, before any worker starts
    clock_cls = scenario.graph.task_class(scenario.graph.clock.name)
    if not getattr(clock_cls, "resumable", True):  # the study flies each case on from a shared checkpoint
        raise UsageError(f"--scenario: its clock task {clock_cls.__name__} cannot resume from a checkpoint, which the "
                         "study's cases fly on from; fly its cases one by one with rt-target sim")  # fmt: skip
    seeds = tuple(range(args.first_seed, args.first_seed + args.seeds))
    noises = tuple(n for n in NOISES if n in (args.noise or NOISES))
    margin_seeds = 0 if args.no_margins else args.margin_seeds
    kwargs = {"margin_cases": ()} if args.no_margins else {}
    sampling = sampling_from_args(args, scenario, methods)
    command = command_line(args.parser, args) if getattr(args, "parser", None) else None
    return StudyPlan(args.scenario, seeds, noises, methods, margin_seeds, workers=args.workers, sampling=sampling,
                     command=command, **kwargs)  # fmt: skip


def sampling_from_args(args, scenario, methods):
    """The sampling section's plan, or None when it is not asked for (`--sampling` or one of its options)."""
    from rt_target.core.errors import UsageError
    from rt_target.apps.study.sampling import SamplingPlan, interval_problem

    intervals, flights = getattr(args, "sampling_intervals", None), getattr(args, "sampling_flights", None)
    if not (getattr(args, "sampling", False) or intervals is not None or flights is not None):
        return None
    if not any(m in methods for m in SAMPLING_METHODS):
        raise UsageError(f"--sampling: compares the DMDc methods {', '.join(SAMPLING_METHODS)}; --methods has none of them")
    if flights is not None and flights < 0:
        raise UsageError(f"--sampling-flights {flights}: must be an integer >= 0")
    for interval_s in intervals or ():
        problem = interval_problem(scenario, interval_s)
        if problem:
            raise UsageError(f"--sampling-intervals {interval_s:g}: {problem}")
    chosen = tuple(sorted(set(intervals))) if intervals else DEFAULT_INTERVALS_S
    return SamplingPlan(chosen, DEFAULT_FLIGHT_SEEDS if flights is None else flights)


def cmd_study(args) -> int:
    from rt_target.core.errors import UsageError
    from rt_target.apps.study.report import write_study
    from rt_target.apps.study.runner import run_plan, study_cases

    out = Path(args.out or f"runs/study-{time.strftime('%Y%m%d-%H%M%S')}")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    plan = plan_from_args(args)
    units = len(plan.units())
    with contextlib.ExitStack() as stack:
        executor, where = None, f"{plan.workers} worker processes"
        if args.cluster:
            from rt_target.apps.study.cluster import cluster_executor

            executor, threads = stack.enter_context(cluster_executor(args.cluster))
            plan = dataclasses.replace(plan, workers=threads)
            where = f"the Dask cluster at {args.cluster} ({threads} worker threads)"
        sampling = ""
        if plan.sampling:
            sampling = (f"; sampling intervals {' '.join(f'{s:g}' for s in plan.sampling.intervals_s)} s, the MPC "
                        f"flown on {plan.sampling.flight_seeds or 'no'} seed(s)")  # fmt: skip
        print(f"rt-target study: {units} units ({len(plan.seeds)} seeds x {len(plan.noises)} noise cases, "
              f"{len(plan.methods)} MPC methods and the classic law; margins on {plan.margin_seeds or 'no'} noisy "
              f"seed(s){sampling}) on {where}", file=sys.stderr)  # fmt: skip
        raw = run_plan(plan, executor=executor)
    cases = study_cases(raw)
    files = write_study(out, plan, raw, cases)
    print(f"study written in {raw['wall_s'] / 60:.1f} min: {files['markdown']}, {files['json']}, "
          f"{len(files['figures'])} figures")  # fmt: skip
    return 0
