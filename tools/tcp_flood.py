"""A flood of junk TCP connections at a listener, from someone with no credentials.

    python tools/tcp_flood.py HOST:PORT [--seconds 3] [--mode hold|junk|churn] [--hold-s S]

For `--seconds` it opens connections as fast as the listener takes them: `hold` keeps each
open and silent (a handshake that never starts), `junk` sends 64 random bytes on each and
keeps it open (a handshake that never parses), `churn` sends junk and closes at once. The
held ones are closed `--hold-s` seconds after the flood ends (default: at once). It prints
one JSON line: connections made, refused or timed out. tests/test_agent_flood.py and
tools/faults.py aim it at an agent's port; it needs nothing of the run it floods.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import sys
import time

MODES = ("hold", "junk", "churn")


def flood(host: str, port: int, seconds: float, mode: str, hold_s: float = 0.0,
          connect_timeout_s: float = 0.5) -> dict:  # fmt: skip
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))  # the flooder's own descriptors are its cost
    held, made, refused, timed_out = [], 0, 0, 0
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.settimeout(connect_timeout_s)
        try:
            s.connect((host, port))
        except TimeoutError:
            timed_out += 1
            s.close()
            continue
        except OSError:
            refused += 1
            s.close()
            time.sleep(0.001)
            continue
        made += 1
        try:
            if mode in ("junk", "churn"):
                s.sendall(os.urandom(64))
        except OSError:
            pass
        if mode == "churn":
            s.close()
        else:
            held.append(s)
        if len(held) >= hard - 64:  # the flooder's own limit: let the oldest go
            held.pop(0).close()
    time.sleep(hold_s)
    for s in held:
        s.close()
    return {"connections": made, "refused": refused, "timed_out": timed_out, "mode": mode, "seconds": seconds}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("target", metavar="HOST:PORT")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--mode", choices=MODES, default="junk")
    parser.add_argument("--hold-s", type=float, default=0.0, help="keep the held connections this long after the flood")
    args = parser.parse_args(argv)
    host, _, port = args.target.rpartition(":")
    print(json.dumps(flood(host.strip("[]"), int(port), args.seconds, args.mode, args.hold_s)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
