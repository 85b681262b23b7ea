"""`rt-target replay RUN.mcap`: play a recording back into Rerun, or re-run a node against it.

Playback sends the recorded signals through the live view's layout (`RerunLayout`), in
log-time order, at the original pace, X times faster, or as fast as possible.
`--rerun-node mpc` starts the real `python -m mpc_node` process, plays the plant's and
the DMDc's part from the recording over zenoh (each MPC read tick's MpcSample rebuilt
from /plant/tick, each /dmdc/model at the tick the recorded MPC applied it), collects the
node's commands and compares them with /mpc/command bit for bit.
"""

from __future__ import annotations

import json
import os
import queue
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt_target.recording.live import FLUSH_S, RerunLayout, start_viewer
from rt_target.recording.messages import TASKS, Loaded, all_task_timing, load, plant_columns, recorded_scenario
from rt_target.recording.reader import RecordingError

READY_TIMEOUT_S = 60.0
START_MARGIN_NS = 300_000_000
DRAIN_QUIET_S = 0.5  # after the node is done: collect commands until none came for this long
SAMPLE_LEAD_STEPS = 10  # the re-run node's inputs are sent this many of its periods early
MAX_SPEED_CHUNK_NS = 5_000_000_000  # as fast as possible: send 5 s of recording at a time


class ReplayUsageError(ValueError):
    """A replay the options or the recording do not allow; the message says why."""


# ====================================================================== playback
@dataclass
class _Stream:
    """One kind of recorded row, in log-time order, and how far playback has sent it."""

    log_ns: np.ndarray
    send: callable  # send(a, b): hand rows [a, b) to the layout
    cursor: int = 0

    def advance(self, cutoff_ns: float) -> int:
        end = int(np.searchsorted(self.log_ns, cutoff_ns, side="right"))
        if end > self.cursor:
            self.send(self.cursor, end)
            sent, self.cursor = end - self.cursor, end
            return sent
        return 0

    @property
    def done(self) -> bool:
        return self.cursor >= self.log_ns.size


class Player:
    """Feeds a recording's plant ticks, task timing and events to a RerunLayout."""

    def __init__(self, loaded: Loaded):
        self.loaded = loaded
        self.timing = all_task_timing(loaded)
        plant_period = self.timing["plant"].period_ns if "plant" in self.timing else int(
            loaded.run.get("plant_period_ns", 1_000_000))  # fmt: skip
        self.dt_s = plant_period / 1e9
        self.periods_ns = {task: t.period_ns for task, t in self.timing.items()}
        self.periods_ns.setdefault("plant", plant_period)
        self.layout: RerunLayout | None = None
        self.streams: list[_Stream] = []
        self.rows = 0
        ticks = loaded.topics.get("/plant/tick", [])
        if ticks:
            cols = plant_columns(ticks)
            log_ns = np.array(sorted(m.log_time_ns for m in ticks), dtype=np.int64)
            state = np.hstack([cols["state"], cols["deflection"]])

            def send_plant(a, b, c=cols, s=state):
                self.layout.plant(c["tick"][a:b], c["phase"][a:b], s[a:b], c["measurement"][a:b], c["command"][a:b],
                                  c["reference"][a:b])  # fmt: skip

            self.streams.append(_Stream(log_ns, send_plant))
        for task in TASKS:
            messages = loaded.topics.get(f"/{task}/timing")
            if not messages:
                continue
            log = self.timing[task]
            # log_time is the release on the wall clock: one offset from the releases
            offset = messages[0].log_time_ns - int(messages[0].data["release_ns"])
            steps = np.arange(log.ran.size)
            first = int(np.flatnonzero(log.ran)[0])
            release = log.release_ns.copy()
            release[~log.ran] = log.release_ns[first] + (steps[~log.ran] - first) * log.period_ns  # skipped steps

            def send_timing(a, b, task=task, log=log, release=release, steps=steps):
                self.layout.timing(task, steps[a:b], release[a:b], log.start_ns[a:b], log.end_ns[a:b], log.ran[a:b])

            self.streams.append(_Stream(release + offset, send_timing))
        events = sorted(loaded.topics.get("/events", []), key=lambda m: m.log_time_ns)
        if events:

            def send_events(a, b, events=events):
                for m in events[a:b]:  # an event of no tick (the launcher's) at its log time
                    self.layout.event(m.data, max(0.0, (m.log_time_ns - self.first_ns) / 1e9))

            self.streams.append(_Stream(np.array([m.log_time_ns for m in events], dtype=np.int64), send_events))
        if not self.streams:
            raise RecordingError(f"{loaded.path}: nothing to play (no plant ticks, timing or events)")
        starts = [s.log_ns[0] for s in self.streams if s.log_ns.size]
        ends = [s.log_ns[-1] for s in self.streams if s.log_ns.size]
        # the plant's first tick is the run's t0; the launcher's start event comes a little before
        self.first_ns = int(self.streams[0].log_ns[0]) if ticks else int(min(starts))
        self.last_ns = int(max(ends))

    def attach(self, layout: RerunLayout) -> None:
        self.layout = layout

    def advance_to(self, cutoff_ns: float) -> None:
        for stream in self.streams:
            self.rows += stream.advance(cutoff_ns)

    @property
    def done(self) -> bool:
        return all(s.done for s in self.streams)

    @property
    def span_s(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9


def _rerun_target(player: Player, loaded: Loaded, save: str | None, live: str | None, log_dir: Path):
    """(recording stream, layout, viewer process or None, URL or None)."""
    import rerun as rr

    viewer, url = None, None
    sinks = []
    if live:
        viewer, url = start_viewer(live, log_dir / "rerun-replay.log")
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{viewer.grpc_port}/proxy"))
    if save:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save)))
    rec = rr.RecordingStream("rt_target", recording_id=f"replay-{loaded.run.get('run_id', 'file')}")
    tasks = [t for t in TASKS if t in player.periods_ns]
    rec.set_sinks(*sinks, default_blueprint=RerunLayout.blueprint(tasks))
    layout = RerunLayout(rec, player.dt_s, player.periods_ns, tasks)
    player.attach(layout)
    return rec, layout, viewer, url


