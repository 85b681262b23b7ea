"""Zenoh sessions of a run: local-only by default, and private to the run.

Defaults that keep a run to itself:
- each node listens on a unix-domain socket in the run's private directory
  (`unixsock-stream/...`, the directory 0700), or, with `kind="tcp"`, on 127.0.0.1 only;
  it never listens on all interfaces, which is zenoh's own default;
- every session authenticates with the run's own user and password
  (rt_target.transport.credentials): a process without them cannot connect on either transport;
- multicast scouting and gossip are off, so a session finds nothing and nobody finds it:
  node i connects only to the endpoints the launcher hands it (those of nodes < i);
- every key expression sits under `rt/<run_id>/<owner>/`, the owner being the node that
  publishes on it, whose key tags every message there (rt_target.transport.wire).
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field

import zenoh

@dataclass(frozen=True)
class Endpoints:
    """The locators of a run's nodes, in the run's node order; node i connects to the nodes
    before it: on its own host by `listen` (a unix socket), on another host by `dial`.

    A run on several hosts (rt_target.config.hosts): a node that a later node of another
    host connects to also listens on `public` (TLS, or TCP when the scenario is insecure),
    on its host's address and the next of its host's ports; `dial` is what the others
    connect to (the same, or the host's relay)."""

    listen: dict[str, str]
    public: dict[str, str] = field(default_factory=dict)
    dial: dict[str, str] = field(default_factory=dict)
    host: dict[str, str] = field(default_factory=dict)

    def listen_for(self, node: str) -> list[str]:
        return [self.listen[node]] + ([self.public[node]] if node in self.public else [])

    def connect_for(self, node: str) -> list[str]:
        order = list(self.listen)
        here = self.host.get(node, "")
        return [self.listen[n] if self.host.get(n, "") == here else self.dial[n] for n in order[: order.index(node)]]

    @classmethod
    def plan(cls, run_dir: str, nodes, kind: str = "unix", placement: dict | None = None, hosts=None) -> "Endpoints":
        nodes = list(nodes)
        if kind == "unix":
            listen = {n: f"unixsock-stream/{run_dir}/{n}.sock" for n in nodes}
        elif kind == "tcp":
            listen = {n: f"tcp/127.0.0.1:{_free_loopback_port()}" for n in nodes}
        else:
            raise ValueError(f"transport kind {kind!r}: must be 'unix' or 'tcp'")
        if not placement:
            return cls(listen)
        scheme = "tcp" if hosts.insecure else "tls"
        public, dial, used = {}, {}, {}
        for i, n in enumerate(nodes):
            here = placement[n]
            if any(placement[later] != here for later in nodes[i + 1 :]):
                entry = hosts[here]
                port = entry.ports + used.get(here, 0)
                used[here] = used.get(here, 0) + 1
                public[n] = f"{scheme}/{entry.address}:{port}"
                dial[n] = f"{scheme}/{entry.dial(port)}"
        return cls(listen, public, dial, dict(placement))


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session_config(listen: list[str], connect: list[str], auth: dict | None = None,
                   lowlatency: bool = True) -> zenoh.Config:  # fmt: skip
    """`auth`: zenoh's transport.auth section (rt_target.transport.credentials), None for none (tests only).
    `lowlatency` False for a link that carries files (an agent's): zenoh's low-latency
    transport does not fragment, so no message may outgrow one batch (64 kB)."""
    config = {
        "mode": "peer",
        "listen": {"endpoints": listen},
        "connect": {
            "endpoints": connect,
            "timeout_ms": -1,  # keep retrying: a peer may start listening after we do
            "exit_on_failure": False,
            "retry": {"period_init_ms": 20, "period_max_ms": 200, "period_increase_factor": 2},
        },
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # Low-latency transport needs QoS off (zenoh's DEFAULT_CONFIG.json5: the two are
        # incompatible). Shared memory is off: it would set itself up (segments, watchdog
        # threads) inside the loop on the first message of a few kB, a 40 ms step we
        # measured, and our messages are small.
        "transport": {
            "unicast": {"lowlatency": lowlatency, "qos": {"enabled": not lowlatency}},
            "shared_memory": {"enabled": False},
        },
    }
    if auth is not None:
        config["transport"]["auth"] = auth
    return zenoh.Config.from_json5(json.dumps(config))


def open_session(node: str, endpoints: Endpoints, credentials, tls: dict | None = None) -> zenoh.Session:
    """The session of `node`, authenticated as it with the run's credentials; `tls`: zenoh's
    transport.link.tls section for links to other hosts (rt_target.transport.tls)."""
    auth = credentials.zenoh_auth(node)
    # A link to another host can stall (a cut cable). Zenoh's low-latency transport writes
    # from the caller's thread, so a put blocks once the socket's buffer is full, and the
    # loop with it (the plant's I/O process did, 1 s into a cut). The default transport
    # queues, and drops what does not fit. Every session of a run must agree on it.
    config = session_config(endpoints.listen_for(node), endpoints.connect_for(node), auth,
                            lowlatency=not endpoints.public)  # fmt: skip
    if tls is not None:
        config.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(config)


class Topics:
    """Key expressions of one run: rt/<run_id>/<the task that owns it>/<what>. A task's
    output signal is under its name (the clock task's samples and frames too, which its
    I/O process puts there for it)."""

    def __init__(self, run_id: str):
        self.prefix = f"rt/{run_id}"

    def output(self, task: str, signal: str) -> str:
        return f"{self.prefix}/{task}/{signal}"

    def owner(self, key_expr) -> str | None:
        """The node that owns (alone publishes on) a key expression of this run."""
        parts = str(key_expr)[len(self.prefix) + 1 :].split("/", 1)
        return parts[0] if str(key_expr).startswith(self.prefix + "/") and len(parts) == 2 else None

    def record(self, node: str) -> str:
        return f"{self.prefix}/{node}/record"

    def event(self, node: str) -> str:
        return f"{self.prefix}/{node}/event"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"
