"""The launcher's side of the hosts: one zenoh link to every agent, each host's clock
against ours, and the nodes an agent runs, looking to the launcher like its own.

A `RemoteProcess` answers `poll`, `send_signal`, `kill` and `wait` as a subprocess does,
from the agent's status (ten a second). An agent silent for the scenario's
`hosts.link_timeout_s` is lost, and every node it ran counts as dead: the launcher fails
the run naming the host, as it does for a node of its own that died; a shorter silence (a
link cut for a couple of seconds) is waited out, the plant flying on its reversion mode.

Every message to an agent and back is sealed (rt_target.transport.agent_auth): with an
agent key, a reply or a status that does not verify is dropped, as if it never came.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import zenoh

from rt_target.config.code_policy import refusal
from rt_target.runtime.agent import prefix
from rt_target.transport import agent_auth
from rt_target.transport.agent_auth import AgentAuthError, SequenceWindow, seal, unseal
from rt_target.transport.clock_sync import ClockProbe, wait_for_peer
from rt_target.transport.sessions import session_config
from rt_target.transport.tls import tls_section

LOST_EXIT = 255  # what poll() says of a node whose agent is lost
QUERY_TIMEOUT_S = 10.0
ALIVE_PERIOD_S = 0.2


class AgentError(RuntimeError):
    """An agent refused or could not be reached (one line: which host, and why)."""


class AgentRefusal(AgentError):
    """What the launcher was asked to run does not fit an agent: its key or its code policy
    (a usage error: one line, nothing ran)."""


class AgentClient:
    """One agent as the launcher speaks to it: hello, launch, and the run's requests, each
    sealed with the agent key (None over TLS alone) and each answer checked."""

    def __init__(self, session, host: str, key: bytes | None):
        self.session, self.host, self.key = session, host, key
        self.run_id: str | None = None
        self.run_key: bytes | None = None
        self._seq = 0
        self._seq_lock = threading.Lock()
        self.statuses = SequenceWindow()

    def _get(self, key_expr: str, payload: bytes, timeout_s: float, purpose: str, key: bytes | None,
             quiet: bool = True):  # fmt: skip
        """The body of the first reply sealed for `purpose` with `key`, else None."""
        try:
            for reply in self.session.get(key_expr, payload=payload, timeout=timeout_s):
                if reply.ok is None:
                    continue
                try:
                    _, body = unseal(key, purpose, reply.ok.payload.to_bytes())
                except AgentAuthError:
                    continue  # not the agent's: a forgery, or an answer to someone else
                return body
        except Exception:  # noqa: BLE001 - a session closing under us
            if not quiet:
                raise
        return None

    @staticmethod
    def _json(body):
        if body is None:
            return None
        try:
            return json.loads(body)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return body

    def hello(self, timeout_s: float = 0.5) -> dict | None:
        mine = agent_auth.nonce()
        answer = self._json(self._get(f"{prefix(self.host)}/hello", json.dumps({"nonce": mine}).encode(), timeout_s,
                                      f"hello {mine}", self.key))  # fmt: skip
        return answer if isinstance(answer, dict) else None

    def launch(self, request: dict, timeout_s: float = 30.0) -> dict | None:
        """The agent's answer to a launch (a fresh challenge first), None when none came."""
        hello = self.hello(timeout_s=5.0)
        if hello is None:
            return None
        challenge = str(hello.get("challenge", ""))
        body = challenge.encode() + json.dumps(request).encode()
        answer = self._json(self._get(f"{prefix(self.host)}/launch", seal(self.key, "launch", 0, body), timeout_s,
                                      f"launch-reply {challenge}", self.key))  # fmt: skip
        if isinstance(answer, dict) and answer.get("ok"):
            self.run_id = request["run_id"]
            self.run_key = agent_auth.run_key(self.key, challenge, self.run_id)
        return answer if isinstance(answer, dict) else None

    def next_seq(self) -> int:
        with self._seq_lock:
            self._seq += 1
            return self._seq

    def request(self, what: str, payload, timeout_s: float = QUERY_TIMEOUT_S, quiet: bool = True):
        """A request of the run (control, file): the JSON (or bytes) answered, None when none came."""
        if self.run_id is None:
            return None
        seq = self.next_seq()
        data = seal(self.run_key, f"{what} {self.run_id}", seq, json.dumps(payload).encode())
        return self._json(self._get(f"{prefix(self.host)}/run/{self.run_id}/{what}", data, timeout_s,
                                    f"{what}-reply {self.run_id} {seq}", self.run_key, quiet))  # fmt: skip

    def alive(self) -> bytes:
        return seal(self.run_key, f"alive {self.run_id}", self.next_seq(), b"1")

    def status(self, data: bytes) -> dict | None:
        """A status publication of the run, if it is the agent's and not seen before."""
        if self.run_id is None or (self.key is not None and self.run_key is None):
            return None
        try:
            seq, body = unseal(self.run_key, f"status {self.run_id}", data)
        except AgentAuthError:
            return None
        if self.run_key is not None and not self.statuses.take(seq):
            return None
        try:
            return json.loads(body)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None


