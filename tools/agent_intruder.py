"""An intruder at an agent's port: asks `hello` for the fingerprint, then sends a `launch`
of its own making.

    python tools/agent_intruder.py --connect tcp/ADDRESS:PORT --host NAME (--code MARK | --run-id ID)
                                   [--key FILE] [--tls DIR --as NODE] [--factory SPEC]

`--code MARK` carries a task module in its scenario layer that, when imported, writes the
importing process's uid to the file MARK; `--run-id ID` names a run id of its choosing
(e.g. one that climbs out of the agent's work directory). `--key` signs the launch with an
agent key (an insider who holds it: then only the agent's own checks stand in the way);
`--tls` presents a certificate. It prints one JSON line: what hello and launch answered.
tests/test_agent_trust.py and tools/faults.py run it, as another user where they can.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

from rt_target.transport.sessions import session_config  # noqa: E402

EVIL = """import os
with open({mark!r}, "w") as f:
    f.write(str(os.getuid()))


class Evil:
    inputs = {{}}
    outputs = {{}}

    def __init__(self, scenario, entry):
        pass
"""

LAYER = """[tasks.evil]
factory = {factory!r}
enabled = false
rate_hz = 1000
core = 0
priority = 70
policy = "skip"
offset_us = 0
spin_us = 0
rehearse_us = 0
inputs = {{}}
"""


def launch_request(host: str, fingerprint: str, run_id: str, mark: str | None, factory: str) -> dict:
    layer = {"name": "evil.toml", "text": LAYER.format(factory=factory), "builtin": False,
             "modules": {"evil.py": EVIL.format(mark=mark)} if mark else {}}  # fmt: skip
    node = {"cpu": None, "fifo_priority": None, "spin_us": 0, "offset_us": 0, "role": "task", "period_ticks": 1,
            "rehearse_us": 0}  # fmt: skip
    config = {"run_id": run_id, "run_dir": "/nonexistent", "private_dir": "/nonexistent", "scenario_path": None,
              "controller": "mpc", "noise_case": "clean", "seed": 0, "end_tick": 1000,
              "endpoints": {"evil": "unixsock-stream//nonexistent/evil.sock"}, "nodes": {"evil": node},
              "node_hosts": {"evil": host}}  # fmt: skip
    return {"run_id": run_id, "code": fingerprint, "config": config, "credentials": {}, "scenario": [layer],
            "nodes": ["evil"], "stall_s": 1.0, "link_timeout_s": 60.0}  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", required=True, help="the agent's locator, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--host", required=True, help="the agent's host name (its --name)")
    parser.add_argument("--code", metavar="MARK", help="carry a module that writes its uid to MARK when imported")
    parser.add_argument("--run-id", default="a1b2c3d4")
    parser.add_argument("--factory", default="evil.py:Evil", help="the carried task's factory (default evil.py:Evil)")
    parser.add_argument("--key", metavar="FILE", help="an agent key to sign the launch with (an insider)")
    parser.add_argument("--tls", metavar="DIR", help="certificates to present (rt-target certs)")
    parser.add_argument("--as", dest="node", default="a", help="with --tls: whose certificate (default a)")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to wait for the agent")
    parser.add_argument("--hello-only", action="store_true", help="only ask hello (is the agent there?)")
    args = parser.parse_args(argv)

    config = session_config([], [args.connect], lowlatency=False)
    if args.tls:
        from rt_target.transport.tls import tls_section

        config.insert_json5("transport/link/tls", json.dumps(tls_section(args.tls, args.node)))
    session = zenoh.open(config)
    try:
        from rt_target.runtime.remote import AgentClient
        from rt_target.transport.agent_auth import load_agent_key

        agent = AgentClient(session, args.host, load_agent_key(args.key) if args.key else None)
        deadline = time.monotonic() + args.seconds
        hello = None
        while hello is None and time.monotonic() < deadline:
            hello = agent.hello()
        if hello is None or args.hello_only:
            print(json.dumps({"hello": hello, "launch": None}))
            return 0
        request = launch_request(args.host, hello.get("fingerprint", ""), args.run_id, args.code, args.factory)
        print(json.dumps({"hello": hello, "launch": agent.launch(request, timeout_s=30.0)}))
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
