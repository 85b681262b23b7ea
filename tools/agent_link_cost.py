"""What an agent's guard costs its link: the clock exchange's round trips over loopback TLS,
straight into a zenoh TLS listener and through an agent (its guard, rt_target/transport/
guard.py, in front of its session), interleaved, same machine, same moment.

    python tools/agent_link_cost.py [--round-trips 300] [--repeats 3]

Prints the median and quickest round trip of each, and the difference (docs/hosts.md).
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


def exchange(through_agent: bool, pki: Path, round_trips: int, work: Path) -> dict:
    port = _free_loopback_port()
    if through_agent:
        argv = [sys.executable, "-m", "rt_target.cli", "agent", "--name", "b", "--listen", f"127.0.0.1:{port}",
                "--tls", str(pki), "--work", str(work)]  # fmt: skip
        key = "rt-agent/b/clock"
    else:
        argv = [sys.executable, "-m", "rt_target.transport.clock_sync", "serve", "--listen", f"tls/127.0.0.1:{port}",
                "--tls", str(pki), "--node", "b", "--key", "rt/clock"]  # fmt: skip
        key = "rt/clock"
    server = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT,
                              start_new_session=True)  # fmt: skip
    try:
        server.stdout.readline()
        out = subprocess.run([sys.executable, "-m", "rt_target.transport.clock_sync", "measure", "--connect",
                              f"tls/127.0.0.1:{port}", "--key", key, "--round-trips", str(round_trips), "--tls", str(pki),
                              "--node", "a"], capture_output=True, text=True, check=True, timeout=300, cwd=ROOT)  # fmt: skip
        return json.loads(out.stdout)
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=20)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--round-trips", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rt-agent-link-") as tmp:
        pki = make_run_ca(Path(tmp) / "tls", {"a": ["127.0.0.1"], "b": ["127.0.0.1"]})
        rows = {"zenoh": [], "guard": []}
        for _ in range(args.repeats):
            for kind in rows:
                rows[kind].append(exchange(kind == "guard", pki, args.round_trips, Path(tmp) / "work"))
    out = {}
    for kind, runs in rows.items():
        out[kind] = {"median_us": sorted(r["median_delay_ns"] for r in runs)[len(runs) // 2] / 1e3,
                     "quickest_us": min(r["best_delay_ns"] for r in runs) / 1e3}  # fmt: skip
    out["guard_adds_us_a_round_trip"] = round(out["guard"]["median_us"] - out["zenoh"]["median_us"], 1)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
