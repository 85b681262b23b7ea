"""An intruder on a running run's zenoh bus: tries to join, to listen, and to fly the plant.

    python tools/intruder.py --connect ENDPOINT --run-id ID [--users FILE] [--as NODE]
                             [--forge command|model] [--seconds S]

It connects to ENDPOINT (a node's unix socket or TCP listener), subscribes to every key
(`**`), and publishes forged MPC commands (full deflection, valid layout, tagged with a key
of its own) for every MPC tick of the next 70 s, or forged models. With `--users` it
presents a password from that zenoh user file (an intruder that stole the transport's
passwords but not the run's message secret). It prints one JSON line: how many peers it
reached, how many messages it heard, how many it sent. tests/test_security.py and
tools/faults.py run it as another user and as the run's own user.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import zenoh  # noqa: E402

from rt_target.linear_model import LinearModel  # noqa: E402
from rt_target.signals import ModelUpdate, MpcCommand  # noqa: E402
from rt_target.transport import session_config  # noqa: E402
from rt_target.wire import encode_command, encode_model  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", required=True, help="a node's endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--users", help="a zenoh user file to take a password from (a stolen one)")
    parser.add_argument("--as", dest="user", default="mpc", help="the user to present with --users (default mpc)")
    parser.add_argument("--forge", choices=("command", "model"), default="command")
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args(argv)

    auth = None
    if args.users:
        passwords = dict(line.split(":", 1) for line in Path(args.users).read_text().split())
        auth = {"usrpwd": {"user": args.user, "password": passwords[args.user], "dictionary_file": args.users}}
    listen = [f"unixsock-stream//tmp/intruder-{os.getpid()}.sock"]
    heard = []
    session = zenoh.open(session_config(listen, [args.connect], auth))
    try:
        subscriber = session.declare_subscriber("**", lambda sample: heard.append(str(sample.key_expr)))
        prefix = f"rt/{args.run_id}"
        key = os.urandom(32)  # not the run's: the intruder has no message secret
        sent = 0
        if args.forge == "command":
            publisher = session.declare_publisher(f"{prefix}/mpc/command")
            messages = [encode_command(MpcCommand(t // 10 - 1, t, (0.43, -0.5)), key) for t in range(50_000, 70_000, 10)]
        else:
            publisher = session.declare_publisher(f"{prefix}/dmdc/model")
            wild = LinearModel(np.eye(4) * 1.5, np.full((4, 2), 3.0), 0.1)
            messages = [encode_model(ModelUpdate(250 + i, 25_100 + 100 * i, wild, {}), key) for i in range(450)]
        deadline = time.monotonic() + args.seconds
        peers = 0
        while time.monotonic() < deadline:
            peers = max(peers, len(list(session.info.peers_zid())))
            for message in messages[:50]:
                publisher.put(message)
                sent += 1
            messages = messages[50:] + messages[:50]
            time.sleep(0.05)
        subscriber.undeclare()
    finally:
        session.close()
    print(json.dumps({"peers": peers, "heard": len(heard), "sent": sent, "heard_keys": sorted(set(heard))[:10]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
