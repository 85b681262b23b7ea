"""`rt-target bench [--quick] [--out FILE] [--json]`: the benchmark suite's subcommand.

`add_parser(subparsers)` adds it to rt-target's command line. The Markdown (BENCHMARKS.md
as committed) goes to --out FILE, or to stdout without --out; with --out the headline
table is printed instead; --json prints every figure as JSON.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path


class BenchProgress:
    """Sections as lines on stderr; the finer steps on one live line when stderr is a terminal."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self._tty = stream.isatty()
        self._started = time.monotonic()
        self._live = False

    def clear(self) -> None:
        if self._live:
            self.stream.write("\r" + " " * 79 + "\r")
            self._live = False

    def section(self, text: str) -> None:
        self.clear()
        self.stream.write(f"rt-target bench: [{time.monotonic() - self._started:5.0f} s] {text}\n")
        self.stream.flush()

    def __call__(self, text: str) -> None:
        if self._tty:
            self.stream.write("\r" + f"  {text}"[:79].ljust(79))
            self.stream.flush()
            self._live = True

    def done(self) -> None:
        self.clear()
        self.section("done")


def _check_out(path: str | None) -> Path | None:
    from rt_target.core.errors import UsageError

    if path is None:
        return None
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"--out {path}: is a directory; give a file name, e.g. {out / 'BENCHMARKS.md'}")
    if not out.parent.is_dir():
        raise UsageError(f"--out {path}: the directory {out.parent} does not exist")
    return out


# Sections other tools write into the same file, kept as they are when the bench rewrites
# the rest: tools/hosts_bench.py (runs across hosts, which need root and namespaces),
# tools/rate_headroom.py (minutes of real runs per rate) and tools/cluster_bench.py (studies
# on a local Dask cluster).
KEPT = (("<!-- across-hosts:", "<!-- /across-hosts -->"), ("<!-- rate-headroom:", "<!-- /rate-headroom -->"),
        ("<!-- cluster-scaling:", "<!-- /cluster-scaling -->"))


def _with_kept_sections(text: str, out: Path) -> str:
    from rt_target.apps.bench.sections import place

    old = out.read_text() if out.exists() else ""
    for begin, end in KEPT:
        if begin in old and end in old:
            start = old.index(begin)
            text = place(text, begin, end, old[start : old.index(end, start) + len(end)])
    return text


def cmd_bench(args) -> int:
    from rt_target.apps.bench import BenchError, report
    from rt_target.apps.bench.suite import run_suite

    out = _check_out(args.out)
    keep = _check_keep(args.keep_runs)
    progress = BenchProgress(sys.stderr)
    try:
        results = run_suite(quick=args.quick, progress=progress, keep_runs=keep)
    except BenchError as exc:
        progress.clear()
        print(f"rt-target bench: error: {exc}", file=sys.stderr)
        return 1
    progress.done()
    text = report.markdown(results)
    if out is not None:
        out.write_text(_with_kept_sections(text, out))
    if args.json:
        print(json.dumps(results, indent=2))
    elif out is not None:
        print(report.table(results))
        print(f"\nMarkdown written to {out}")
    else:
        print(text, end="")
    return 0


def _check_keep(path: str | None) -> Path | None:
    from rt_target.core.errors import UsageError

    if path is None:
        return None
    keep = Path(path)
    if keep.exists() and not keep.is_dir():
        raise UsageError(f"--keep-runs {path}: exists and is not a directory")
    return keep


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmarks: what the target costs on this machine and how it grows")
    p.add_argument("--quick", action="store_true",
                   help="every figure with fewer steps and repeats and a 6 s real run (about a minute: 50 s measured on "
                        "a 2-core machine with other work on it; its report gives its own wall time)")
    p.add_argument("--out", metavar="FILE", help="write the Markdown (BENCHMARKS.md as committed) to FILE; "
                                                 "without it the Markdown is printed")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print every figure as JSON")
    p.add_argument("--keep-runs", metavar="DIR", help="keep the real-time runs' directories under DIR")
    p.set_defaults(func=cmd_bench)
