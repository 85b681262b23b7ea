"""What TLS costs a message: the clock exchange's round trips over zenoh on loopback, in the
clear (tcp/) and on mutual TLS (tls/), interleaved, same machine, same moment.

    python tools/link_cost.py [--round-trips 400] [--repeats 3]

Prints the quickest and median round trip of each, and the difference per message (half a
round trip: one message each way).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rt_target.transport.sessions import _free_loopback_port  # noqa: E402
from rt_target.transport.tls import make_run_ca  # noqa: E402


def exchange(kind: str, pki: Path, round_trips: int) -> dict:
    locator = f"{kind}/127.0.0.1:{_free_loopback_port()}"
    tls = lambda node: ["--tls", str(pki), "--node", node] if kind == "tls" else []  # noqa: E731
    base = [sys.executable, "-m", "rt_target.transport.clock_sync"]
    server = subprocess.Popen(base + ["serve", "--listen", locator, *tls("master")], stdout=subprocess.PIPE, text=True)
    try:
        server.stdout.readline()
        out = subprocess.run(base + ["measure", "--connect", locator, "--round-trips", str(round_trips), *tls("other")],
                             capture_output=True, text=True, check=True, timeout=300)  # fmt: skip
        return json.loads(out.stdout)
    finally:
        server.terminate()
        server.wait(timeout=10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--round-trips", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="rt-link-cost-") as tmp:
        pki = make_run_ca(Path(tmp), {"master": ["127.0.0.1"], "other": ["127.0.0.1"]})
        rows = {"tcp": [], "tls": []}
        for _ in range(args.repeats):
            for kind in ("tcp", "tls"):
                rows[kind].append(exchange(kind, pki, args.round_trips))
    print(f"zenoh round trips on loopback, {args.repeats} x {args.round_trips} each, interleaved")
    median = {}
    for kind, runs in rows.items():
        med = sorted(r["median_delay_ns"] for r in runs)[len(runs) // 2] / 1e3
        best = min(r["best_delay_ns"] for r in runs) / 1e3
        median[kind] = med
        each = ", ".join(f"{r['median_delay_ns'] / 1e3:.0f}" for r in runs)
        print(f"  {kind}: median round trip {med:7.1f} us (runs: {each}), quickest {best:6.1f} us")
    print(f"  TLS costs {(median['tls'] - median['tcp']) / 2:+.1f} us a message (half the round trips' median difference)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
