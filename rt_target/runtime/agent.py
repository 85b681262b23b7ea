"""`rt-target agent`: the part of a run on another host.

One agent per host, started before the run and left running (as dora's daemon is, one per
machine, with the launcher in the coordinator's place). The launcher reaches it over a
zenoh link, TLS with both ends showing a certificate of the run's CA (`rt-target certs`),
and asks it, on `rt-agent/<host>/...`:

- `clock/ping` -> `clock/pong`: its CLOCK_MONOTONIC, for the launcher's estimate of this
  host's offset (rt_target.transport.clock_sync);
- `launch`: the run's configuration, credentials, scenario and the nodes to start here;
  the agent writes them into its own work and private directories, checks that it runs
  the same code, and starts the nodes with the same command the launcher uses locally;
- `<run>/control`: a line for a node's stdin (its start time, already in this host's
  clock) or a signal for it;
- `<run>/file`: a node's .npz, its log, its "done" line, once it has ended.

Nobody is taken on trust (docs/hosts.md, "Security off the host"). The agent's session
listens only on a unix socket in a private directory; the network reaches it through a
guard (rt_target.transport.guard) that bounds every connection's cost, TLS-checking the
peer's certificate unless --insecure. With an agent key (needed with --insecure) every
message both ways is sealed with it (rt_target.transport.agent_auth): a launch runs only
from a launcher that holds the key. A launch's every name and path is checked (its run id,
its nodes, its scenario layers, its credentials' files), and its scenario's task modules
must be built-in or allowed (rt_target.config.code_policy): code that arrives over the
wire is written and imported only with --accept-code.

It publishes `<run>/status` ten times a second: each node's heartbeat (steps, phase), its
exit status and its ready line. It supervises its nodes as the launcher does its own: a
node that makes no progress for `stall_s` is killed and its status says why. A launcher it
has not heard from for `link_timeout_s` is gone: the agent stops the run's nodes with
SIGTERM (they write their results, kept in its work directory) and goes on serving.
"""

from __future__ import annotations

import base64
import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path

import zenoh

from rt_target.config.bundle import unpack
from rt_target.config.code_policy import CodePolicy
from rt_target.runtime.heartbeat import Heartbeat
from rt_target.runtime.launch import ProgressWatch
from rt_target.runtime.launch_checks import LaunchRefused, check_launch
from rt_target.runtime.run_config import NodeSettings, RunConfig, make_private_dir, write_private
from rt_target.runtime.spawn import code_fingerprint, json_lines, spawn_node
from rt_target.transport import agent_auth
from rt_target.transport.agent_auth import AgentAuthError, SequenceWindow, seal, unseal
from rt_target.transport.clock_sync import ClockServer, time_sync_service
from rt_target.transport.guard import Guard
from rt_target.transport.sessions import session_config
from rt_target.transport.tls import server_context

STATUS_PERIOD_S = 0.1
CHALLENGES = 256  # outstanding at once: a flood of hellos only ages out its own
CHALLENGE_TTL_S = 60.0
FORGET_RUN_S = 60.0  # after its nodes ended and the launcher went quiet: nobody will ask for its files


def prefix(host: str) -> str:
    return f"rt-agent/{host}"


@dataclass
class HostedNode:
    name: str
    process: subprocess.Popen
    log_path: Path
    ready: dict | None = None
    done: dict | None = None
    messages: list = field(default_factory=list)  # other lines for the launcher (a departure)
    why: str | None = None  # why the agent stopped it
    reader: threading.Thread | None = None


@dataclass
class HostedRun:
    run_id: str
    config: RunConfig
    config_path: Path
    heartbeat: Heartbeat | None
    stall_s: float
    link_timeout_s: float
    key: bytes | None = None  # the run's own key (agent_auth.run_key), None without an agent key
    nodes: dict[str, HostedNode] = field(default_factory=dict)
    last_heard: float = field(default_factory=time.monotonic)
    started: bool = False
    launcher_lost: bool = False
    requests: SequenceWindow = field(default_factory=SequenceWindow)
    status_seq: int = 0
    last_beats: dict = field(default_factory=dict)  # node -> (steps, phase), kept once the heartbeat is let go
    released: bool = False


