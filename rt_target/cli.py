"""`rt-target`: the command line of the real-time target."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rt_target import report
from rt_target.scenario import NOISE_CASES, ScenarioError, load_scenario


class UsageError(Exception):
    """A user's mistake: printed as one line, exit status 2, no traceback."""


def _scenario_from_args(args):
    scenario = load_scenario(getattr(args, "scenario", None))
    noise = scenario.noise
    changes = {}
    if getattr(args, "noise", None):
        noise = type(noise)(args.noise, noise.seed, noise.sigma)
    if getattr(args, "seed", None) is not None:
        noise = type(noise)(noise.case, args.seed, noise.sigma)
    if noise is not scenario.noise:
        changes["noise"] = noise
    if getattr(args, "controller", None):
        changes["controller"] = args.controller
    return scenario.with_overrides(**changes) if changes else scenario


def cmd_model(args) -> int:
    from plant_node.linearize import trim_linearization

    model = trim_linearization()
    data = report.model_json(model)
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(report.model_table(model))
    return 0


def cmd_sim(args) -> int:
    from rt_target.lockstep import simulate

    scenario = _scenario_from_args(args)
    show_progress = not args.json or sys.stderr.isatty()
    progress = report.Progress("sim", sys.stderr) if show_progress else None
    result = simulate(scenario, progress=progress)
    if progress:
        progress.done()
    data = report.sim_json(result)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        result.trace.save_csv(out / "timeseries.csv")
        (out / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
        data["files"] = {"timeseries": str(out / "timeseries.csv"), "summary": str(out / "summary.json")}
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(report.sim_table(data))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rt-target",
        description="Open real-time target for data-driven flight control (DMDc + MPC).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("model", help="the continuous linearisation at trim (eq 4.30)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_model)

    p = sub.add_parser("sim", help="run a scenario in lockstep, in simulated time")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (default: the built-in one)")
    p.add_argument("--controller", choices=("mpc", "classic"), help="override the scenario's controller")
    p.add_argument("--noise", choices=NOISE_CASES, help="override the scenario's noise case")
    p.add_argument("--seed", type=int, help="override the noise seed")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--out", metavar="DIR", help="also write DIR/timeseries.csv and DIR/summary.json")
    p.set_defaults(func=cmd_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (ScenarioError, UsageError) as exc:
        print(f"rt-target {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rt-target {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