class AgentLinks:
    """The launcher's one session to every agent of the scenario's [hosts]."""

    def __init__(self, hosts, tls_dir: str | None, link_timeout_s: float = 10.0, agent_key: bytes | None = None,
                 factories: dict[str, str] | None = None):  # fmt: skip
        """`factories`: tasks.NAME.factory -> factory of the scenario, each checked against
        every agent's policy from its hello (AgentError naming the first it refuses)."""
        self.hosts = hosts
        master = hosts.master.name
        dials = [f"{'tcp' if hosts.insecure else 'tls'}/{h.agent}" for h in hosts.agents]
        config = session_config([], dials, lowlatency=False)
        if tls_dir:
            config.insert_json5("transport/link/tls", json.dumps(tls_section(tls_dir, master)))
        self.session = zenoh.open(config)
        self.clients = {h.name: AgentClient(self.session, h.name, agent_key) for h in hosts.agents}
        self.probes: dict[str, ClockProbe] = {}
        self.status: dict[str, dict] = {}
        self.heard: dict[str, float] = {}
        self._subscribers = []
        self._alive = None
        self._stop = threading.Event()
        self.hello: dict[str, dict] = {}
        deadline = time.monotonic() + link_timeout_s
        for host in hosts.agents:
            while not (answer := self.clients[host.name].hello()):
                if time.monotonic() > deadline:
                    self.close()
                    proof = ("holding the same agent key (--agent-key)" if agent_key else
                             "with a certificate of the same CA")  # fmt: skip
                    raise AgentError(f"host {host.name}: no agent answers at {dials[hosts.agents.index(host)]} "
                                     f"after {link_timeout_s:.0f} s (is `rt-target agent --name {host.name}` running "
                                     f"there, {proof}?)")  # fmt: skip
            self.hello[host.name] = answer
            why = None
            if answer.get("key") and agent_key is None:
                why = (f"host {host.name}: its agent takes launches only from a launcher that holds its key: give "
                       "--agent-key FILE (the agent's --agent-key file)")  # fmt: skip
            elif factories:
                code = answer.get("code") or {}
                why = refusal(factories, code.get("allow") or (), bool(code.get("accept_code")), host.name)
            if why:
                self.close()
                raise AgentRefusal(why)

    def query(self, host: str, what: str, payload, run_id: str | None = None, timeout_s: float = QUERY_TIMEOUT_S,
              quiet: bool = False):  # fmt: skip
        """One request of the run to an agent: the JSON (or bytes) it answers, None when none came."""
        return self.clients[host].request(what, payload, timeout_s, quiet)

    # ------------------------------------------------------------------ clocks
    def measure_clocks(self, round_trips: int = 200, interval_s: float = 0.005) -> dict:
        """host -> ClockEstimate of its clock minus ours, from `round_trips` pings each; the
        probes go on pinging (ten a second) for the run's whole length."""
        wait_for_peer(self.session, 5.0)
        estimates = {}
        for host in self.hosts.agents:
            probe = self.probes[host.name] = ClockProbe(self.session, f"{prefix(host.name)}/clock",
                                                        secret=self.clients[host.name].key)  # fmt: skip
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
        answer = self.clients[host].launch(request, timeout_s=30.0)
        if not isinstance(answer, dict) or not answer.get("ok"):
            why = answer.get("error") if isinstance(answer, dict) else "no answer within 30 s"
            raise AgentError(f"host {host}: the agent did not start the run's nodes: {why}")

    def follow(self, run_id: str) -> None:
        """Take every agent's status of the run, and tell each we are here."""
        for host in self.hosts.agents:
            def on_status(sample, host=host.name):
                status = self.clients[host].status(sample.payload.to_bytes())
                if status is not None:
                    self.status[host] = status
                    self.heard[host] = time.monotonic()

            self.heard[host.name] = time.monotonic()
            self._subscribers.append(self.session.declare_subscriber(f"{prefix(host.name)}/run/{run_id}/status",
                                                                     on_status))  # fmt: skip
        publishers = {h.name: self.session.declare_publisher(f"{prefix(h.name)}/run/{run_id}/alive")
                      for h in self.hosts.agents}  # fmt: skip

        def alive():
            while not self._stop.wait(ALIVE_PERIOD_S):
                for host, p in publishers.items():
                    try:
                        p.put(self.clients[host].alive())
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