def play(player: Player, speed: float, on_step=None) -> float:
    """Play everything; returns the wall time it took. speed 0: as fast as possible."""
    started = time.monotonic()
    if speed == 0:
        cutoff = player.first_ns
        while not player.done:
            cutoff += MAX_SPEED_CHUNK_NS
            player.advance_to(cutoff)
            player.layout.flush(force=True)
    else:
        while not player.done:
            elapsed = time.monotonic() - started
            player.advance_to(player.first_ns + elapsed * speed * 1e9)
            player.layout.flush(force=True)
            if on_step is not None:
                on_step()
            time.sleep(max(0.0, FLUSH_S - (time.monotonic() - started - elapsed)))
    player.layout.finish()
    return time.monotonic() - started


# ====================================================================== re-running the MPC
@dataclass
class Comparison:
    recorded: dict[int, tuple[float, float, bool]]
    rerun: dict[int, tuple[float, float, bool]]
    facts: dict = field(default_factory=dict)

    def result(self) -> dict:
        common = sorted(set(self.recorded) & set(self.rerun))
        differing = [s for s in common if not _bit_equal(self.recorded[s], self.rerun[s])]
        diffs = [max(abs(self.recorded[s][0] - self.rerun[s][0]), abs(self.recorded[s][1] - self.rerun[s][1]))
                 for s in differing]  # fmt: skip
        only_recorded = sorted(set(self.recorded) - set(self.rerun))
        only_rerun = sorted(set(self.rerun) - set(self.recorded))
        equal = bool(common) and not differing and not only_recorded and not only_rerun
        return {
            "equal": equal,
            "recorded_commands": len(self.recorded),
            "rerun_commands": len(self.rerun),
            "compared": len(common),
            "bit_identical": len(common) - len(differing),
            "different": len(differing),
            "first_different_step": differing[0] if differing else None,
            "max_abs_difference_rad": max(diffs) if diffs else 0.0,
            "only_recorded_steps": only_recorded[:50],
            "only_rerun_steps": only_rerun[:50],
            "first_step": common[0] if common else None,
            "last_step": common[-1] if common else None,
            **self.facts,
        }


def _bit_equal(a: tuple, b: tuple) -> bool:
    return np.float64(a[0]).tobytes() == np.float64(b[0]).tobytes() and \
        np.float64(a[1]).tobytes() == np.float64(b[1]).tobytes() and bool(a[2]) == bool(b[2])  # fmt: skip


