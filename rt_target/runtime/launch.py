"""The launcher: start the node processes, start them together, watch them, stop them.

1. Validate the scenario, plan endpoints and CPUs, write <run_dir>/run.json.
2. Spawn `python -m plant_node`, `mpc_node`, `dmdc_node` (the plant alone for the classical
   law), each in its own session so that a Ctrl-C reaches the launcher only.
3. When every node has reported ready (connected, warmed up, real-time settings
   applied), hand all of them one start time t0 on CLOCK_MONOTONIC.
4. Supervise: a real-time node that exits early, or whose heartbeat stalls for more than
   `stall_s`, fails the run: the others are stopped and the launcher exits non-zero
   naming the node. The recorder, not a real-time task, gets RECORDER_STALL_S; a recorder
   that stalls longer is stopped and the run goes on unrecorded from there (an event
   says so). A departure reported by the plant ends the run. Ctrl-C, SIGTERM or SIGHUP,
   at any phase, stops every node cleanly (their results are kept).
5. Collect each node's results and compare the plant's trajectory with a lockstep
   simulation of the same scenario.
"""

from __future__ import annotations

import json
import math
import os
import queue
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from rt_target.transport import credentials
from rt_target.transport.clock_sync import time_sync_service
from rt_target.core.errors import RunError
from rt_target.runtime.heartbeat import Heartbeat
from rt_target.runtime.spawn import json_lines, spawn_node
from rt_target.runtime.node import to_master_time
from rt_target.runtime.realtime import available_cpus
from rt_target.runtime.run_config import (CLOCK_IO_OFFSET_US, CLOCK_IO_PRIORITY_ABOVE, IO_THREAD_PRIORITY, RECORDER,
                                          RELEASE_PHASE_US, NodeSettings, RunConfig, clock_io_name, make_private_dir,
                                          reserve_summary_space, write_private)
from rt_target.config.hosts import host_of
from rt_target.config.scenario import Scenario, load_scenario
from rt_target.transport.sessions import Endpoints

READY_TIMEOUT_S = 60.0
WRITING_TIMEOUT_S = 600.0  # saving the logs of a many-hour soak, with no step meanwhile
# The recorder compresses and writes files at normal priority, niced, beside the MPC; its
# heartbeat never waits on a write (a writer thread does), but a loaded machine can starve
# it for a while. It is not a real-time task: seconds of silence are not a hang.
RECORDER_STALL_S = 10.0
START_MARGIN_NS = 300_000_000  # time for every node to read its start line before t0


