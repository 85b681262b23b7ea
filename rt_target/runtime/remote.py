"""The launcher's side of the hosts: one zenoh link to every agent, each host's clock
against ours, and the nodes an agent runs, looking to the launcher like its own.

A `RemoteProcess` answers `poll`, `send_signal`, `kill` and `wait` as a subprocess does,
from the agent's status (ten a second). An agent silent for the scenario's
`hosts.link_timeout_s` is lost, and every node it ran counts as dead: the launcher fails
the run naming the host, as it does for a node of its own that died; a shorter silence (a
link cut for a couple of seconds) is waited out, the plant flying on its reversion mode.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import zenoh

from rt_target.runtime.agent import prefix
from rt_target.transport.clock_sync import ClockProbe, wait_for_peer
from rt_target.transport.sessions import session_config
from rt_target.transport.tls import tls_section

LOST_EXIT = 255  # what poll() says of a node whose agent is lost
QUERY_TIMEOUT_S = 10.0
ALIVE_PERIOD_S = 0.2


class AgentError(RuntimeError):
    """An agent refused or could not be reached (one line: which host, and why)."""


class AgentLinks:
    """The launcher's one session to every agent of the scenario's [hosts]."""

    def __init__(self, hosts, tls_dir: str | None, link_timeout_s: float = 10.0):
        self.hosts = hosts
        master = hosts.master.name
        dials = [f"{'tcp' if hosts.insecure else 'tls'}/{h.agent}" for h in hosts.agents]
        config = session_config([], dials, lowlatency=False)
        if tls_dir:
            config.insert_json5("transport/link/tls", json.dumps(tls_section(tls_dir, master)))
        self.session = zenoh.open(config)
        self.probes: dict[str, ClockProbe] = {}
        self.status: dict[str, dict] = {}
        self.heard: dict[str, float] = {}
        self._subscribers = []
        self._alive = None
        self._stop = threading.Event()
        self.hello: dict[str, dict] = {}
        deadline = time.monotonic() + link_timeout_s
        for host in hosts.agents:
            while not (answer := self.query(host.name, "hello", None, timeout_s=0.5, quiet=True)):
                if time.monotonic() > deadline:
                    self.close()
                    raise AgentError(f"host {host.name}: no agent answers at {dials[hosts.agents.index(host)]} "
                                     f"after {link_timeout_s:.0f} s (is `rt-target agent --name {host.name}` running "
                                     "there, with a certificate of the same CA?)")  # fmt: skip
            self.hello[host.name] = answer if isinstance(answer, dict) else {}

    def query(self, host: str, what: str, payload, run_id: str | None = None, timeout_s: float = QUERY_TIMEOUT_S,
              quiet: bool = False):  # fmt: skip
        """One request to an agent: the JSON (or bytes) it answers, None when none came."""
        key = f"{prefix(host)}/{what}" if run_id is None else f"{prefix(host)}/run/{run_id}/{what}"
        data = json.dumps(payload).encode() if payload is not None else b"{}"
        try:
            for reply in self.session.get(key, payload=data, timeout=timeout_s):
                if reply.ok is None:
                    continue
                raw = reply.ok.payload.to_bytes()
                try:
                    return json.loads(raw)
                except (json.JSONDecodeError, UnicodeDecodeError):
                    return raw
        except Exception:  # noqa: BLE001 - a session closing under us
            if not quiet:
                raise
        return None

    # ------------------------------------------------------------------ clocks
    def measure_clocks(self, round_trips: int = 200, interval_s: float = 0.005) -> dict:
        """host -> ClockEstimate of its clock minus ours, from `round_trips` pings each; the
        probes go on pinging (ten a second) for the run's whole length."""
        wait_for_peer(self.session, 5.0)
        estimates = {}
        for host in self.hosts.agents:
            probe = self.probes[host.name] = ClockProbe(self.session, f"{prefix(host.name)}/clock")
            time.sleep(0.1)
            probe.ping_until(round_trips, interval_s, 0.5)
            if len(probe.samples) < 2:
                raise AgentError(f"host {host.name}: {len(probe.samples)} of {round_trips} clock pings answered")
            estimates[host.name] = probe.estimate()
            probe.watch()
        return estimates

    def run_clocks(self) -> dict:
        """host -> the estimate over every round trip of the run (the drift over its length)."""
        out = {}
        for host, probe in self.probes.items():
            try:
                out[host] = probe.estimate()
            except ValueError:
                pass
        return out

    # -------------------------------------------------------------------- runs
    def launch(self, host: str, run_id: str, request: dict) -> None:
        answer = self.query(host, "launch", request, timeout_s=30.0)
        if not isinstance(answer, dict) or not answer.get("ok"):
            why = answer.get("error") if isinstance(answer, dict) else "no answer within 30 s"
            raise AgentError(f"host {host}: the agent did not start the run's nodes: {why}")

    def follow(self, run_id: str) -> None:
        """Take every agent's status of the run, and tell each we are here."""
        for host in self.hosts.agents:
            def on_status(sample, host=host.name):
                try:
                    self.status[host] = json.loads(sample.payload.to_bytes())
                    self.heard[host] = time.monotonic()
                except json.JSONDecodeError:
                    pass

            self.heard[host.name] = time.monotonic()
            self._subscribers.append(self.session.declare_subscriber(f"{prefix(host.name)}/run/{run_id}/status",
                                                                     on_status))  # fmt: skip
        publishers = [self.session.declare_publisher(f"{prefix(h.name)}/run/{run_id}/alive") for h in self.hosts.agents]

        def alive():
            while not self._stop.wait(ALIVE_PERIOD_S):
                for p in publishers:
                    try:
                        p.put(b"1")
                    except Exception:  # noqa: BLE001
                        return

        self._alive = threading.Thread(target=alive, name="agents-alive", daemon=True)
        self._alive.start()

    def silent_for(self, host: str) -> float:
        return time.monotonic() - self.heard.get(host, time.monotonic())

    def close(self) -> None:
        self._stop.set()
        for probe in self.probes.values():
            try:
                probe.close()
            except Exception:  # noqa: BLE001
                pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass


