"""What TLS costs a message: the clock exchange's round trips over zenoh on loopback, in the
clear (tcp/) and on mutual TLS (tls/), interleaved, same machine, same moment.

    python tools/link_cost.py [--round-trips 400] [--repeats 3]

Prints the quickest and median round trip of each, and the difference per message (half a
round trip: one message each way).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rt_target.transport.sessions import _free_loopback_port  # noqa: E402
from rt_target.transport.tls import make_run_ca  # noqa: E402


def exchange(kind: str, pki: Path, round_trips: int, between=None, names=("master", "other")) -> dict:
    """One exchange: on loopback, or `between` two hosts of tools/netns_hosts.py (serving on
    the first, whose certificate is names[0]; measuring from the second, names[1])."""
    serve_host, measure_host = between or (None, None)
    address = serve_host.address if serve_host else "127.0.0.1"
    port = 7490 if serve_host else _free_loopback_port()
    locator = f"{kind}/{address}:{port}"
    tls = lambda node: ["--tls", str(pki), "--node", node] if kind == "tls" else ["--insecure"]  # noqa: E731
    base = [sys.executable, "-m", "rt_target.transport.clock_sync"]
    on = (lambda host, argv: host.command(argv) if host else argv)  # noqa: E731
    server = subprocess.Popen(on(serve_host, base + ["serve", "--listen", locator, *tls(names[0])]),
                              stdout=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    try:
        server.stdout.readline()
        out = subprocess.run(on(measure_host, base + ["measure", "--connect", locator, "--round-trips", str(round_trips),
                                                      *tls(names[1])]),
                             capture_output=True, text=True, check=True, timeout=300)  # fmt: skip
        return json.loads(out.stdout)
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)


def compare(pki: Path, round_trips: int, repeats: int, between=None, names=("master", "other")) -> dict:
    """Clear and TLS exchanges interleaved: each kind's median and quickest round trip (us)
    and what TLS costs a message (half the difference of the medians)."""
    rows = {"tcp": [], "tls": []}
    for _ in range(repeats):
        for kind in ("tcp", "tls"):
            rows[kind].append(exchange(kind, pki, round_trips, between, names))
    out = {}
    for kind, runs in rows.items():
        out[kind] = {"median_us": sorted(r["median_delay_ns"] for r in runs)[len(runs) // 2] / 1e3,
                     "best_us": min(r["best_delay_ns"] for r in runs) / 1e3,
                     "runs_median_us": [r["median_delay_ns"] / 1e3 for r in runs]}  # fmt: skip
    out["tls_cost_us"] = (out["tls"]["median_us"] - out["tcp"]["median_us"]) / 2
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--round-trips", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="rt-link-cost-") as tmp:
        pki = make_run_ca(Path(tmp), {"master": ["127.0.0.1"], "other": ["127.0.0.1"]})
        result = compare(pki, args.round_trips, args.repeats)
    print(f"zenoh round trips on loopback, {args.repeats} x {args.round_trips} each, interleaved")
    for kind in ("tcp", "tls"):
        r = result[kind]
        each = ", ".join(f"{v:.0f}" for v in r["runs_median_us"])
        print(f"  {kind}: median round trip {r['median_us']:7.1f} us (runs: {each}), quickest {r['best_us']:6.1f} us")
    print(f"  TLS costs {result['tls_cost_us']:+.1f} us a message (half the round trips' median difference)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
