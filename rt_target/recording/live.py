"""Live Rerun view of a run, fed by the recorder process, and the entity layout it shares with `replay`.

`RerunLayout` turns the nodes' per-step columns into Rerun entities and sends them in
batches (`send_columns`, every `FLUSH_S`), so its cost stays a few hundred microseconds
per batch instead of ~34 us per logged value (docs/recording.md). `LiveView`
starts the viewer (a native one, or a web viewer served on loopback) and owns its process.

Entities (timeline `sim_time`: tick x the clock task's period, so live, replayed and
lockstep runs line up):
  the clock task's signals      what its class's `live_series` names (the plant: outputs/p,
                                outputs/beta with their references, outputs/phi (bank),
                                outputs/r (yaw rate), actuators/da and /dr)
  timing/<task>/tet             TET per step (us), for every task of the graph; the clock
                                task's as the largest TET of each 10 ticks (so no spike is
                                hidden); the period is in the view's title
  timing/<task>/response        end - release per step (us), what decides a miss (every task
                                but the clock task, whose TET peaks show it)
  timing/<task>/misses          a point at each deadline miss (at its TET) or skipped step
  phase                         training / validation / control, as state changes
  world/aircraft, world/trail   the 3-D view, where the clock task's class has `live_pose`
  model/discovered, model/truth each published model's eigenvalues (continuous, 1/s) against
                                the clock task's `linearization`
  events                        misses, fallbacks, models, gaps, launcher events, as a text log
                                (figures to 4 significant digits, tables as JSON)
The clock task's signals are decimated to every 10th tick (100 Hz for the 1 kHz plant: the
actuators' fastest mode, ~12 Hz, and the outputs are well resolved).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rt_target.core.flight import PHASE_NAMES

FLUSH_S = 0.1  # send what has been gathered at most this often
CLOCK_DECIMATION = 10  # clock ticks per logged sample
TRAIL_EVERY, TRAIL_POINTS = 10, 20_000  # the trail: every 10th sample (10 Hz), the last 33 min of flight
VELOCITY_ARROW_M = 15.0  # the air velocity's arrow in the 3-D view, a fuselage and a bit long
MODES = ("auto", "spawn", "serve")
START_TIMEOUT_S = 15.0
STOP_TIMEOUT_S = 3.0
DEG = 180.0 / np.pi

_WARN_KINDS = {"qp_fallback", "gap", "node_failed", "killed", "dropped_message", "identification_refused",
               "stop_requested", "rejected_command", "reversion", "departure", "recorder_lost"}  # fmt: skip
_WARN_PREFIXES = ("missing_", "late_")  # an input that did not come, or came late
_BLUE, _RED, _ORANGE, _GREY = [31, 119, 180], [214, 39, 40], [255, 127, 14], [150, 150, 150]


def _warns(kind: str) -> bool:
    return kind in _WARN_KINDS or kind.startswith(_WARN_PREFIXES) or kind.endswith("_late")


def _readable(value) -> str:
    """An event's detail as a person reads it: 4 significant digits, tables as JSON."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(_rounded(value), default=str)
    return str(value)