class RemoteProcess:
    """A node an agent runs, as the launcher's supervision sees a process."""

    def __init__(self, links: AgentLinks, host: str, run_id: str, name: str, timeout_s: float):
        self.links, self.host, self.run_id, self.name = links, host, run_id, name
        self.timeout_s = timeout_s
        self.returncode = None
        self.lost: str | None = None  # why the launcher counts it dead

    def _mine(self) -> dict:
        return (self.links.status.get(self.host) or {}).get("nodes", {}).get(self.name, {})

    def poll(self):
        if self.returncode is not None:
            return self.returncode
        code = self._mine().get("exit")
        if code is not None:
            self.returncode = int(code)
        elif self.links.silent_for(self.host) > self.timeout_s:
            self.lost = f"lost with host {self.host}'s agent (no word from it for {self.links.silent_for(self.host):.1f} s)"
            self.returncode = LOST_EXIT
        return self.returncode

    @property
    def why(self) -> str | None:
        return self.lost or self._mine().get("why")

    def send_line(self, obj: dict) -> None:
        answer = self.links.query(self.host, "control", {"node": self.name, "line": obj}, self.run_id, quiet=True)
        if not (isinstance(answer, dict) and answer.get("ok")):
            raise BrokenPipeError(f"host {self.host}: {self.name} did not take {obj}: {answer}")

    def send_signal(self, sig) -> None:
        if self.poll() is None:
            self.links.query(self.host, "control", {"node": self.name, "signal": sig.name}, self.run_id,
                             timeout_s=2.0, quiet=True)  # fmt: skip

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def wait(self, timeout: float | None = None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.name, timeout)
            time.sleep(0.05)
        return self.returncode

    def messages(self, seen: int) -> list:
        return self._mine().get("messages", [])[seen:]

    def ready(self) -> dict | None:
        return self._mine().get("ready")

    def fetch(self, what: str):
        return self.links.query(self.host, "file", {"node": self.name, "what": what}, self.run_id, timeout_s=30.0,
                                quiet=True)  # fmt: skip
