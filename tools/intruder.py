"""An intruder on a running run's zenoh bus: tries to join, to listen, and to fly the plant.

    python tools/intruder.py --connect ENDPOINT --run-id ID [--users FILE] [--as NODE]
                             [--secret DIR --sign-as NODE] [--forge KIND] [--seconds S]

It connects to ENDPOINT (a node's unix socket or TCP listener), subscribes to every key
(`**`), and publishes forged messages (commands for every MPC tick of a 70 s run): KIND
"command" (full deflection), "nan-command", "model" (a wild one), "malformed-model" (a
payload of `[]`) or "malformed-event" (`[1, 2]`). They are tagged with a key of its own,
unless `--secret` (the run's private directory) and `--sign-as` make it an insider, a
buggy task with the run's secret. With `--users` it presents a password from that zenoh
user file (an intruder that stole the transport's passwords). It prints one JSON line:
how many peers it reached, how many messages it heard, how many it sent.
tests/test_security.py and tools/faults.py run it as another user and as the run's own.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import zenoh  # noqa: E402

from rt_target.transport.credentials import Credentials  # noqa: E402
from rt_target.core.linear_model import LinearModel  # noqa: E402
from rt_target.core.signals import ModelUpdate, MpcCommand  # noqa: E402
from rt_target.transport.sessions import session_config  # noqa: E402
from rt_target.transport.wire import HEADER, KIND_EVENT, KIND_MODEL, SCHEMA_VERSION, encode_command, encode_model, tag  # noqa: E402

FORGERIES = ("command", "nan-command", "model", "malformed-model", "malformed-event")
COMMAND_TICKS = range(10, 70_010, 10)  # every MPC effective tick of a run up to 70 s


def forged_messages(kind: str, prefix: str, key: bytes) -> tuple[str, list[bytes]]:
    """(key expression, messages) of one kind of forgery."""
    if kind in ("command", "nan-command"):
        value = (0.43, -0.5) if kind == "command" else (float("nan"), float("nan"))
        return f"{prefix}/mpc/command", [encode_command(MpcCommand(t // 10 - 1, t, value), key)
                                         for t in COMMAND_TICKS]  # fmt: skip
    if kind == "model":
        wild = LinearModel(np.eye(4) * 1.5, np.full((4, 2), 3.0), 0.1)
        return f"{prefix}/dmdc/model", [encode_model(ModelUpdate(250 + i, 25_100 + 100 * i, wild, {}), key)
                                        for i in range(450)]  # fmt: skip

    def sealed(message_kind: int, tick: int, payload: bytes) -> bytes:
        data = HEADER.pack(SCHEMA_VERSION, message_kind, tick, 0) + payload
        return data + tag(data, key)

    if kind == "malformed-model":
        return f"{prefix}/dmdc/model", [sealed(KIND_MODEL, 25_100, struct.pack("<qq", 250, 25_100) + b"[]")] * 50
    return f"{prefix}/mpc/event", [sealed(KIND_EVENT, 100, b"[1, 2]")] * 50


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", required=True, help="a node's endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--users", help="a zenoh user file to take a password from (a stolen one)")
    parser.add_argument("--as", dest="user", default="recorder", help="the user to present with --users (default recorder)")
    parser.add_argument("--forge", choices=FORGERIES, default="command")
    parser.add_argument("--secret", metavar="DIR", help="the run's private directory: sign with its secret (an insider)")
    parser.add_argument("--sign-as", default="mpc", help="with --secret: whose key signs (default mpc)")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--aim", metavar="START_JSON", help="the run's start.json: send each forged command a "
                        "millisecond or two before its tick, after the MPC's own (commands only)")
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
        # Not the run's key, unless an insider: the intruder has no message secret.
        key = Credentials.load(args.secret).key(args.sign_as) if args.secret else os.urandom(32)
        sent = 0
        key_expr, messages = forged_messages(args.forge, prefix, key)
        publisher = session.declare_publisher(key_expr)
        deadline = time.monotonic() + args.seconds
        peers = 0
        t0_ns = json.loads(Path(args.aim).read_text())["t0_ns"] if args.aim else None
        by_tick = dict(zip(COMMAND_TICKS, messages)) if args.forge.endswith("command") else {}
        while time.monotonic() < deadline:
            peers = max(peers, len(list(session.info.peers_zid())))
            if t0_ns is not None and by_tick:  # the next effective tick, just before the plant takes it
                tick = (time.monotonic_ns() - t0_ns) // 1_000_000
                due = -(-(tick + 1) // 10) * 10
                if due in by_tick and due - tick <= 3:
                    publisher.put(by_tick[due])
                    sent += 1
                time.sleep(0.0005)
                continue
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