class MpcRerun:
    """The real MPC process, fed the recorded samples and models over zenoh, in real time."""

    def __init__(self, loaded: Loaded, out_dir: Path, realtime: bool | None = None):
        from rt_target.core.signals import MpcSample

        self.loaded = loaded
        self.out_dir = Path(out_dir)
        run = loaded.run_config()
        controller = run.get("controller") or loaded.run.get("controller")
        if controller != "mpc":
            raise ReplayUsageError(f"{loaded.path}: a run of controller {controller!r}; only an MPC run has an MPC "
                                   "to re-run")  # fmt: skip
        if not loaded.topics.get("/plant/tick"):
            raise ReplayUsageError(f"{loaded.path}: no /plant/tick messages, so no MPC inputs to replay")
        self.scenario = recorded_scenario(loaded)[0]
        self.period_ticks = self.scenario.mpc_period_ticks
        # as the recorded run did, unless told otherwise
        self.realtime = bool(run.get("realtime", False)) if realtime is None else realtime
        cols = plant_columns(loaded.topics["/plant/tick"])
        self.samples = {}
        for i in np.flatnonzero(cols["tick"] % self.period_ticks == 0).tolist():
            m, c, r = cols["measurement"][i], cols["command"][i], cols["reference"][i]
            tick = int(cols["tick"][i])
            self.samples[tick] = MpcSample(tick, int(cols["phase"][i]), (float(m[0]), float(m[1]), float(m[2]), float(m[3])),
                                           (float(c[0]), float(c[1])), float(r[0]), float(r[1]))  # fmt: skip
        last_tick = int(cols["tick"][-1])
        recorded_end = int(loaded.run.get("end_tick", last_tick + 1) or last_tick + 1)
        self.end_tick = min(recorded_end, last_tick + 1)
        self.n_steps = -(-self.end_tick // self.period_ticks)
        self.models = self._models()
        self.recorded = {
            int(m.data["step"]): (float(m.data["da"]), float(m.data["dr"]), bool(m.data["fallback"]))
            for m in loaded.topics.get("/mpc/command", [])
        }
        timing = all_task_timing(loaded).get("mpc")
        self.recorded_skipped = [] if timing is None else np.flatnonzero(~timing.ran).tolist()
        self.recorded_missing_samples = [e.get("tick") for e in loaded.events()
                                         if e.get("node") == "mpc" and e.get("kind") == "missing_sample"]  # fmt: skip
        # Samples the recorded MPC never received are withheld from the re-run too, so that
        # it sees the inputs the recorded one saw (its state then evolves the same way).
        # A step the recorded MPC skipped (overrun policy "skip") did not touch its state,
        # and neither does a step without a sample: withholding its sample makes the re-run
        # skip it the same way.
        self.withheld = set(self.recorded_missing_samples) | {s * self.period_ticks for s in self.recorded_skipped}

    def _models(self) -> list:
        """(tick to hand over at, ModelUpdate): each recorded model at the read tick of the
        MPC step that applied it in the recording (its `model_applied` event), else at its
        effective tick."""
        from rt_target.core.linear_model import LinearModel
        from rt_target.core.signals import ModelUpdate

        applied = {int(e["dmdc_step"]): int(e["tick"]) for e in self.loaded.events()
                   if e.get("kind") == "model_applied" and "dmdc_step" in e}  # fmt: skip
        out = []
        for m in self.loaded.topics.get("/dmdc/model", []):
            d = m.data
            model = LinearModel(np.array(d["A_d"], dtype=float), np.array(d["B_d"], dtype=float), float(d["dt_s"]))
            effective = applied.get(int(d["step"]), int(d["effective_tick"]))
            out.append((effective, ModelUpdate(int(d["step"]), effective, model, d.get("report", {}))))
        return sorted(out, key=lambda x: x[0])

    def _config(self):
        from rt_target.transport import credentials
        from rt_target.runtime.run_config import RunConfig, make_private_dir
        from rt_target.transport.sessions import Endpoints

        self.out_dir.mkdir(parents=True, exist_ok=True)
        _, paths = recorded_scenario(self.loaded, self.out_dir / "scenario")
        layers = [str(p.resolve()) for p in paths]
        scenario_path = None if not layers else layers[0] if len(layers) == 1 else layers
        self.private_dir = make_private_dir("rt-replay-")
        credentials.create(self.private_dir, ("plant_io", "mpc"))
        endpoints = Endpoints.plan(self.private_dir, ["mpc", "plant_io"], "unix")
        nodes = self._node_settings(self.loaded.run_config())
        config = RunConfig(
            f"replay-{secrets.token_hex(3)}", str(self.out_dir.resolve()), self.private_dir, scenario_path,
            "mpc", self.scenario.noise.case, self.scenario.noise.seed, self.end_tick, endpoints.listen, nodes,
            self.realtime, False, None,
        )  # fmt: skip
        config.save(self.out_dir / "run.json")
        return config

    def _node_settings(self, run: dict) -> dict:
        """The recorded run's CPU and SCHED_FIFO priority for the node (CPUs this machine
        lacks are dropped), or none of them without real-time settings."""
        from rt_target.runtime.realtime import available_cpus
        from rt_target.runtime.run_config import DEFAULT_OFFSET_US, DEFAULT_PRIORITIES, DEFAULT_SPIN_US, NodeSettings

        recorded = run.get("nodes", {})
        offered = available_cpus()

        def settings(name):
            r = recorded.get(name, {})
            cpu = r.get("cpu") if self.realtime and r.get("cpu") in offered else None
            priority = r.get("fifo_priority", DEFAULT_PRIORITIES[name]) if self.realtime else None
            return NodeSettings(cpu, priority, r.get("spin_us", DEFAULT_SPIN_US[name]),
                                r.get("offset_us", DEFAULT_OFFSET_US[name]))  # fmt: skip

        return {"plant": settings("plant"), "mpc": settings("mpc"), "plant_io": settings("plant_io")}

    def run(self, on_step=None, status=None) -> Comparison:
        from rt_target.transport.credentials import Credentials
        from rt_target.runtime.heartbeat import Heartbeat
        from rt_target.transport.sessions import Topics, open_session
        from rt_target.transport.wire import KIND_COMMAND, WireError, decode, encode_model, encode_sample

        config = self._config()
        Heartbeat(config.heartbeat_path, create=True)
        topics = Topics(config.run_id)
        keys = Credentials.load(config.private_dir)
        # This process plays the plant's I/O process (the samples) and the DMDc (the models).
        sample_key, model_key, command_key = keys.key("plant_io"), keys.key("dmdc"), keys.key("mpc")
        session = open_session("plant_io", config.endpoint_plan, keys)
        process = None
        rerun_commands: dict[int, tuple[float, float, bool]] = {}
        wire_errors = 0

        def drain():
            nonlocal wire_errors
            while (sample := commands.try_recv()) is not None:
                try:
                    command = decode(sample.payload.to_bytes(), KIND_COMMAND, command_key)[1]
                except WireError:
                    wire_errors += 1
                    continue
                if command.effective_tick >= 0:  # negative: the node's warm-up traffic
                    rerun_commands[command.step] = (command.command[0], command.command[1], command.fallback)

        try:
            pub_sample = session.declare_publisher(topics.sample, express=True)
            pub_model = session.declare_publisher(topics.model, express=True)
            commands = session.declare_subscriber(topics.command)
            process, lines = self._spawn(config)
            ready = self._wait_for(process, lines, "ready", READY_TIMEOUT_S)
            deadline = time.monotonic() + 10
            while not (pub_sample.matching_status.matching and pub_model.matching_status.matching):
                if time.monotonic() > deadline:
                    raise ReplayUsageError("the MPC node never subscribed to the samples and models")
                time.sleep(0.005)
            period_ns = self.period_ticks * round(self.scenario.plant_dt_s * 1e9)
            t0 = time.monotonic_ns() + START_MARGIN_NS
            process.stdin.write(json.dumps({"start_ns": t0}) + "\n")
            process.stdin.flush()
            models = list(self.models)
            last_status = 0.0
            for j in range(self.n_steps):
                read_tick = j * self.period_ticks
                # Inputs go out SAMPLE_LEAD_STEPS periods ahead: the node's mailbox keeps a
                # message for the step it belongs to, and an early one can never miss it.
                while models and models[0][0] <= read_tick + self.period_ticks:
                    pub_model.put(encode_model(models.pop(0)[1], model_key))
                release = t0 + (j - SAMPLE_LEAD_STEPS) * period_ns
                while (now := time.monotonic_ns()) < release:
                    time.sleep(min(0.002, (release - now) / 1e9))
                sample = None if read_tick in self.withheld else self.samples.get(read_tick)
                if sample is not None:
                    pub_sample.put(encode_sample(sample, sample_key))
                drain()
                if on_step is not None:
                    on_step()
                if process.poll() is not None:
                    break
                if status is not None and time.monotonic() - last_status > 0.5:
                    last_status = time.monotonic()
                    status(f"{read_tick * self.scenario.plant_dt_s:6.1f} / {self.end_tick * self.scenario.plant_dt_s:.1f} s")
            done = self._wait_for(process, lines, "done", 30.0, drain)
            process.wait(10)
            # the node's last command can still be on its way when its "done" line arrives
            quiet_since, count = time.monotonic(), len(rerun_commands)
            while time.monotonic() - quiet_since < DRAIN_QUIET_S:
                drain()
                if len(rerun_commands) != count:
                    quiet_since, count = time.monotonic(), len(rerun_commands)
                time.sleep(0.01)
        finally:
            if process is not None and process.poll() is None:
                _end(process)
            session.close()
            shutil.rmtree(getattr(self, "private_dir", ""), ignore_errors=True)
        if process.returncode != 0:
            raise ReplayUsageError(f"the MPC node exited with status {process.returncode}; its log: "
                                   f"{self.out_dir / 'mpc.log'}{_tail(self.out_dir / 'mpc.log')}")  # fmt: skip
        facts = self._facts(done.get("summary", {}), ready, wire_errors)
        return Comparison(self.recorded, rerun_commands, facts)

    def _facts(self, summary: dict, ready: dict, wire_errors: int) -> dict:
        from rt_target.reports.summary import load_node_arrays, task_timing

        arrays = load_node_arrays(self.out_dir, "mpc")
        timing = task_timing(arrays) if arrays is not None else None
        return {
            "samples_sent": len(self.samples) - len(self.withheld & set(self.samples)),
            "samples_withheld": sorted(self.withheld)[:50],
            "models_sent": [{"dmdc_step": u.step, "at_tick": t} for t, u in self.models],
            "recorded_skipped_steps": self.recorded_skipped[:50],
            "recorded_missing_samples": self.recorded_missing_samples[:50],
            "rerun_skipped_steps": [] if arrays is None else np.flatnonzero(~arrays["timing_ran"]).tolist()[:50],
            "rerun_missing_samples": summary.get("missing_samples"),
            "rerun_missing_sample_ticks": [] if arrays is None else arrays["missing_sample_ticks"].tolist()[:50],
            "rerun_models_applied": summary.get("models_applied"),
            "rerun_tet_us": None if timing is None else timing["tet_us"],
            "rerun_misses": None if timing is None else timing["misses"],
            "wire_errors": wire_errors,
            "rerun_realtime": ready.get("realtime"),
            "out_dir": str(self.out_dir),
        }

    def _spawn(self, config):
        from rt_target.runtime.spawn import child_env

        env = child_env()
        log = open(self.out_dir / "mpc.log", "w")
        process = subprocess.Popen(
            [sys.executable, "-m", "mpc_node", "--config", str(self.out_dir / "run.json")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True, start_new_session=True, env=env,
        )  # fmt: skip
        log.close()
        lines: "queue.Queue[dict]" = queue.Queue()

        def read():
            for line in process.stdout:
                line = line.strip()
                if line.startswith("{"):
                    try:
                        lines.put(json.loads(line))
                    except json.JSONDecodeError:
                        pass

        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()
        return process, lines

    def _wait_for(self, process, lines, key: str, timeout_s: float, idle=None) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                message = lines.get(timeout=0.02)
                if key in message:
                    return message
            except queue.Empty:
                pass
            if idle is not None:
                idle()
            if process.poll() is not None and lines.empty():
                self._reader.join(2.0)  # the node's last lines may still be in the pipe
                while not lines.empty():
                    message = lines.get_nowait()
                    if key in message:
                        return message
                raise ReplayUsageError(f"the MPC node exited (status {process.returncode}) before it was {key}; "
                                       f"its log: {self.out_dir / 'mpc.log'}{_tail(self.out_dir / 'mpc.log')}")  # fmt: skip
            if time.monotonic() > deadline:
                raise ReplayUsageError(f"the MPC node was not {key} after {timeout_s:.0f} s; its log: "
                                       f"{self.out_dir / 'mpc.log'}")  # fmt: skip


def _end(process: subprocess.Popen) -> None:
    """SIGTERM the node we started (by PID), SIGKILL if it has not gone in 5 s."""
    try:
        process.send_signal(signal.SIGTERM)
        process.wait(5)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    except ProcessLookupError:
        pass


def _tail(path: Path, lines: int = 6) -> str:
    try:
        tail = path.read_text().strip().splitlines()[-lines:]
    except OSError:
        return ""
    return ("\n    " + "\n    ".join(tail)) if tail else ""


def comparison_table(result: dict, loaded: Loaded) -> str:
    run = loaded.run
    lines = [f"Re-run of the MPC against {loaded.path}" + (f" (run {run['run_id']} '{run.get('scenario')}')"
                                                          if run.get("run_id") else "")]  # fmt: skip
    models = ", ".join(f"DMDc step {m['dmdc_step']} at tick {m['at_tick']}" for m in result["models_sent"]) or "none"
    lines.append(f"  inputs played: {result['samples_sent']} MPC samples rebuilt from /plant/tick; models: {models}")
    if result["samples_withheld"]:
        lines.append(f"  withheld, as the recorded MPC never received them: the samples of ticks {result['samples_withheld']}")
    span = f" (steps {result['first_step']}..{result['last_step']})" if result["first_step"] is not None else ""
    lines.append("")
    lines.append("                       commands")
    lines.append(f"  recorded /mpc/command   {result['recorded_commands']:>6}")
    lines.append(f"  re-run MPC              {result['rerun_commands']:>6}")
    lines.append(f"  compared                {result['compared']:>6}{span}")
    lines.append(f"    bit-identical         {result['bit_identical']:>6}")
    lines.append(f"    different             {result['different']:>6}" + (
        f"  (first at step {result['first_different_step']}, max |difference| "
        f"{result['max_abs_difference_rad']:.3g} rad)" if result["different"] else ""))  # fmt: skip
    lines.append(f"  only recorded           {len(result['only_recorded_steps']):>6}")
    lines.append(f"  only re-run             {len(result['only_rerun_steps']):>6}")
    lines.append("")
    if result["recorded_skipped_steps"]:
        lines.append(f"  the recorded MPC skipped steps {result['recorded_skipped_steps']} (overrun policy 'skip'); "
                     "their samples were withheld, so the re-run leaves its state alone there too")  # fmt: skip
    extra = sorted(set(result["rerun_missing_sample_ticks"]) - set(result["samples_withheld"]))
    if extra or result["rerun_skipped_steps"]:
        lines.append(f"  the re-run itself lacked the samples of ticks {extra[:20]} and skipped steps "
                     f"{result['rerun_skipped_steps'][:20]} (a loaded machine): a difference from there on is the "
                     "re-run's, not the recording's")  # fmt: skip
    tet = result.get("rerun_tet_us") or {}
    if tet:
        lines.append(f"  re-run MPC: TET p50 {tet['p50']:.0f} us, p99 {tet['p99']:.0f} us, max {tet['max']:.0f} us, "
                     f"{result['rerun_misses']} misses, {result['rerun_missing_samples']} missing samples")  # fmt: skip
    if result["equal"]:
        verdict = "EQUAL: the re-run MPC's commands equal the recorded ones bit for bit"
    elif not result["recorded_commands"] and not result["rerun_commands"]:
        verdict = "NOTHING COMPARED: neither the recording nor the re-run has an MPC command (control never started)"
    else:
        verdict = "DIFFERENT: the re-run MPC's commands do not all equal the recorded ones"
    lines.append(f"  result: {verdict}")
    lines.append(f"  files: {result['out_dir']} (comparison.json, run.json, mpc.log, mpc.npz)")
    return "\n".join(lines)


# ====================================================================== the command
def run_replay(args) -> int:
    speed = 1.0 if args.speed is None else args.speed
    if args.rerun_node and args.speed is not None and args.speed != 1.0:
        raise ReplayUsageError(f"--speed {args.speed:g} with --rerun-node: the node runs on its own real-time "
                               "clock, so the recording plays at its original pace (--speed 1)")  # fmt: skip
    if args.save and not str(args.save).endswith(".rrd"):
        raise ReplayUsageError(f"--save {args.save}: the file name must end in .rrd")
    live = args.live
    if not (args.save or live or args.rerun_node):
        live = "auto"
    read_started = time.monotonic()
    loaded = load(args.recording)
    read_s = time.monotonic() - read_started
    if loaded.truncated:
        print(f"rt-target replay: warning: {loaded.path} is truncated (its writer did not finish it): "
              "playing the complete chunks that survived", file=sys.stderr)  # fmt: skip
    recording_dir = Path(args.recording).resolve().parent
    rerun_out = Path(args.out) if args.out else recording_dir / f"replay-{args.rerun_node or 'mpc'}"
    _check_writable(args.save, rerun_out if args.rerun_node else None)
    player = rec = viewer = None
    status = _status_line()
    try:
        if live or args.save:
            player = Player(loaded)
            rec, layout, viewer, url = _rerun_target(player, loaded, args.save, live, rerun_out if args.rerun_node else
                                                     Path(tempfile.gettempdir()))  # fmt: skip
            if url:
                print(f"rt-target replay: live view: {url}", file=sys.stderr, flush=True)
        if args.rerun_node:
            rerun = MpcRerun(loaded, rerun_out, realtime=False if args.no_realtime else None)
            on_step = None
            if player is not None:
                started = time.monotonic()

                def on_step():
                    player.advance_to(player.first_ns + (time.monotonic() - started) * 1e9)
                    player.layout.flush()

            comparison = rerun.run(on_step, status if sys.stderr.isatty() else None)
            status("")
            if player is not None:
                player.advance_to(float("inf"))
                player.layout.finish()
            result = comparison.result()
            (rerun_out / "comparison.json").write_text(json.dumps(result, indent=2) + "\n")
            print(json.dumps(result, indent=2) if args.json else comparison_table(result, loaded))
            code = 0 if result["equal"] else 1
        else:
            wall = play(player, speed)
            rate = f"{player.span_s / wall:.1f}x real time" if wall > 0 else "instant"
            target = " and ".join(x for x in (args.save and f"saved to {args.save}", live and "sent to the viewer") if x)
            print(f"rt-target replay: {player.rows} rows ({player.span_s:.2f} s of recording) played in {wall:.2f} s "
                  f"({rate}) after {read_s:.2f} s reading the file; {target}")  # fmt: skip
            code = 0
        if rec is not None:
            rec.flush(timeout_sec=10.0)
            rec.disconnect()
            rec = None
        if viewer is not None and viewer.mode == "serve" and sys.stdin.isatty() and sys.stdout.isatty():
            print("rt-target replay: playback done; the web viewer stays up until Ctrl-C", file=sys.stderr)
            try:
                while viewer.process.poll() is None:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
        return code
    finally:
        if rec is not None:
            rec.disconnect()
        if viewer is not None and viewer.mode == "serve":
            viewer.stop()


def _check_writable(save: str | None, out_dir: Path | None) -> None:
    """A file or folder we cannot write is the user's to fix: say so before anything runs."""
    if out_dir is not None:
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / ".write-test").touch()
            (out_dir / ".write-test").unlink()
        except OSError as exc:
            raise ReplayUsageError(f"--out {out_dir}: cannot write there ({exc.strerror or exc})") from None
    if save:
        try:
            Path(save).parent.mkdir(parents=True, exist_ok=True)
            with open(save, "ab"):
                pass
        except OSError as exc:
            raise ReplayUsageError(f"--save {save}: cannot write there ({exc.strerror or exc})") from None


def _status_line():
    def show(text: str) -> None:
        if sys.stderr.isatty():
            sys.stderr.write("\r\033[K" + (f"rt-target replay: {text}" if text else ""))
            sys.stderr.flush()

    return show
