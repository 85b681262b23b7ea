"""The `tet`, `replay` and `layout` subcommands of `rt-target` (wired in by rt_target.cli)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rt_target.core.errors import UsageError
from rt_target.recording.reader import RecordingError


def cmd_tet(args) -> int:
    from rt_target.recording import tet

    from rt_target.recording.attribution import miss_attribution

    try:
        loaded, timing, report = tet.analyse(args.recording)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    attribution, _ = miss_attribution(loaded, timing, "tet")
    out = Path(args.out) if args.out else Path(args.recording).resolve().parent
    files = {}
    try:
        files["png"] = str(tet.save_png(report, timing, out / "tet.png", attribution))
        if args.rrd:
            files["rrd"] = str(tet.save_rrd(report, timing, out / "tet.rrd"))
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    report["files"] = files
    for note in report["notes"]:
        print(f"rt-target tet: warning: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(tet.table(report))
        print("\n  files: " + ", ".join(files.values()))
    return 0


def cmd_profile(args) -> int:
    from rt_target.recording import profile

    try:
        made = profile.build(args.recording, args.sched)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else Path(args.recording).resolve().parent / "trace.json"
    try:
        profile.write(made, out)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    for note in made.notes:
        print(f"rt-target profile: warning: {note}", file=sys.stderr)
    print("\n".join(profile.report_lines(made, out)))
    return 0


def _speed(text: str) -> float:
    import argparse

    if text.strip().lower() in ("max", "0"):
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a factor > 0 (2 = twice as fast), or 0 / max") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: a factor > 0 (2 = twice as fast), or 0 / max")
    return value


def cmd_replay(args) -> int:
    from rt_target.recording import replay

    try:
        return replay.run_replay(args)
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    except replay.ReplayUsageError as exc:
        raise UsageError(str(exc)) from None


def cmd_layout(args) -> int:
    from rt_target.config.scenario import load_scenario
    from rt_target.recording.foxglove_layout import layout

    text = json.dumps(json.loads(layout(load_scenario(args.scenario))), indent=2) + "\n"
    if args.out in (None, "-"):
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    try:
        out.write_text(text)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    print(f"rt-target layout: wrote {out} (Foxglove: Layouts > Import from file)")
    return 0


def add_parsers(subparsers) -> None:
    p = subparsers.add_parser("tet", help="per-task TET and release-latency figures and histograms of a recording")
    p.add_argument("recording", metavar="RUN.mcap", help="a run's recording (whole or truncated)")
    p.add_argument("--out", metavar="DIR", help="where to write tet.png (and tet.rrd); default: beside RUN.mcap")
    p.add_argument("--rrd", action="store_true", help="also write a Rerun recording, DIR/tet.rrd")
    p.add_argument("--json", action="store_true", help="print the figures as JSON instead of a table")
    p.set_defaults(func=cmd_tet)

    p = subparsers.add_parser("profile", help="a recording's execution profile as a Chrome trace (Perfetto, "
                                              "chrome://tracing): a track per CPU and per task, every step a span")  # fmt: skip
    p.add_argument("recording", metavar="RUN.mcap", help="a run's recording (whole or truncated)")
    p.add_argument("--out", metavar="FILE.json", help="where to write the trace (default: trace.json beside RUN.mcap)")
    p.add_argument("--sched", metavar="FILE.npz",
                   help="the run's scheduler events (default: sched_trace.npz beside RUN.mcap, written by "
                        "`rt-target run --trace`), for each step's preemptions and who took the CPU")
    p.set_defaults(func=cmd_profile)

    p = subparsers.add_parser("replay", help="play a recording back into Rerun, or re-run a node against it")
    p.add_argument("recording", metavar="RUN.mcap", help="a run's recording (whole or truncated)")
    p.add_argument("--speed", type=_speed, default=None, metavar="X",
                   help="X times the original pace (default 1: the recorded log times); 0 or max: as fast as possible")
    p.add_argument("--save", metavar="FILE.rrd", help="write the replay to a Rerun recording file")
    p.add_argument("--live", nargs="?", const="auto", choices=("auto", "spawn", "serve"),
                   help="play into a viewer: spawn a native one, or serve a web viewer on loopback "
                        "(auto: spawn when a display is available; the default when neither --save nor "
                        "--rerun-node is given)")
    p.add_argument("--rerun-node", metavar="NODE",
                   help="re-run NODE, a task of the recording other than the clock task (a controller, an "
                        "identifier), as a real process against the recorded inputs and compare its outputs with the "
                        "recorded ones, bit for bit (runs at the original pace)")
    p.add_argument("--no-realtime", action="store_true",
                   help="with --rerun-node: do not give the node the recorded run's CPU and SCHED_FIFO priority")
    p.add_argument("--out", metavar="DIR",
                   help="with --rerun-node: where the re-run writes its files (default: <RUN dir>/replay-<NODE>)")
    p.add_argument("--json", action="store_true", help="with --rerun-node: print the comparison as JSON")
    p.set_defaults(func=cmd_replay)

    p = subparsers.add_parser("layout", help="a Foxglove layout with the Rerun view's panels, for a scenario's "
                                             "recordings")  # fmt: skip
    p.add_argument("--scenario", metavar="FILE", action="append",
                   help="scenario TOML or a built-in name (default: the built-in one); repeat it to lay several "
                        "over the default in order")  # fmt: skip
    p.add_argument("--out", metavar="FILE.json", help="where to write it (default: standard output)")
    p.set_defaults(func=cmd_layout)