def _rounded(o):
    if isinstance(o, float):
        return float(f"{o:.4g}")
    if isinstance(o, dict):
        return {k: _rounded(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_rounded(v) for v in o]
    return o


def _framed(rrb, end_s: float) -> dict:
    """A time-series view's data and x axis, 0 to `end_s` of sim_time (the axis's range
    where this Rerun can set it: from 0.4x; before, the data range alone)."""
    start, end = rrb.TimeRangeBoundary.absolute(seconds=0.0), rrb.TimeRangeBoundary.absolute(seconds=float(end_s))
    frame = {"time_ranges": [rrb.VisibleTimeRange("sim_time", start=start, end=end)]}
    try:
        frame["axis_x"] = rrb.TimeAxis(view_range=rrb.TimeRange(start=start, end=end))
    except (AttributeError, TypeError):
        pass
    return frame


def _chase_camera(rrb) -> dict:
    """The 3-D view's eye behind, above and to the right of the aircraft, in its own axes
    (forward, right, down: up is -z): the airframe fills the view as it banks and turns."""
    try:
        return {"eye_controls": rrb.EyeControls3D(position=[-32.0, 12.0, -10.0], look_target=[0.0, 0.0, 0.0],
                                                  eye_up=[0.0, 0.0, -1.0])}  # fmt: skip
    except (AttributeError, TypeError):  # an older Rerun without these controls: its own framing
        return {}


def continuous_eigenvalues(A, dt_s: float = 0.0) -> np.ndarray:
    """(n, 2) real and imaginary parts (1/s) of a continuous A's eigenvalues, or of a
    discrete A's (dt_s > 0) mapped back by ln(z) / dt."""
    eig = np.linalg.eigvals(np.asarray(A, dtype=float)).astype(complex)
    if dt_s > 0:
        eig = np.log(eig) / dt_s
    return np.column_stack([eig.real, eig.imag])


class LiveViewError(RuntimeError):
    """The viewer could not be started; the message says why."""


# ====================================================================== layout
class RerunLayout:
    """Buffers per-step signals and sends them to a Rerun recording stream in batches.

    `clock`: the clock task's name; `clock_cls`: its class (its `live_series` and
    `live_values`); `periods_ns`: task -> period, in the order the views show them."""

    def __init__(self, rec, dt_s: float, periods_ns: dict[str, int], clock: str, clock_cls):
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.dt_s = dt_s
        self.periods_ns = periods_ns
        self.clock = clock
        self.series = getattr(clock_cls, "live_series", {})
        self.values_of = getattr(clock_cls, "live_values", None)
        self.clock_cls = clock_cls
        self._models: list[tuple[float, np.ndarray]] = []
        pose = getattr(clock_cls, "live_pose", None)  # a 3-D view of the clock task's (the aircraft)
        self.pose = pose(dt_s) if pose is not None else None
        self.airframe = clock_cls.live_airframe() if pose is not None else []
        self._poses: list[tuple[np.ndarray, dict]] = []
        self._trail: list = []
        self.tasks = list(periods_ns)
        self._buffers: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._texts: list[tuple[float, str, str]] = []
        self._phases: list[tuple[float, str]] = []
        self._last_phase = None
        self._clock_tet_window: tuple[int, float] | None = None  # (window start tick, max TET so far)
        self.last_sim_s = 0.0
        self._last_flush = time.monotonic()
        self.flush_count = 0
        self.flush_cpu_s = 0.0  # CPU time spent in this object's sends (thread time)
        self.samples_sent = 0
        self._static()

    # ---------------------------------------------------------- static parts
    def _static(self) -> None:
        rr, rec = self.rr, self.rec
        truth = getattr(self.clock_cls, "linearization", None)
        if truth is not None:  # the eigenvalues a discovered model is judged against
            rec.log("model/truth", rr.Points2D(continuous_eigenvalues(truth().A), colors=[_GREY], radii=[0.05]),
                    static=True)  # fmt: skip
        if self.pose is not None:
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)  # north, east, down
            rec.log("world/aircraft/airframe", rr.LineStrips3D(self.airframe, colors=[_BLUE], radii=[0.15]), static=True)
        for entity, (_title, names, colors) in self.series.items():
            rec.log(entity, rr.SeriesLines(names=names, colors=colors, widths=[1.5] * len(names)), static=True)
        for task in self.tasks:
            label = f"TET, max per {CLOCK_DECIMATION} ticks (us)" if task == self.clock else "TET (us)"
            rec.log(f"timing/{task}/tet", rr.SeriesLines(names=[label], colors=[_BLUE]), static=True)
            rec.log(f"timing/{task}/response", rr.SeriesLines(names=["response: end - release (us)"], colors=[_ORANGE],
                                                              widths=[1.0]), static=True)  # fmt: skip
            marker = rr.SeriesPoints(names=["deadline miss"], colors=[_RED], markers=["cross"], marker_sizes=[4.0])
            rec.log(f"timing/{task}/misses", marker, static=True)

    @staticmethod
    def blueprint(tasks, clock_cls, end_s: float | None = None, periods: dict | None = None):
        """The views; `end_s`: the run's length, which frames every plot's time axis (else
        a launcher event after the flight stretches it)."""
        import rerun.blueprint as rrb

        frame = _framed(rrb, end_s) if end_s else {}
        series = [rrb.TimeSeriesView(origin=entity, name=title, **frame)
                  for entity, (title, _n, _c) in getattr(clock_cls, "live_series", {}).items()]  # fmt: skip
        rows = [rrb.Horizontal(*series[i:i + 2]) for i in range(0, len(series), 2)]
        if hasattr(clock_cls, "live_pose"):  # the camera rides with the aircraft: its frame is the view's origin
            aircraft = rrb.Spatial3DView(origin="world/aircraft", contents=["/world/**"], name="aircraft and its trail",
                                         **_chase_camera(rrb))  # fmt: skip
            rows = [rrb.Horizontal(aircraft, rrb.Vertical(*rows[:2]), column_shares=[1, 2]), *rows[2:]]
        # No period line: on an axis up to the period a 12 us TET lies on the zero line. The
        # axis fits the TET; the title gives the period; a miss is a red cross.
        tet_views = [rrb.TimeSeriesView(origin=f"timing/{t}", name=f"TET and response {t} (us); period "
                                        f"{(periods or {}).get(t, 0) / 1e3:g} us, misses red", **frame)
                     for t in tasks]  # fmt: skip
        bottom = [rrb.StateTimelineView(origin="phase", name="phase"), rrb.TextLogView(origin="events", name="events")]
        shares = [1, 2]
        if hasattr(clock_cls, "linearization"):
            bottom.append(rrb.Spatial2DView(origin="model", name="eigenvalues (1/s): discovered (blue), true (grey)"))
            shares.append(1)
        return rrb.Blueprint(
            rrb.Vertical(
                *rows,
                rrb.Horizontal(*tet_views),
                rrb.Horizontal(*bottom, column_shares=shares),
                row_shares=[3] * (len(rows) + 1) + [2],
            ),
            collapse_panels=True,
        )  # fmt: skip

    # ---------------------------------------------------------- input
    def _add(self, entity: str, t_s: np.ndarray, values: np.ndarray) -> None:
        if t_s.size:
            self._buffers.setdefault(entity, []).append((t_s, values))

    def clock_rows(self, rows: dict) -> None:
        """Consecutive ticks of the clock task's columns (its class's record columns, with a
        `step` column): its phase changes, and its signals every CLOCK_DECIMATION ticks."""
        ticks = np.asarray(rows["step"])
        if ticks.size == 0:
            return
        if "phase" in rows:
            phase = np.asarray(rows["phase"])
            changes = np.flatnonzero(np.diff(phase, prepend=-1 if self._last_phase is None else self._last_phase))
            for i in changes:
                self._phases.append((float(ticks[i]) * self.dt_s, PHASE_NAMES[int(phase[i])]))
            self._last_phase = int(phase[-1])
        keep = ticks % CLOCK_DECIMATION == 0
        if self.values_of is not None and keep.any():
            t_s = ticks[keep] * self.dt_s
            kept = {k: np.asarray(v)[keep] for k, v in rows.items()}
            for entity, values in self.values_of(kept).items():
                self._add(entity, t_s, values)
            if self.pose is not None:
                self._poses.append((t_s, self.pose.update(kept)))
        self.last_sim_s = max(self.last_sim_s, float(ticks[-1]) * self.dt_s)

    def timing(self, task: str, steps, release_ns, start_ns, end_ns, ran=None) -> None:
        """Per-step timing of a task; `ran` False marks a skipped step (a miss with no TET)."""
        if task not in self.periods_ns:
            return
        steps = np.asarray(steps)
        if steps.size == 0:
            return
        period_ns = self.periods_ns[task]
        ran = np.ones(steps.size, dtype=bool) if ran is None else np.asarray(ran, dtype=bool)
        release_ns, start_ns, end_ns = (np.asarray(a, dtype=np.int64) for a in (release_ns, start_ns, end_ns))
        tet_us = (end_ns - start_ns) / 1e3
        step_s = period_ns / 1e9
        period_us = period_ns / 1e3
        missed = (end_ns > release_ns + period_ns) & ran
        if missed.any() or (~ran).any():
            bad = missed | ~ran
            self._add(f"timing/{task}/misses", steps[bad] * step_s, np.where(ran[bad], tet_us[bad], period_us)[:, None])
        if task == self.clock:
            t_s, tet = self._clock_windows(steps[ran], tet_us[ran])
        else:
            t_s, tet = steps[ran] * step_s, tet_us[ran]
            # What decides a miss: the step's end against its release (the clock task's
            # would be 1000 points a second; its TET peaks above show it).
            self._add(f"timing/{task}/response", t_s, ((end_ns[ran] - release_ns[ran]) / 1e3)[:, None])
        self._add(f"timing/{task}/tet", t_s, np.asarray(tet, dtype=float)[:, None])

    def _clock_windows(self, ticks: np.ndarray, tet_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The largest TET of each window of CLOCK_DECIMATION ticks, logged at its first tick
        once the window is complete (a window a batch ends inside waits for the next batch)."""
        out_t, out_v = [], []
        if ticks.size == 0:
            return np.zeros(0), np.zeros(0)
        windows = ticks // CLOCK_DECIMATION
        bounds = np.flatnonzero(np.diff(windows)) + 1
        starts = np.concatenate([[0], bounds])
        ends = np.concatenate([bounds, [ticks.size]])
        for a, b in zip(starts.tolist(), ends.tolist()):
            w, peak = int(windows[a]), float(tet_us[a:b].max())
            if self._clock_tet_window is not None:
                pw, pmax = self._clock_tet_window
                if pw == w:
                    peak = max(peak, pmax)
                else:
                    out_t.append(pw * CLOCK_DECIMATION * self.dt_s)
                    out_v.append(pmax)
            self._clock_tet_window = (w, peak)
        if ticks[-1] % CLOCK_DECIMATION == CLOCK_DECIMATION - 1:  # the last window is complete
            w, peak = self._clock_tet_window
            out_t.append(w * CLOCK_DECIMATION * self.dt_s)
            out_v.append(peak)
            self._clock_tet_window = None
        return np.array(out_t), np.array(out_v)

    def model(self, effective_tick: int, A_d, dt_s: float) -> None:
        """A published model: its eigenvalues in the continuous plane, from when it acts."""
        if dt_s > 0:
            self._models.append((effective_tick * self.dt_s, continuous_eigenvalues(np.asarray(A_d, dtype=float), dt_s)))

    def event(self, event: dict, t_s: float | None = None) -> None:
        """An event; placed at its tick, else at `t_s`, else at the latest simulated time seen."""
        kind = str(event.get("kind", event.get("event", "note")))
        if kind == "phase":
            return  # shown in the phase view, from the clock task's own phase column
        node = event.get("node", "launcher")
        tick = int(event.get("tick", -1))
        if tick >= 0:
            t_s = tick * self.dt_s
        elif t_s is None:
            t_s = self.last_sim_s
        detail = ", ".join(f"{k}={_readable(v)}" for k, v in event.items()
                           if k not in ("node", "kind", "tick", "t_s", "event"))  # fmt: skip
        text = f"{node}: {kind}" + (f" ({detail})" if detail else "") + (f" at tick {tick}" if tick >= 0 else "")
        self._texts.append((t_s, text, "WARN" if _warns(kind) else "INFO"))

    # ---------------------------------------------------------- output
    def due(self) -> bool:
        return time.monotonic() - self._last_flush >= FLUSH_S

    def flush(self, force: bool = False) -> None:
        """Send everything gathered, if FLUSH_S has passed since the last send (or `force`)."""
        if not force and not self.due():
            return
        cpu0 = time.thread_time()
        rr, rec = self.rr, self.rec
        for entity, parts in self._buffers.items():
            t_s = np.concatenate([p[0] for p in parts])
            values = np.concatenate([p[1] for p in parts])
            width = values.shape[1]
            rr.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=t_s)],
                            columns=rr.Scalars.columns(scalars=values.ravel()).partition([width] * t_s.size),
                            recording=rec)  # fmt: skip
            self.samples_sent += values.size
        self._buffers.clear()
        if self._texts:
            t, text, level = zip(*self._texts)
            rr.send_columns("events", indexes=[rr.TimeColumn("sim_time", duration=list(t))],
                            columns=rr.TextLog.columns(text=list(text), level=list(level)), recording=rec)  # fmt: skip
            self._texts.clear()
        if self._poses:
            self._send_poses()
        if self._models:
            t, points = zip(*self._models)
            positions = np.concatenate(points)
            rr.send_columns("model/discovered", indexes=[rr.TimeColumn("sim_time", duration=list(t))],
                            columns=rr.Points2D.columns(positions=positions, colors=[_BLUE] * len(positions),
                                                        radii=[0.025] * len(positions)).partition(
                                [len(p) for p in points]), recording=rec)  # fmt: skip
            self._models.clear()
        if self._phases:
            t, names = zip(*self._phases)
            rr.send_columns("phase", indexes=[rr.TimeColumn("sim_time", duration=list(t))],
                            columns=rr.StateChange.columns(state=list(names)), recording=rec)  # fmt: skip
            self._phases.clear()
        self._last_flush = time.monotonic()
        self.flush_count += 1
        self.flush_cpu_s += time.thread_time() - cpu0

    def _send_poses(self) -> None:
        """The aircraft's pose (its frame moves: the airframe and the velocity arrow with
        it), the air velocity against the body axes (the sideslip), and the trail."""
        rr, rec = self.rr, self.rec
        t_s = np.concatenate([t for t, _ in self._poses])
        pose = {k: np.concatenate([p[k] for _, p in self._poses]) for k in self._poses[0][1]}
        time = [rr.TimeColumn("sim_time", duration=t_s)]
        rr.send_columns("world/aircraft", indexes=time,
                        columns=rr.Transform3D.columns(translation=pose["position"], quaternion=pose["quaternion"]),
                        recording=rec)  # fmt: skip
        rr.send_columns("world/aircraft/velocity", indexes=time,
                        columns=rr.Arrows3D.columns(vectors=pose["velocity_body"] * VELOCITY_ARROW_M).partition(
                            [1] * t_s.size), recording=rec)  # fmt: skip
        # The trail so far, as one strip at the latest time (latest-at shows the path up
        # to the time looked at), TRAIL_EVERY samples apart, the last TRAIL_POINTS of them.
        self._trail.extend(pose["position"][:: TRAIL_EVERY].tolist())
        del self._trail[:-TRAIL_POINTS]
        rr.send_columns("world/trail", indexes=[rr.TimeColumn("sim_time", duration=[float(t_s[-1])])],
                        columns=rr.LineStrips3D.columns(strips=[np.asarray(self._trail)]).partition([1]),
                        recording=rec)  # fmt: skip
        self._poses.clear()

    def finish(self) -> None:
        """Send the last partial TET window of the clock task and everything still buffered."""
        if self._clock_tet_window is not None:
            w, peak = self._clock_tet_window
            self._add(f"timing/{self.clock}/tet", np.array([w * CLOCK_DECIMATION * self.dt_s]), np.array([[peak]]))
            self._clock_tet_window = None
        self.flush(force=True)


def scenario_periods(scenario, tasks=None) -> dict[str, int]:
    """task -> period (ns) of `tasks` (default: the graph's active tasks), the clock task first."""
    graph = scenario.graph
    tick_ns = 1_000_000_000 // scenario.tick_hz
    names = list(tasks) if tasks is not None else list(graph.active_names)
    names.sort(key=lambda n: n != graph.clock.name)
    return {name: tick_ns * graph[name].period_ticks for name in names}


# ====================================================================== viewer process
def rerun_binary() -> list[str]:
    """The rerun viewer binary itself (the `rerun` console script is a Python wrapper that
    runs it as a child, which a signal to the wrapper can leave behind)."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return [override]
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.exists():
            return [str(binary)]
    except ImportError:
        pass
    return [str(Path(sys.executable).with_name("rerun"))]


def free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


try:
    _LIBC = ctypes.CDLL(None, use_errno=True)  # loaded here: the child below must not dlopen
except OSError:  # pragma: no cover
    _LIBC = None


def _die_with_parent() -> None:
    """Runs in the child between fork and exec: SIGTERM it when its parent dies."""
    if _LIBC is not None:
        _LIBC.prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


def _children(pid: int) -> list[int]:
    """Every descendant of `pid` (from /proc)."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        parents.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


class ViewerProcess:
    """A rerun viewer or server we started: its PID, its ports, and how to end it."""

    def __init__(self, args: list[str], grpc_port: int, log_path: Path | None, die_with_parent: bool):
        self.args = args
        self.grpc_port = grpc_port
        self.mode = None  # "serve" or "spawn", set by start_viewer
        self.log_path = log_path
        log = open(log_path, "ab") if log_path else subprocess.DEVNULL
        self.process = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True,
            preexec_fn=_die_with_parent if die_with_parent else None,
        )  # fmt: skip
        if log_path:
            log.close()
        self.pid = self.process.pid

    def wait_listening(self, timeout_s: float = START_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not _listening(self.grpc_port):
            code = self.process.poll()
            if code is not None:
                reason = _last_line(self.log_path)
                raise LiveViewError(f"the rerun viewer exited at once (status {code})" + (f": {reason}" if reason else ""))
            if time.monotonic() > deadline:
                self.stop()
                raise LiveViewError(f"the rerun viewer did not listen on 127.0.0.1:{self.grpc_port} "
                                    f"within {timeout_s:.0f} s")  # fmt: skip
            time.sleep(0.05)

    def stop(self) -> None:
        """SIGTERM to the process and its descendants, by PID; SIGKILL after STOP_TIMEOUT_S."""
        if self.process.poll() is not None:
            return
        family = [self.pid, *_children(self.pid)]
        for pid in family:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        try:
            self.process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        for pid in family[1:]:  # a descendant that outlived its parent's SIGTERM
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _last_line(path: Path | None) -> str:
    """The viewer's last log line, without its timestamp and colours."""
    import re

    try:
        lines = [line for line in Path(path).read_text(errors="replace").splitlines() if line.strip()]
    except (OSError, TypeError):
        return ""
    return re.sub(r"\x1b\[[0-9;]*m", "", lines[-1]).strip()[:300] if lines else ""


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def start_viewer(mode: str, log_path: Path | None = None) -> tuple[ViewerProcess, str | None]:
    """Start a viewer bound to loopback: (process, URL for a browser, or None for a native one).

    serve: `rerun --serve-web --bind 127.0.0.1 --port P --web-viewer-port W` (the Python
    API's serve functions bind 0.0.0.0); ended by `stop()`, and by the kernel if we die.
    spawn: a native viewer with its gRPC server on 127.0.0.1:P; it stays open for the user.
    """
    if mode == "auto":
        mode = "spawn" if has_display() else "serve"
    binary = rerun_binary()
    grpc_port = free_loopback_port()
    if mode == "serve":
        for attempt in range(3):  # a free port can be taken before the server binds it
            web_port = free_loopback_port()
            args = [*binary, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                    "--web-viewer-port", str(web_port)]  # fmt: skip
            viewer = ViewerProcess(args, grpc_port, log_path, die_with_parent=True)
            viewer.mode = "serve"
            try:
                viewer.wait_listening()
                break
            except LiveViewError:
                if attempt == 2:
                    raise
                grpc_port = free_loopback_port()
        deadline = time.monotonic() + START_TIMEOUT_S
        while not _listening(web_port) and time.monotonic() < deadline:
            time.sleep(0.05)
        proxy = f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"
        return viewer, f"http://127.0.0.1:{web_port}/?url={proxy}"
    if mode == "spawn":
        args = [*binary, "--bind", "127.0.0.1", "--port", str(grpc_port), "--expect-data-soon"]
        viewer = ViewerProcess(args, grpc_port, log_path, die_with_parent=False)
        viewer.mode = "spawn"
        viewer.wait_listening()
        return viewer, None
    raise ValueError(f"live view mode {mode!r}: must be one of {', '.join(MODES)}")


# ====================================================================== live view
class LiveView:
    """The recorder's live view: `on_rows(node, columns)` and `on_event(event)` gather,
    `flush()` sends at most every FLUSH_S, `close()` sends the rest and ends the server.

    mode "auto" spawns a native viewer when a display is available (DISPLAY or
    WAYLAND_DISPLAY), else serves a web viewer; "spawn" and "serve" force one. `url` is the
    web viewer's address in serve mode (the launcher prints it), None for a native viewer.
    In spawn mode the viewer window stays open after the run, for the user to close."""

    def __init__(self, mode: str, scenario, run_dir: Path, *, tasks=None, recording_id: str | None = None,
                 application_id: str = "rt_target"):  # fmt: skip
        import rerun as rr

        if mode not in MODES:
            raise ValueError(f"live view mode {mode!r}: must be one of {', '.join(MODES)}")
        self.requested_mode = mode
        run_dir = Path(run_dir)
        log_path = run_dir / "rerun.log"
        try:
            self.viewer, self.url = start_viewer(mode, log_path)
        except LiveViewError as exc:
            if self.requested_mode == "serve" or (mode == "auto" and not has_display()):
                raise
            # no usable display after all: a web viewer is the next best thing (its URL is printed)
            print(f"[live] the native viewer did not start ({exc}); serving a web viewer instead", file=sys.stderr)
            self.viewer, self.url = start_viewer("serve", log_path)
        self.mode = "serve" if self.url else "spawn"
        graph = scenario.graph
        self.clock = graph.clock.name
        clock_cls = graph.task_class(self.clock)
        self.periods_ns = scenario_periods(scenario, tasks)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id or run_dir.name)
        self.rec.connect_grpc(f"rerun+http://127.0.0.1:{self.viewer.grpc_port}/proxy",
                              default_blueprint=RerunLayout.blueprint(list(self.periods_ns), clock_cls,
                                                                      scenario.phases.end_s, self.periods_ns))  # fmt: skip
        self.layout = RerunLayout(self.rec, scenario.tick_s, self.periods_ns, self.clock, clock_cls)
        self.closed = False
        self._cpu_start = time.process_time()

    @property
    def server_pid(self) -> int:
        return self.viewer.pid

    def on_rows(self, node: str, columns: dict) -> None:
        """A node's columns (rt_target.runtime.records: the clock task's, or a task's batch), with `step`."""
        if node == self.clock:
            self.layout.clock_rows(columns)
        self.layout.timing(node, columns["step"], columns["release_ns"], columns["start_ns"], columns["end_ns"],
                           columns.get("ran"))  # fmt: skip

    def on_event(self, event: dict) -> None:
        self.layout.event(event)

    def on_model(self, effective_tick: int, A_d, dt_s: float) -> None:
        self.layout.model(effective_tick, A_d, dt_s)

    def flush(self) -> None:
        self.layout.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.layout.finish()
            self.rec.flush(timeout_sec=5.0)
            self.rec.disconnect()
        finally:
            if self.mode == "serve":
                self.viewer.stop()
        used = self.layout.flush_cpu_s
        print(f"[live] {self.layout.flush_count} sends, {self.layout.samples_sent} values, "
              f"{used * 1e3:.1f} ms CPU in sends (this thread)", file=sys.stderr)  # fmt: skip