def aligned_start_ns(earliest_ns: int) -> int:
    """The first time at or after `earliest_ns` that is RELEASE_PHASE_US past a whole millisecond."""
    phase_ns = RELEASE_PHASE_US * 1000
    return -(-(earliest_ns - phase_ns) // 1_000_000) * 1_000_000 + phase_ns


class ProgressWatch:
    """Tells a hung node from a busy one by its heartbeat: no new step for `stall_s` while
    looping (RECORDER_STALL_S for the recorder), or no end to saving its logs within
    WRITING_TIMEOUT_S."""

    def __init__(self, stall_s: float):
        self.stall_s = stall_s
        self._last: dict[str, tuple[tuple[int, int], float]] = {}

    def quiet_for(self, node: str, steps: int, phase: int, now: float) -> float | None:
        """Seconds without progress, once that is longer than the phase allows; else None."""
        seen, since = self._last.get(node, (None, now))
        if (steps, phase) != seen:
            self._last[node] = ((steps, phase), now)
            return None
        looping_limit = max(self.stall_s, RECORDER_STALL_S) if node == RECORDER else self.stall_s
        limit = WRITING_TIMEOUT_S if phase == Heartbeat.WRITING else looping_limit
        return now - since if now - since > limit else None


class RunFailed(Exception):
    """A node failed; the message names it and its exit status."""


class StartInterrupted(Exception):
    """A stop was asked for before every node was ready; the nodes are stopped."""


@dataclass
class NodeProcess:
    name: str
    process: subprocess.Popen
    log_path: Path
    lines: "queue.Queue[dict]" = field(default_factory=queue.Queue)
    ready: dict | None = None
    done: dict | None = None
    lost: bool = False  # the recorder, given up on mid-run
    host: str = ""  # another host's name when an agent runs it (rt_target.runtime.remote)
    failed: str | None = None  # its task's step failed: the line that says where
    _seen: int = 0

    @property
    def remote(self) -> bool:
        return bool(self.host)

    def send(self, obj: dict) -> None:
        if self.remote:
            self.process.send_line(obj)
            return
        self.process.stdin.write(json.dumps(obj) + "\n")
        self.process.stdin.flush()

    def pump(self) -> None:
        """A remote node's lines, from its agent's status, into `lines`."""
        if not self.remote:
            return
        if self.ready is None and self.process.ready() is not None:
            self.lines.put(self.process.ready())
        new = self.process.messages(self._seen)
        self._seen += len(new)
        for message in new:
            self.lines.put(message)


@dataclass
class LaunchResult:
    config: RunConfig
    scenario: Scenario
    nodes: dict[str, dict]  # name -> the node's "done" summary
    exit_codes: dict[str, int]
    interrupted: bool
    realtime: dict[str, dict]
    wall_s: float
    events: list[dict] = field(default_factory=list)
    failure: str | None = None  # why the run failed, naming the node; None if it did not
    departure: dict | None = None  # the plant's departure ({"tick", "why"}) that ended the run
    phase_stopped: str | None = None  # "start-up" or "run" when a signal stopped it there
    hosts: dict = field(default_factory=dict)  # a run on several hosts: each host's clock and nodes


def _describe_status(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def plan_nodes(scenario: Scenario, realtime: bool, record: bool) -> tuple[dict[str, NodeSettings], list[str]]:
    """Every node of the run, in the order they connect, with its CPU and priority from the
    graph: the active tasks, the recorder, and the clock task's I/O process (on the CPU of
    the clock task's controller, or of its first reader: the clock task's CPU stays its
    own). CPUs this machine does not offer are dropped with a warning (the run goes on
    unpinned)."""
    offered = available_cpus()
    graph = scenario.graph
    clock = graph.clock.name
    warnings, nodes = [], {}
    for entry in graph.active():
        cpu = entry.core
        elsewhere = scenario.hosts is not None and host_of(graph, scenario.hosts, entry.name) != scenario.hosts.master.name
        if realtime and cpu not in offered and not elsewhere:  # another host's node says what it could not apply
            warnings.append(f"tasks.{entry.name}.core = {cpu}: this machine offers CPUs {sorted(offered)}; "
                            f"{entry.name} runs unpinned")  # fmt: skip
            cpu = None
        nodes[entry.name] = NodeSettings(cpu if realtime else None, entry.priority if realtime else None,
                                         entry.spin_us, entry.offset_us, "clock" if entry.name == clock else "task",
                                         entry.period_ticks, entry.rehearse_us)  # fmt: skip
    if record:
        nodes[RECORDER] = NodeSettings(None, None, role="recorder")
    others = [e.name for e in graph.others()]
    if others:
        controller = graph.controller()
        near = controller if controller in others else others[0]
        cpu = nodes[near].cpu
        same_cpu = [n.fifo_priority for n in nodes.values() if n.cpu == cpu and n.fifo_priority and n.role == "task"]
        priority = min(max(same_cpu, default=60) + CLOCK_IO_PRIORITY_ABOVE, IO_THREAD_PRIORITY - 1)
        nodes[clock_io_name(clock)] = NodeSettings(cpu, priority if realtime else None, 0, CLOCK_IO_OFFSET_US,
                                                   "clock_io", 1)  # fmt: skip
    return nodes, warnings


def placement(scenario: Scenario, node_names) -> dict[str, str]:
    """node -> host, for a scenario with [hosts] ({} without): a task where its entry puts
    it, the clock task's I/O process and the recorder on the launcher's host (they share
    memory with the clock task)."""
    hosts = scenario.hosts
    if hosts is None:
        return {}
    tasks = set(scenario.graph.names)
    return {n: host_of(scenario.graph, hosts, n) if n in tasks else hosts.master.name for n in node_names}


class Launcher:
    def __init__(self, scenario_path: str | None = None, *, controller: str | None = None,
                 noise: str | None = None, seed: int | None = None, duration_s: float | None = None,
                 out_dir: str | Path | None = None, realtime: bool = True, transport: str = "unix",
                 record: bool = True, live: str | None = None, stall_s: float = 1.0, status=None,
                 faults: dict | None = None, tls_dir: str | None = None, agent_key: bytes | None = None):  # fmt: skip
        """`agent_key`: the key the other hosts' agents take launches with
        (rt_target.transport.agent_auth; needed with hosts.insecure)."""
        self.scenario = load_scenario(scenario_path).with_run_options(controller, noise, seed)
        self.status = status or (lambda text: None)
        self.links = None  # the agents of the other hosts, when the scenario places tasks there
        self.clocks = {}
        end_tick = self.scenario.total_ticks
        if duration_s is not None:
            slowest = max(e.period_ticks for e in self.scenario.graph.active())
            shortest = slowest * self.scenario.tick_s  # one step of the slowest task
            if not (math.isfinite(duration_s) and duration_s >= shortest):
                raise ValueError(f"--duration {duration_s:g}: must be a finite number of seconds >= {shortest:g} "
                                 f"(one step of every task); the scenario lasts {self.scenario.phases.end_s:g} s")  # fmt: skip
            end_tick = min(end_tick, self.scenario.tick_of(duration_s))
        self.run_id = secrets.token_hex(4)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.run_dir = Path(out_dir) if out_dir else Path("runs") / f"{stamp}-{self.run_id}"
        if self.run_dir.exists() and not self.run_dir.is_dir():
            raise ValueError(f"--out {self.run_dir}: exists and is not a directory")
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(f"cannot make the run directory {self.run_dir} ({exc.strerror or exc})") from None
        self.private_dir = make_private_dir(f"rt-{self.run_id}-")
        try:
            self._reach_hosts(tls_dir, agent_key)
            self._prepare(scenario_path, end_tick, realtime, transport, record, live, faults or {}, tls_dir)
        except OSError as exc:
            shutil.rmtree(self.private_dir, ignore_errors=True)
            raise RunError(f"cannot write the run's files in {self.run_dir} or {self.private_dir} "
                           f"({exc.strerror or exc})") from None  # fmt: skip
        except BaseException:
            shutil.rmtree(self.private_dir, ignore_errors=True)
            if self.links is not None:
                self.links.close()
            raise
        self.stall_s = stall_s
        self.status_line = lambda text: print(f"rt-target run: {text}", file=sys.stderr, flush=True)
        self.nodes: dict[str, NodeProcess] = {}
        self.events: list[dict] = []
        self._stop = threading.Event()
        self._stop_reason = None
        self._interrupted = False
        self.failure: str | None = None
        self.departure: dict | None = None
        self.phase_stopped: str | None = None
        # Called once every node is ready, just before the run's t0 is set (a capture of the
        # scheduler's events starting, rt_target.witness.sched_trace); one that raises ends the run unstarted.
        self.at_start: list = []

    def _reach_hosts(self, tls_dir: str | None, agent_key: bytes | None = None) -> None:
        """With tasks on other hosts: the links to their agents (TLS unless the scenario says
        insecure, and then the agent key proves us), each agent's code policy checked against
        the scenario's factories, and each host's clock, refused when it is known too poorly."""
        hosts = self.scenario.hosts
        names = [e.name for e in self.scenario.graph.active()]
        away = sorted({h for n, h in placement(self.scenario, names).items() if h != hosts.master.name}) if hosts else []
        if not away:
            return
        if hosts.insecure and agent_key is None:
            raise RunError(f"the links to {', '.join(away)} are in the clear (hosts.insecure = true): their agents take "
                           "launches only from a launcher that holds their key; give --agent-key FILE")  # fmt: skip
        if hosts.insecure:
            print(f"rt-target run: warning: the links to {', '.join(away)} are in the clear (hosts.insecure = true): "
                  "anyone on that network can read the run and cut it off; the agent key keeps its launches and "
                  "requests to the agents authentic, the run's passwords and tags its messages", file=sys.stderr)  # fmt: skip
        elif not tls_dir:
            raise RunError(f"the scenario puts tasks on {', '.join(away)}: links off this host must be TLS; "
                           "give --tls DIR (the certificates `rt-target certs` made) or set hosts.insecure = true")  # fmt: skip
        from rt_target.runtime.remote import AgentError, AgentLinks, AgentRefusal

        self.status(f"reaching the agents of {', '.join(away)}")
        factories = {f"tasks.{e.name}.factory": e.factory for e in self.scenario.graph.entries}
        try:
            self.links = AgentLinks(hosts, None if hosts.insecure else tls_dir, agent_key=agent_key, factories=factories)
            self.status("measuring the hosts' clocks")
            self.clocks = self.links.measure_clocks()
        except AgentRefusal as exc:
            raise ValueError(str(exc)) from None
        except AgentError as exc:
            raise RunError(str(exc)) from None
        for host, est in self.clocks.items():
            bound_us = est.uncertainty_ns / 1e3
            if bound_us > hosts.max_clock_uncertainty_us:
                raise RunError(f"host {host}'s clock is known to +-{bound_us:.0f} us (quickest round trip "
                               f"{est.best_delay_ns / 1e3:.0f} us), more than hosts.max_clock_uncertainty_us = "
                               f"{hosts.max_clock_uncertainty_us:g}: its tasks would lose that much of their slack")  # fmt: skip

    def _prepare(self, scenario_path, end_tick: int, realtime: bool, transport: str, record: bool, live,
                 faults: dict, tls_dir: str | None = None) -> None:  # fmt: skip
        """Plan the nodes and write run.json and the heartbeat (the files a run needs first)."""
        node_settings, self.warnings = plan_nodes(self.scenario, realtime, record or bool(live))
        self.warnings += self.scenario.graph.left_out()
        self.node_names = list(node_settings)
        where = placement(self.scenario, self.node_names) if self.links is not None else {}
        endpoints = Endpoints.plan(self.private_dir, self.node_names, transport, where, self.scenario.hosts)
        master = self.scenario.hosts.master.name if where else ""
        self.config = RunConfig(
            self.run_id, str(self.run_dir.resolve()), self.private_dir, scenario_path,
            self.scenario.controller, self.scenario.noise.case, self.scenario.noise.seed, end_tick,
            endpoints.listen, node_settings, realtime, record or bool(live), live, faults,
            endpoints.public, endpoints.dial, where, {h: int(round(e.offset_ns)) for h, e in self.clocks.items()},
            master, str(Path(tls_dir).resolve()) if where and tls_dir and not self.scenario.hosts.insecure else None,
        )  # fmt: skip
        self.config.save(self.run_dir / "run.json")
        reserve_summary_space(self.run_dir)
        self.heartbeat = Heartbeat(self.config.heartbeat_path, len(self.node_names), create=True)
        credentials.create(self.private_dir, self.node_names)  # the run's passwords and message keys

    # -------------------------------------------------------------- processes
    def _spawn(self, name: str) -> NodeProcess:
        log_path = self.run_dir / f"{name}.log"
        process = spawn_node(str(self.run_dir / "run.json"), name, self.config.nodes[name].role, log_path)
        node = NodeProcess(name, process, log_path)
        threading.Thread(target=self._read_lines, args=(node,), daemon=True).start()
        return node

    @staticmethod
    def _read_lines(node: NodeProcess) -> None:
        for message in json_lines(node.process.stdout):
            node.lines.put(message)

    def _take_messages(self, node: NodeProcess) -> None:
        node.pump()
        while True:
            try:
                message = node.lines.get_nowait()
            except queue.Empty:
                return
            if "ready" in message:
                node.ready = message
            elif "done" in message:
                node.done = message
            elif "failed" in message:
                node.failed = str(message["failed"])
            elif "departure" in message and self.departure is None:
                self.departure = message["departure"]
                self._event({"event": "departure", "node": node.name, **self.departure})
                self.request_stop("departure", interrupted=False)

    def _log_tail(self, node: NodeProcess, lines: int = 8) -> str:
        try:
            tail = node.log_path.read_text().strip().splitlines()[-lines:]
        except OSError:
            return ""
        return ("\n    " + "\n    ".join(tail)) if tail else ""

    def _stop_all(self, grace_s: float = 5.0) -> None:
        """SIGTERM the real-time nodes (each ends its loop and hands back its results), then
        let the recorder write what they sent last, then close it with the run's events."""
        workers = [n for n in self.nodes.values() if n.name != RECORDER]
        for node in workers:
            if node.process.poll() is None:
                try:
                    node.process.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace_s
        for node in workers:
            remaining = max(0.0, deadline - time.monotonic())
            try:
                node.process.wait(remaining)
            except subprocess.TimeoutExpired:
                node.process.kill()  # e.g. a SIGSTOPped node cannot act on SIGTERM
                node.process.wait()
                self._event({"event": "killed", "node": node.name, "reason": "did not stop within 5 s of SIGTERM"})
        self._finish_recorder()

    def _event(self, event: dict) -> None:
        """A launcher event: in summary.json, and in the recording's /events."""
        self.events.append(event)
        recorder = self.nodes.get(RECORDER)
        if recorder is not None and recorder.process.poll() is None:
            kind = event.get("event", "note")
            detail = {k: v for k, v in event.items() if k != "event"}
            try:
                recorder.send({"event": {"node": "launcher", "kind": kind, "tick": -1, **detail}})
            except (BrokenPipeError, OSError):
                pass

    def _finish_recorder(self, timeout_s: float = 60.0) -> None:
        """Tell the recorder to write the rest and close its file, and wait while it makes
        progress; one that makes none for RECORDER_STALL_S (or takes over `timeout_s`) is
        killed, and the run's summary says so."""
        recorder = self.nodes.get(RECORDER)
        if recorder is None or recorder.process.poll() is not None:
            return
        try:
            recorder.send({"finish": True})
        except (BrokenPipeError, OSError):
            pass
        watch = ProgressWatch(RECORDER_STALL_S)
        index = self.config.index(RECORDER)
        deadline = time.monotonic() + timeout_s
        while recorder.process.poll() is None:
            now = time.monotonic()
            quiet = watch.quiet_for(RECORDER, self.heartbeat.steps(index), self.heartbeat.phase(index), now)
            if quiet is not None or now > deadline:
                recorder.process.kill()
                recorder.process.wait()
                self._recorder_lost(recorder, f"did not finish its file (no progress for {quiet or timeout_s:.0f} s) "
                                              "and was killed")  # fmt: skip
                return
            time.sleep(0.05)

    @property
    def stop_reason(self) -> str | None:
        return self._stop_reason

    @property
    def interrupted(self) -> bool:
        """A signal stopped the run (not a departure, which ends it by design)."""
        return self._interrupted

    def request_stop(self, reason: str, interrupted: bool = True) -> None:
        if self._stop_reason is None:
            self._stop_reason = reason
        self._interrupted = self._interrupted or interrupted
        self._stop.set()

    # -------------------------------------------------------------- run
    def run(self) -> LaunchResult:
        started = time.monotonic()
        here = self.config.host
        for name in self.node_names:
            if self.config.node_hosts.get(name, here) == here:
                self.nodes[name] = self._spawn(name)
        pids = {"launcher": os.getpid(), **{n: p.process.pid for n, p in self.nodes.items()}}
        (self.run_dir / "pids.json").write_text(json.dumps(pids) + "\n")
        broke = False
        try:
            self._launch_remote()
            try:
                self._wait_ready()
            except StartInterrupted:
                self.phase_stopped = "start-up"
                raise
            recorder = self.nodes.get(RECORDER)
            live_url = recorder.ready.get("live_url") if recorder is not None else None
            if live_url:
                self.status_line(f"live view: {live_url}")
            for start in self.at_start:
                try:
                    start()
                except Exception as exc:  # noqa: BLE001 - said as the run's failure, in a line
                    self._stop_all(grace_s=2.0)
                    raise RunFailed(f"the run could not start: {exc}") from None
            t0_ns = aligned_start_ns(time.monotonic_ns() + START_MARGIN_NS)
            for node in self.nodes.values():  # in each host's own clock
                node.send({"start_ns": t0_ns + self.config.clock_offsets_ns.get(node.host, 0)})
            self._event({"event": "start", "t0_ns": t0_ns})
            # For tools that act on the run while it flies: t0 on CLOCK_MONOTONIC, shared by every process.
            write_private(self.run_dir / "start.json", json.dumps({"t0_ns": t0_ns}) + "\n")
            self._supervise(t0_ns)
        except RunFailed as exc:  # the nodes are stopped; keep what they handed back
            self.failure = str(exc)
        except StartInterrupted:
            pass
        except BaseException:
            self._stop_all(grace_s=2.0)
            broke = True
            raise
        finally:
            shutil.rmtree(self.private_dir, ignore_errors=True)
            self._collect_remote()
            if broke and self.links is not None:
                self.links.close()  # its session's callback threads would keep this process from ending
        for node in self.nodes.values():
            self._take_messages(node)
        return LaunchResult(
            self.config, self.scenario,
            {n: (p.done or {}).get("summary", {}) for n, p in self.nodes.items()},
            {n: p.process.returncode for n, p in self.nodes.items()},
            self.interrupted,
            {n: (p.ready or {}).get("realtime", {}) for n, p in self.nodes.items()},
            time.monotonic() - started, self.events, self.failure, self.departure,
            self.phase_stopped or ("run" if self.interrupted else None), self._hosts_report(),
        )  # fmt: skip

    # -------------------------------------------------------------- other hosts
    def _launch_remote(self) -> None:
        """Hand each agent the run and its nodes there; they join like the launcher's own."""
        if self.links is None:
            return
        import base64
        from dataclasses import asdict

        from rt_target.config.bundle import bundle
        from rt_target.runtime.remote import AgentError, RemoteProcess  # remote -> agent -> launch: imported here
        from rt_target.runtime.spawn import code_fingerprint

        credentials_files = {f.name: base64.b64encode(f.read_bytes()).decode() for f in Path(self.private_dir).iterdir()
                             if f.name in (credentials.SECRET_FILE, credentials.USERS_FILE)}  # fmt: skip
        self.links.follow(self.run_id)
        hosts = self.scenario.hosts
        for host in hosts.agents:
            names = [n for n in self.node_names if self.config.node_hosts.get(n) == host.name]
            if not names:
                continue
            request = {"run_id": self.run_id, "code": code_fingerprint(), "config": asdict(self.config),
                       "credentials": credentials_files, "scenario": bundle(self.config.scenario_path),
                       "nodes": names, "stall_s": self.stall_s, "link_timeout_s": hosts.link_timeout_s}  # fmt: skip
            try:
                self.links.launch(host.name, self.run_id, request)
            except AgentError as exc:
                self._stop_all(grace_s=2.0)
                raise RunFailed(str(exc)) from None
            for name in names:
                process = RemoteProcess(self.links, host.name, self.run_id, name, hosts.link_timeout_s)
                self.nodes[name] = NodeProcess(name, process, self.run_dir / f"{name}.log", host=host.name)
        self.nodes = {n: self.nodes[n] for n in self.node_names if n in self.nodes}  # the run's node order

    def _collect_remote(self) -> None:
        """Bring back what each remote node left: its "done" line, its .npz and its log."""
        for node in self.nodes.values():
            if not node.remote or node.process.lost:
                continue
            answer = node.process.fetch("done")
            if isinstance(answer, dict) and answer.get("done"):
                node.done = answer["done"]
            for what, path in (("npz", self.run_dir / f"{node.name}.npz"), ("log", node.log_path)):
                data = node.process.fetch(what)
                if isinstance(data, bytes):
                    path.write_bytes(data)
                    if what == "npz" and data:
                        to_master_time(path, self.config.to_master_ns(node.name))
                else:
                    self._event({"event": "not_brought_back", "node": node.name, "host": node.host, "file": path.name})
                    print(f"rt-target run: warning: {path.name} could not be brought back from host {node.host} "
                          f"(it stays in that agent's work directory)", file=sys.stderr)  # fmt: skip

    def _hosts_report(self) -> dict:
        if self.links is None:
            return {}
        over_run = self.links.run_clocks()
        hosts = self.scenario.hosts
        report = {}
        for host in hosts.entries:
            nodes = [n for n, h in self.config.node_hosts.items() if h == host.name]
            entry = {"role": "master" if host.agent is None else "agent", "address": host.address, "nodes": nodes,
                     "time_sync": time_sync_service() if host.agent is None else
                     self.links.hello.get(host.name, {}).get("time_sync", "unknown")}  # fmt: skip
            if host.name in self.clocks:
                entry["clock_at_start"] = self.clocks[host.name].to_dict()
                if host.name in over_run:
                    entry["clock_over_run"] = over_run[host.name].to_dict()
                lost = [n.process.lost for n in self.nodes.values() if n.host == host.name and n.process.lost]
                entry["agent"] = "lost" if lost else "ok"
            report[host.name] = entry
        self.links.close()
        return {"time_base": f"CLOCK_MONOTONIC of {hosts.master.name} (the master); offsets are each host's "
                             "clock minus the master's", "hosts": report}  # fmt: skip

    def _fail(self, node: NodeProcess, what: str) -> None:
        self._event({"event": "node_failed", "node": node.name, "reason": what,
                     "exit_status": node.process.poll(), **({"host": node.host} if node.remote else {})})  # fmt: skip
        self._stop_all()
        if node.remote and not node.process.lost:
            log = node.process.fetch("log")
            if isinstance(log, bytes) and log:
                node.log_path.write_bytes(log)
        if node.failed:  # its task's own code: the line says where, its log has the traceback
            raise RunFailed(f"{node.failed}; the other nodes were stopped (the traceback is in {node.log_path})")
        raise RunFailed(f"{node.name} {what}; the other nodes were stopped. Its log ({node.log_path}):{self._log_tail(node)}")

    def _recorder_lost(self, node: NodeProcess, what: str) -> None:
        """The recorder went wrong mid-run: say so, keep flying; run.mcap holds what it wrote."""
        if node.lost:
            return
        node.lost = True
        self._event({"event": "recorder_lost", "node": RECORDER, "reason": what,
                     "exit_status": node.process.poll()})  # fmt: skip
        flying = any(n.process.poll() is None for n in self.nodes.values() if n.name != RECORDER)
        goes_on = "the run goes on unrecorded from here" if flying else "the recording's end is lost"
        print(f"rt-target run: warning: the recorder {what}; {goes_on} (run.mcap keeps what it wrote; its log: "
              f"{node.log_path.name})", file=sys.stderr)  # fmt: skip

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:
            for node in self.nodes.values():
                self._take_messages(node)
                code = node.process.poll()
                if code is not None and node.ready is None:
                    where = f" on host {node.host}" if node.remote else ""
                    self._fail(node, node.process.why if node.remote and node.process.why else
                               f"exited{where} before it was ready ({_describe_status(code)})")
            if all(node.ready for node in self.nodes.values()):
                return
            if self._stop.is_set():
                self._event({"event": "stop_requested", "reason": self._stop_reason, "phase": "start-up"})
                self._stop_all(grace_s=2.0)
                raise StartInterrupted(self._stop_reason)
            if time.monotonic() > deadline:
                laggard = next(n for n in self.nodes.values() if not n.ready)
                self._fail(laggard, f"was not ready after {READY_TIMEOUT_S:.0f} s")
            time.sleep(0.02)

    def _supervise(self, t0_ns: int) -> None:
        watch = ProgressWatch(self.stall_s)
        total_s = self.config.end_tick / self.scenario.tick_hz
        last_status = 0.0
        while True:
            now = time.monotonic()
            running = 0
            for node in self.nodes.values():
                self._take_messages(node)
                if node.failed and not self._stop.is_set():
                    self._fail(node, node.failed)
                code = node.process.poll()
                index = self.config.index(node.name)
                if node.remote:  # its agent watches its heartbeat; a lost agent is a dead node
                    if code is not None and code != 0 and not self._stop.is_set():
                        self._fail(node, node.process.why or f"died on host {node.host} ({_describe_status(code)})")
                    continue
                if code is None:
                    running += 1
                    steps, phase = self.heartbeat.steps(index), self.heartbeat.phase(index)
                    quiet_s = watch.quiet_for(node.name, steps, phase, now)
                    if quiet_s is not None and time.monotonic_ns() > t0_ns and not self._stop.is_set():
                        node.process.kill()  # stopped or hung: it cannot act on SIGTERM
                        node.process.wait()
                        doing = "writing its logs" if phase == Heartbeat.WRITING else f"at step {steps}"
                        what = f"stopped answering (no progress for {quiet_s:.1f} s, {doing}) and was killed"
                        if node.name == RECORDER:  # not a real-time task: the run flies on, unrecorded
                            self._recorder_lost(node, what)
                            continue
                        self._fail(node, what)
                elif code != 0 and not self._stop.is_set():
                    if node.name == RECORDER:
                        self._recorder_lost(node, f"died ({_describe_status(code)})")
                        continue
                    self._fail(node, f"died ({_describe_status(code)})")
                elif code == 0 and node.done is None:
                    self._take_messages(node)
            workers_running = sum(
                1 for n in self.nodes.values() if n.name != RECORDER and n.process.poll() is None
            )
            if workers_running == 0:
                self._finish_recorder()
                return
            if self._stop.is_set():
                self._event({"event": "stop_requested", "reason": self._stop_reason})
                self._stop_all()
                return
            if now - last_status > 0.5:
                last_status = now
                ticks = self.heartbeat.steps(self.config.index(self.config.clock))
                self.status(f"{ticks / self.scenario.tick_hz:6.1f} / {total_s:.1f} s real time")
            time.sleep(0.05)