class Agent:
    def __init__(self, name: str, listen: str, tls_dir: str | None, work_dir: str | Path, key: bytes | None = None,
                 policy: CodePolicy = CodePolicy()):  # fmt: skip
        """`listen`: "tls/ADDRESS:PORT", or "tcp/ADDRESS:PORT" in the clear (then `key` is
        what authenticates a launcher); `key`: the agent key (agent_auth), None over TLS alone."""
        self.name = name
        self.work_dir = Path(work_dir)
        self.tls_dir = str(Path(tls_dir).resolve()) if tls_dir else None
        self.key, self.policy = key, policy
        scheme, _, address = listen.partition("/")
        host, _, port = address.rpartition(":")
        tls = server_context(tls_dir, name) if scheme == "tls" else None
        self.private_dir = make_private_dir(f"rt-agent-{name}-")
        door = f"{self.private_dir}/agent.sock"
        self.session = zenoh.open(session_config([f"unixsock-stream/{door}"], [], lowlatency=False))
        self.fingerprint = code_fingerprint()
        self.runs: dict[str, HostedRun] = {}
        self.lock = threading.Lock()
        self.challenges: OrderedDict[str, float] = OrderedDict()
        p = prefix(name)
        self.clock = ClockServer(self.session, f"{p}/clock", secret=key)
        self.status_publishers = {}
        self._queryables = [
            self.session.declare_queryable(f"{p}/hello", self._on_hello),
            self.session.declare_queryable(f"{p}/launch", self._on_launch),
            self.session.declare_queryable(f"{p}/run/*/control", self._on_control),
            self.session.declare_queryable(f"{p}/run/*/file", self._on_file),
            self.session.declare_subscriber(f"{p}/run/*/alive", self._on_alive),
        ]
        self._stop = threading.Event()
        self.guard = Guard(host, int(port), door, tls)  # last: nothing reaches the session before it is ready
        self.work_dir.mkdir(parents=True, exist_ok=True)  # once it serves: a refused start leaves nothing

    def log(self, text: str) -> None:
        print(f"rt-target agent {self.name}: {text}", file=sys.stderr, flush=True)

    # ----------------------------------------------------------------- queries
    @staticmethod
    def _run_of(query) -> str:
        return str(query.key_expr).split("/")[3]

    def _on_hello(self, query) -> None:
        try:
            asked = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
            launcher_nonce = str(asked.get("nonce", ""))[: agent_auth.NONCE_HEX] if isinstance(asked, dict) else ""
        except (json.JSONDecodeError, UnicodeDecodeError):
            launcher_nonce = ""
        with self.lock:
            challenge = agent_auth.nonce()
            self.challenges[challenge] = time.monotonic() + CHALLENGE_TTL_S
            while len(self.challenges) > CHALLENGES:
                self.challenges.popitem(last=False)
        answer = {"host": self.name, "fingerprint": self.fingerprint, "time_sync": time_sync_service(),
                  "challenge": challenge, "key": self.key is not None, "code": self.policy.as_dict()}  # fmt: skip
        query.reply(query.key_expr, seal(self.key, f"hello {launcher_nonce}", 0, json.dumps(answer).encode()))

    def _take_challenge(self, challenge: str) -> bool:
        with self.lock:
            expiry = self.challenges.pop(challenge, None)
        return expiry is not None and time.monotonic() < expiry

    def _on_launch(self, query) -> None:
        challenge = ""
        try:
            _, body = unseal(self.key, "launch", query.payload.to_bytes())
            challenge = body[: agent_auth.NONCE_HEX].decode("ascii", "replace")
            if not self._take_challenge(challenge):
                raise AgentAuthError("launch: its challenge is not one this agent issued, or was used or expired")
            request = json.loads(body[agent_auth.NONCE_HEX :])
            answer = self.launch(request, challenge)
        except AgentAuthError as exc:
            self.log(f"refused a launch: {exc}")
            answer = {"error": f"refused: {exc} (does the launcher hold this agent's key, --agent-key?)"}
        except LaunchRefused as exc:
            self.log(f"refused a launch: {exc}")
            answer = {"error": str(exc)}
        except Exception as exc:  # noqa: BLE001 - the launcher gets the reason, in one line
            answer = {"error": f"{type(exc).__name__}: {exc}"}
        query.reply(query.key_expr, seal(self.key, f"launch-reply {challenge}", 0, json.dumps(answer).encode()))

    def launch(self, request: dict, challenge: str = "") -> dict:
        if isinstance(request, dict) and request.get("code") != self.fingerprint:
            return {"error": f"host {self.name} runs other code (fingerprint {self.fingerprint}, the launcher's "
                             f"{request.get('code')}): install the same version on both"}  # fmt: skip
        with self.lock:
            hosted = set(self.runs)
        check_launch(request, self.name, hosted, self.tls_dir is not None, self.policy)
        run_id = request["run_id"]
        run_dir = self.work_dir / run_id
        try:
            scenario_path = unpack(request["scenario"], run_dir / "scenario", accept_code=self.policy.accept_code)
        except ValueError as exc:
            raise LaunchRefused(str(exc)) from None
        private_dir = make_private_dir(f"rt-{run_id}-")
        for file, data in request["credentials"].items():
            write_private(Path(private_dir) / file, base64.b64decode(data, validate=True))
        theirs = dict(request["config"])
        try:
            theirs["nodes"] = {k: NodeSettings(**v) for k, v in theirs["nodes"].items()}
            config = RunConfig(**theirs)
        except TypeError as exc:
            shutil.rmtree(private_dir, ignore_errors=True)
            raise LaunchRefused(f"run {run_id}: its config is not a run's ({exc})") from None
        # This host's nodes listen in this agent's private directory, whatever the launcher's plan said.
        endpoints = {n: (f"unixsock-stream/{private_dir}/{n}.sock" if config.node_hosts.get(n) == self.name else loc)
                     for n, loc in config.endpoints.items()}  # fmt: skip
        config = replace(config, run_dir=str(run_dir.resolve()), private_dir=private_dir, scenario_path=scenario_path,
                         endpoints=endpoints, host=self.name, tls_dir=self.tls_dir, live=None)  # fmt: skip
        config_path = run_dir / "run.json"
        config.save(config_path)
        heartbeat = Heartbeat(config.heartbeat_path, len(config.nodes), create=True)
        run = HostedRun(run_id, config, config_path, heartbeat, float(request["stall_s"]),
                        float(request["link_timeout_s"]), agent_auth.run_key(self.key, challenge, run_id))  # fmt: skip
        with self.lock:
            self.runs[run_id] = run
        self.status_publishers[run_id] = self.session.declare_publisher(f"{prefix(self.name)}/run/{run_id}/status")
        for name in request["nodes"]:
            run.nodes[name] = self._spawn(run, name)
        threading.Thread(target=self._supervise, args=(run,), name=f"run-{run_id}", daemon=True).start()
        self.log(f"run {run_id}: started {', '.join(request['nodes'])} (work directory {run_dir})")
        return {"ok": True, "pids": {n: h.process.pid for n, h in run.nodes.items()}}

    def _spawn(self, run: HostedRun, name: str) -> HostedNode:
        log_path = Path(run.config.run_dir) / f"{name}.log"
        process = spawn_node(str(run.config_path), name, run.config.nodes[name].role, log_path)  # dies with the agent
        node = HostedNode(name, process, log_path)
        node.reader = threading.Thread(target=self._read_lines, args=(node,), daemon=True)
        node.reader.start()
        return node

    @staticmethod
    def _read_lines(node: HostedNode) -> None:
        for message in json_lines(node.process.stdout):
            if "ready" in message:
                node.ready = message
            elif "done" in message:
                node.done = message
            else:
                node.messages.append(message)

    def _run_request(self, query, what: str) -> tuple[HostedRun, dict, int]:
        """The run a request is for, its body and its number; AgentAuthError or KeyError."""
        run_id = self._run_of(query)
        run = self.runs.get(run_id)
        if run is None:
            raise KeyError(f"no run {run_id} on host {self.name}")
        seq, body = unseal(run.key, f"{what} {run_id}", query.payload.to_bytes())
        if run.key is not None and not run.requests.take(seq):
            raise AgentAuthError(f"{what}: request {seq} was taken already (a replay)")
        return run, json.loads(body), seq

    def _answer(self, query, run: HostedRun | None, what: str, seq: int, answer) -> None:
        body = answer if isinstance(answer, bytes) else json.dumps(answer).encode()
        key = run.key if run is not None else None
        query.reply(query.key_expr, seal(key, f"{what}-reply {self._run_of(query)} {seq}", seq, body))

    def _on_control(self, query) -> None:
        run, seq = None, 0
        try:
            run, request, seq = self._run_request(query, "control")
            run.last_heard = time.monotonic()
            node = run.nodes[request["node"]]
            if "line" in request:
                run.started = run.started or "start_ns" in request["line"]
                node.process.stdin.write(json.dumps(request["line"]) + "\n")
                node.process.stdin.flush()
            if "signal" in request and node.process.poll() is None:
                node.process.send_signal(signal.Signals[request["signal"]])
            self._answer(query, run, "control", seq, {"ok": True})
        except AgentAuthError as exc:
            self.log(f"refused a request: {exc}")
            self._answer(query, None, "control", seq, {"error": f"refused: {exc}"})
        except Exception as exc:  # noqa: BLE001
            self._answer(query, run, "control", seq, {"error": f"{type(exc).__name__}: {exc}"})

    def _on_file(self, query) -> None:
        run, seq = None, 0
        try:
            run, request, seq = self._run_request(query, "file")
            node = run.nodes[request["node"]]
            what = request["what"]
            if what == "done":
                self._answer(query, run, "file", seq, {"done": node.done, "exit": node.process.poll(), "why": node.why})
                return
            path = node.log_path if what == "log" else Path(run.config.run_dir) / f"{node.name}.npz"
            self._answer(query, run, "file", seq, path.read_bytes() if path.is_file() else b"")
        except AgentAuthError as exc:
            self.log(f"refused a request: {exc}")
            self._answer(query, None, "file", seq, {"error": f"refused: {exc}"})
        except Exception as exc:  # noqa: BLE001
            self._answer(query, run, "file", seq, {"error": f"{type(exc).__name__}: {exc}"})

    def _on_alive(self, sample) -> None:
        run_id = str(sample.key_expr).split("/")[3]
        run = self.runs.get(run_id)
        if run is None:
            return
        try:
            seq, _ = unseal(run.key, f"alive {run_id}", sample.payload.to_bytes())
        except AgentAuthError:
            return
        if run.key is None or run.requests.take(seq):
            run.last_heard = time.monotonic()

    # --------------------------------------------------------------- supervision
    def _beats(self, run: HostedRun, name: str) -> tuple[int, int]:
        if run.heartbeat is None:
            return run.last_beats.get(name, (0, 0))
        index = run.config.index(name)
        return run.heartbeat.steps(index), run.heartbeat.phase(index)

    def _status(self, run: HostedRun) -> dict:
        nodes = {}
        for name, node in run.nodes.items():
            steps, phase = self._beats(run, name)
            nodes[name] = {"steps": steps, "phase": phase,
                           "exit": node.process.poll(), "ready": node.ready, "done": node.done is not None,
                           "messages": node.messages, "why": node.why}  # fmt: skip
        return {"host": self.name, "nodes": nodes, "launcher_lost": run.launcher_lost}

    def _release(self, run: HostedRun) -> None:
        """Once every node of a run has ended: its pipes, its heartbeat and its private
        directory go (its status and files stay for the launcher)."""
        if run.released:
            return
        for node in run.nodes.values():
            if node.reader is not None:
                node.reader.join(2.0)
            for pipe in (node.process.stdin, node.process.stdout):
                try:
                    if pipe is not None:
                        pipe.close()
                except OSError:
                    pass
        run.last_beats = {name: self._beats(run, name) for name in run.nodes}
        run.heartbeat = None
        shutil.rmtree(run.config.private_dir, ignore_errors=True)
        run.released = True

    def _supervise(self, run: HostedRun) -> None:
        watch = ProgressWatch(run.stall_s)
        publisher = self.status_publishers[run.run_id]
        while not self._stop.is_set():
            now = time.monotonic()
            for name, node in run.nodes.items():
                if node.process.poll() is not None or not run.started:
                    continue
                steps, phase = self._beats(run, name)
                quiet = watch.quiet_for(name, steps, phase, now)
                if quiet is not None:
                    node.process.kill()
                    node.process.wait()
                    node.why = f"stopped answering (no progress for {quiet:.1f} s) and was killed by host {self.name}'s agent"
            running = [n for n in run.nodes.values() if n.process.poll() is None]
            if running and not run.launcher_lost and now - run.last_heard > run.link_timeout_s:
                run.launcher_lost = True
                self.log(f"run {run.run_id}: no word from the launcher for {now - run.last_heard:.1f} s; "
                         f"stopping {', '.join(n.name for n in running)} (their results stay in {run.config.run_dir})")
                for node in running:
                    node.why = f"stopped by host {self.name}'s agent: the launcher was unreachable for {run.link_timeout_s:g} s"
                    node.process.send_signal(signal.SIGTERM)
            if not running:
                self._release(run)
            run.status_seq += 1
            try:
                publisher.put(seal(run.key, f"status {run.run_id}", run.status_seq, json.dumps(self._status(run)).encode()))
            except Exception:  # noqa: BLE001 - a session closing under us
                pass
            if not running and now - run.last_heard > FORGET_RUN_S:
                break
            time.sleep(STATUS_PERIOD_S)
        try:
            publisher.undeclare()
        except Exception:  # noqa: BLE001
            pass
        self.status_publishers.pop(run.run_id, None)

    def serve(self) -> None:
        stop = {signal.SIGTERM, signal.SIGINT, signal.SIGHUP}
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
        print(json.dumps({"agent": self.name, "serving": True, "fingerprint": self.fingerprint}), flush=True)
        signal.sigwait(stop)
        self.close()

    def close(self) -> None:
        self._stop.set()
        self.guard.close()
        for run in list(self.runs.values()):
            for node in run.nodes.values():
                if node.process.poll() is None:
                    node.process.send_signal(signal.SIGTERM)
            for node in run.nodes.values():
                try:
                    node.process.wait(5.0)
                except subprocess.TimeoutExpired:
                    node.process.kill()
            shutil.rmtree(run.config.private_dir, ignore_errors=True)
        self.clock.close()
        self.session.close()
        shutil.rmtree(self.private_dir, ignore_errors=True)
