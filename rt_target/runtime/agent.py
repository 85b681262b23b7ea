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
from dataclasses import dataclass, field, replace
from pathlib import Path

import zenoh

from rt_target.config.bundle import unpack
from rt_target.runtime.heartbeat import Heartbeat
from rt_target.runtime.launch import ProgressWatch
from rt_target.runtime.run_config import NodeSettings, RunConfig, make_private_dir, write_private
from rt_target.runtime.spawn import code_fingerprint, json_lines, spawn_node
from rt_target.transport.clock_sync import ClockServer, time_sync_service
from rt_target.transport.sessions import session_config
from rt_target.transport.tls import tls_section

STATUS_PERIOD_S = 0.1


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


@dataclass
class HostedRun:
    run_id: str
    config: RunConfig
    config_path: Path
    heartbeat: Heartbeat
    stall_s: float
    link_timeout_s: float
    nodes: dict[str, HostedNode] = field(default_factory=dict)
    last_heard: float = field(default_factory=time.monotonic)
    started: bool = False
    launcher_lost: bool = False


class Agent:
    def __init__(self, name: str, listen: str, tls_dir: str | None, work_dir: str | Path):
        self.name = name
        self.work_dir = Path(work_dir)
        self.tls_dir = str(Path(tls_dir).resolve()) if tls_dir else None
        config = session_config([listen], [], lowlatency=False)
        if tls_dir:
            config.insert_json5("transport/link/tls", json.dumps(tls_section(tls_dir, name)))
        self.session = zenoh.open(config)
        self.work_dir.mkdir(parents=True, exist_ok=True)  # once it serves: a refused start leaves nothing
        self.fingerprint = code_fingerprint()
        self.runs: dict[str, HostedRun] = {}
        self.lock = threading.Lock()
        p = prefix(name)
        self.clock = ClockServer(self.session, f"{p}/clock")
        self.status_publishers = {}
        self._queryables = [
            self.session.declare_queryable(f"{p}/hello", self._on_hello),
            self.session.declare_queryable(f"{p}/launch", self._on_launch),
            self.session.declare_queryable(f"{p}/run/*/control", self._on_control),
            self.session.declare_queryable(f"{p}/run/*/file", self._on_file),
            self.session.declare_subscriber(f"{p}/run/*/alive", self._on_alive),
        ]
        self._stop = threading.Event()

    def log(self, text: str) -> None:
        print(f"rt-target agent {self.name}: {text}", file=sys.stderr, flush=True)

    # ----------------------------------------------------------------- queries
    @staticmethod
    def _reply(query, obj) -> None:
        query.reply(query.key_expr, obj if isinstance(obj, bytes) else json.dumps(obj).encode())

    @staticmethod
    def _run_of(query) -> str:
        return str(query.key_expr).split("/")[3]

    def _on_hello(self, query) -> None:
        self._reply(query, {"host": self.name, "fingerprint": self.fingerprint, "time_sync": time_sync_service()})

    def _on_launch(self, query) -> None:
        try:
            request = json.loads(query.payload.to_bytes())
            self._reply(query, self.launch(request))
        except Exception as exc:  # noqa: BLE001 - the launcher gets the reason, in one line
            self._reply(query, {"error": f"{type(exc).__name__}: {exc}"})

    def launch(self, request: dict) -> dict:
        if request.get("code") != self.fingerprint:
            return {"error": f"host {self.name} runs other code (fingerprint {self.fingerprint}, the launcher's "
                             f"{request.get('code')}): install the same version on both"}  # fmt: skip
        run_id = request["run_id"]
        run_dir = self.work_dir / run_id
        run_dir.mkdir(parents=True, exist_ok=True)
        private_dir = make_private_dir(f"rt-{run_id}-")
        for file, data in request["credentials"].items():
            write_private(Path(private_dir) / Path(file).name, base64.b64decode(data))
        scenario_path = unpack(request["scenario"], run_dir / "scenario")
        theirs = request["config"]
        theirs["nodes"] = {k: NodeSettings(**v) for k, v in theirs["nodes"].items()}
        config = RunConfig(**theirs)
        old_private = config.private_dir
        endpoints = {n: (loc.replace(old_private, private_dir) if config.node_hosts.get(n) == self.name else loc)
                     for n, loc in config.endpoints.items()}  # fmt: skip
        config = replace(config, run_dir=str(run_dir.resolve()), private_dir=private_dir, scenario_path=scenario_path,
                         endpoints=endpoints, host=self.name, tls_dir=self.tls_dir)  # fmt: skip
        config_path = run_dir / "run.json"
        config.save(config_path)
        heartbeat = Heartbeat(config.heartbeat_path, len(config.nodes), create=True)
        run = HostedRun(run_id, config, config_path, heartbeat, float(request["stall_s"]),
                        float(request["link_timeout_s"]))  # fmt: skip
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
        threading.Thread(target=self._read_lines, args=(node,), daemon=True).start()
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

    def _on_control(self, query) -> None:
        run = self.runs.get(self._run_of(query))
        try:
            request = json.loads(query.payload.to_bytes())
            if run is None:
                raise KeyError(f"no run {self._run_of(query)} on host {self.name}")
            run.last_heard = time.monotonic()
            node = run.nodes[request["node"]]
            if "line" in request:
                run.started = run.started or "start_ns" in request["line"]
                node.process.stdin.write(json.dumps(request["line"]) + "\n")
                node.process.stdin.flush()
            if "signal" in request and node.process.poll() is None:
                node.process.send_signal(signal.Signals[request["signal"]])
            self._reply(query, {"ok": True})
        except Exception as exc:  # noqa: BLE001
            self._reply(query, {"error": f"{type(exc).__name__}: {exc}"})

    def _on_file(self, query) -> None:
        run = self.runs.get(self._run_of(query))
        try:
            request = json.loads(query.payload.to_bytes())
            node = run.nodes[request["node"]]
            what = request["what"]
            if what == "done":
                self._reply(query, {"done": node.done, "exit": node.process.poll(), "why": node.why})
                return
            path = node.log_path if what == "log" else Path(run.config.run_dir) / f"{node.name}.npz"
            self._reply(query, path.read_bytes() if path.is_file() else b"")
        except Exception as exc:  # noqa: BLE001
            self._reply(query, {"error": f"{type(exc).__name__}: {exc}"})

    def _on_alive(self, sample) -> None:
        run = self.runs.get(str(sample.key_expr).split("/")[3])
        if run is not None:
            run.last_heard = time.monotonic()

    # --------------------------------------------------------------- supervision
    def _status(self, run: HostedRun) -> dict:
        nodes = {}
        for name, node in run.nodes.items():
            index = run.config.index(name)
            nodes[name] = {"steps": run.heartbeat.steps(index), "phase": run.heartbeat.phase(index),
                           "exit": node.process.poll(), "ready": node.ready, "done": node.done is not None,
                           "messages": node.messages, "why": node.why}  # fmt: skip
        return {"host": self.name, "nodes": nodes, "launcher_lost": run.launcher_lost}

    def _supervise(self, run: HostedRun) -> None:
        watch = ProgressWatch(run.stall_s)
        publisher = self.status_publishers[run.run_id]
        while not self._stop.is_set():
            now = time.monotonic()
            for name, node in run.nodes.items():
                if node.process.poll() is not None or not run.started:
                    continue
                index = run.config.index(name)
                quiet = watch.quiet_for(name, run.heartbeat.steps(index), run.heartbeat.phase(index), now)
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
            try:
                publisher.put(json.dumps(self._status(run)).encode())
            except Exception:  # noqa: BLE001 - a session closing under us
                pass
            if not running:
                shutil.rmtree(run.config.private_dir, ignore_errors=True)
                if now - run.last_heard > 60.0:  # nobody will ask for its files any more
                    break
            time.sleep(STATUS_PERIOD_S)

    def serve(self) -> None:
        stop = {signal.SIGTERM, signal.SIGINT, signal.SIGHUP}
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
        print(json.dumps({"agent": self.name, "serving": True, "fingerprint": self.fingerprint}), flush=True)
        signal.sigwait(stop)
        self.close()

    def close(self) -> None:
        self._stop.set()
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
