"""Live Rerun view of a run, fed by the recorder process, and the entity layout it shares with `replay`.

`RerunLayout` turns the nodes' per-step columns into Rerun entities and sends them in
batches (`send_columns`, every `FLUSH_S`), so its cost stays a few hundred microseconds
per batch instead of ~34 us per logged value (docs/recording.md). `LiveView`
starts the viewer (a native one, or a web viewer served on loopback) and owns its process.

Entities (timeline `sim_time`: tick x the clock task's period, so live, replayed and
lockstep runs line up). Timing is drawn as a fraction of the task's period, on a log10
axis (this Rerun's plots have no log scale, so the values are log10 of the fraction):
the period is 0, a step that ended above it missed its deadline.
  the clock task's signals      what its class's `live_series` names (the plant: outputs/p,
                                outputs/beta with their references, outputs/phi (bank),
                                outputs/r (yaw rate), actuators/da and /dr)
  timing/<task>/fraction        per step, for every task of the graph: log10(TET / period),
                                log10((end - release) / period) (what decides a miss), and
                                the period (0) as a line; the clock task's as the largest
                                of each 10 ms (so no spike is hidden)
  timing/<task>/misses          a cross at each deadline miss (at its response) or skipped
                                step (on the period line), whose it was not known
  timing/<task>/misses_ours,    the same, told apart when the layout is given the run's
  timing/<task>/misses_machine  attribution (replay of a run with cyclictest beside it)
  timing/<task>/histogram/tet,  the steps so far by log10(TET / period) and by
    .../response, .../period    log10(response / period), in bins a fifth of a decade
                                wide, height log10(1 + steps), every HIST_EVERY_S; a bar
                                at 0 marks the period
  phase                         training / validation / control, as state changes
  world/aircraft, world/trail   the 3-D view, where the clock task's class has `live_pose`
  model/discovered, model/truth each published model's eigenvalues (continuous, 1/s) against
                                the clock task's `linearization`
  events                        misses, fallbacks, models, gaps, launcher events, as a text log
                                (figures to 4 significant digits, tables as JSON)
The clock task's signals are decimated to one sample per 10 ms of flight (every 10th tick
of the 1 kHz plant: the
actuators' fastest mode, ~12 Hz, and the outputs are well resolved).
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rt_target.core.flight import PHASE_NAMES
from rt_target.recording.cpu_timeline import CpuTimeline
from rt_target.recording.event_text import event_kind, event_line, warns

FLUSH_S = 0.1  # send what has been gathered at most this often
VIEW_SAMPLE_S = 0.01  # the clock task's signals shown every 10 ms of flight, whatever its rate


def view_decimation(tick_s: float) -> int:
    """Clock ticks per shown sample: VIEW_SAMPLE_S of flight (10 ticks of a 1 kHz clock)."""
    return max(1, round(VIEW_SAMPLE_S / tick_s))
TRAIL_EVERY, TRAIL_POINTS = 10, 20_000  # the trail: every 10th sample (10 Hz), the last 33 min of flight
VELOCITY_ARROW_M = 15.0  # the air velocity's arrow in the 3-D view, a fuselage and a bit long
MODES = ("auto", "spawn", "serve")
START_TIMEOUT_S = 15.0
STOP_TIMEOUT_S = 3.0
DEG = 180.0 / np.pi

_BLUE, _RED, _ORANGE, _GREY = [31, 119, 180], [214, 39, 40], [255, 127, 14], [150, 150, 150]
_GREEN = [44, 160, 44]

# Timing as a fraction of the task's period, on a log10 axis: "how close to the deadline"
# reads the same for a 1 ms and a 100 ms task, and a 12 us TET stays off the zero line of
# an axis that must also reach the period. A fraction under FRACTION_FLOOR (a TET of 0)
# is drawn at log10(FRACTION_FLOOR).
FRACTION_FLOOR = 1e-5
# The histograms' bins over log10(fraction), HIST_PER_DECADE to a decade from 1e-4 to 100
# periods (values outside count in the end bins). A bin is (low, high], so a step that
# ends exactly at its deadline (not a miss) counts below the period, and every bin above
# it holds misses only.
HIST_DECADES, HIST_PER_DECADE = (-4, 2), 5
HIST_EDGES = np.arange(HIST_DECADES[0] * HIST_PER_DECADE, HIST_DECADES[1] * HIST_PER_DECADE + 1) / HIST_PER_DECADE
HIST_BINS = HIST_EDGES.size - 1
HIST_CENTRES = (HIST_EDGES[:-1] + HIST_EDGES[1:]) / 2
_HIST_BAR = 0.45 / HIST_PER_DECADE  # a TET bar and a response bar side by side in each bin
_PERIOD_BAR = 0.06 / HIST_PER_DECADE  # the period's marker, in the gap between the bins either side of it
# A task's histograms are sent once per HIST_EVERY_S of simulated time (and at the end): one
# costs ~0.7 ms to send (this Rerun encodes a tensor in Python), ten times a second for three
# tasks would triple the view's cost. Their styling and bins are sent once, static.
HIST_EVERY_S = 1.0


def log_fraction(fraction) -> np.ndarray:
    """log10 of a fraction of the period, floored at FRACTION_FLOOR."""
    return np.log10(np.maximum(np.asarray(fraction, dtype=float), FRACTION_FLOOR))


def histogram_bins(fraction) -> np.ndarray:
    """Each fraction's bin: k for (HIST_EDGES[k], HIST_EDGES[k + 1]] of its log10."""
    k = np.ceil((log_fraction(fraction) - HIST_DECADES[0]) * HIST_PER_DECADE).astype(np.int64) - 1
    return np.clip(k, 0, HIST_BINS - 1)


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
    `live_values`); `periods_ns`: task -> period, in the order the views show them;
    `attribution`: task -> the first steps of its miss episodes that were ours, every other
    episode of that task the machine's (known after a run with cyclictest beside it; a
    task not in it has its misses marked as misses)."""

    def __init__(self, rec, dt_s: float, periods_ns: dict[str, int], clock: str, clock_cls,
                 attribution: dict | None = None, cpus: dict | None = None):  # fmt: skip
        """`cpus`: task -> its CPU, for the per-core timeline (rt_target.recording.cpu_timeline)."""
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.dt_s = dt_s
        self.decimation = view_decimation(dt_s)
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
        self._clock_window: tuple[int, np.ndarray] | None = None  # (window, its largest fractions so far)
        self.attribution = {task: np.unique(np.asarray(list(firsts), dtype=np.int64))
                            for task, firsts in (attribution or {}).items()}  # fmt: skip
        self._episodes: dict[str, tuple[int, int]] = {}  # task -> (first, last step) of its latest miss episode
        self._hist: dict[str, np.ndarray] = {}  # task -> (2, HIST_BINS) steps so far: by TET, by response
        self._hist_due: dict[str, float] = {}  # task -> the time of its latest step not yet sent
        self._hist_sent: dict[str, tuple[float, float]] = {}  # task -> (when last sent, the period marker's height)
        self.last_sim_s = 0.0
        self._last_flush = time.monotonic()
        self.flush_count = 0
        self.flush_cpu_s = 0.0  # CPU time spent in this object's sends (thread time)
        self.samples_sent = 0
        self.timeline = CpuTimeline(cpus or {}, periods_ns, clock, attribution)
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
        self.timeline.log_static(rr, rec)
        for task in self.tasks:
            # One entity of three series, so one send a flush: TET, response, and the period (0).
            peak = f", max per {VIEW_SAMPLE_S * 1e3:g} ms" if task == self.clock else ""
            names = [f"log10(TET / period){peak}", f"log10((end - release) / period){peak}", "period"]
            rec.log(f"timing/{task}/fraction", rr.SeriesLines(names=names, colors=[_BLUE, _ORANGE, _GREEN],
                                                              widths=[1.5, 1.0, 1.5]), static=True)  # fmt: skip
            misses = {"misses": ("deadline miss", _RED)}
            if task in self.attribution:
                misses = {"misses_ours": ("deadline miss: ours", _RED),
                          "misses_machine": ("deadline miss: the machine's (cyclictest stalled)", _GREY)}  # fmt: skip
            for entity, (name, color) in misses.items():
                marker = rr.SeriesPoints(names=[name], colors=[color], markers=["cross"], marker_sizes=[4.0])
                rec.log(f"timing/{task}/{entity}", marker, static=True)
            for name, abscissa, width, color in (("tet", HIST_CENTRES - _HIST_BAR / 2, _HIST_BAR, _BLUE),
                                                 ("response", HIST_CENTRES + _HIST_BAR / 2, _HIST_BAR, _ORANGE),
                                                 ("period", np.zeros(1), _PERIOD_BAR, _GREEN)):  # fmt: skip
                rec.log(f"timing/{task}/histogram/{name}", self._bar_style(abscissa, width, color), static=True)

    def _bar_style(self, abscissa: np.ndarray, width: float, color) -> list:
        """A bar chart's bins and colour, all but its values (BarChart() wants values)."""
        rr, bar = self.rr, self.rr.BarChart
        return [rr.components.TensorDataBatch(rr.TensorData(array=np.asarray(abscissa, dtype=float)))
                .described(bar.descriptor_abscissa()),
                rr.components.LengthBatch(np.full(abscissa.size, width, dtype=np.float32))
                .described(bar.descriptor_widths()),
                rr.components.ColorBatch([color]).described(bar.descriptor_color())]  # fmt: skip

    @staticmethod
    def blueprint(tasks, clock_cls, end_s: float | None = None, periods: dict | None = None,
                  attributed: bool = False, cpus: dict | None = None):  # fmt: skip
        """The views; `end_s`: the run's length, which frames every plot's time axis (else
        a launcher event after the flight stretches it); `attributed`: the misses are told
        the machine's or ours; `cpus`: task -> CPU, for a per-core timeline view per CPU."""
        import rerun.blueprint as rrb

        frame = _framed(rrb, end_s) if end_s else {}
        series = [rrb.TimeSeriesView(origin=entity, name=title, **frame)
                  for entity, (title, _n, _c) in getattr(clock_cls, "live_series", {}).items()]  # fmt: skip
        rows = [rrb.Horizontal(*series[i:i + 2]) for i in range(0, len(series), 2)]
        if hasattr(clock_cls, "live_pose"):  # the camera rides with the aircraft: its frame is the view's origin
            aircraft = rrb.Spatial3DView(origin="world/aircraft", contents=["/world/**"], name="aircraft and its trail",
                                         **_chase_camera(rrb))  # fmt: skip
            rows = [rrb.Horizontal(aircraft, rrb.Vertical(*rows[:2]), column_shares=[1, 2]), *rows[2:]]
        misses = "misses: ours red, the machine's grey" if attributed else "misses red"
        tet_views = [rrb.TimeSeriesView(origin=f"timing/{t}", contents=["$origin/**", "- $origin/histogram/**"],
                                        name=f"{t}: log10 of TET (blue), response (orange) / period "
                                             f"({(periods or {}).get(t, 0) / 1e3:g} us, at 0, green); {misses}",
                                        **frame)
                     for t in tasks]  # fmt: skip
        histograms = [rrb.BarChartView(origin=f"timing/{t}/histogram",
                                       name=f"{t}: steps so far by log10 of TET (blue), response (orange) / "
                                            "period, 5 bins a decade; period at 0 (green); height log10(1 + steps)")
                      for t in tasks]  # fmt: skip
        bottom = [rrb.StateTimelineView(origin="phase", name="phase"), rrb.TextLogView(origin="events", name="events")]
        shares = [1, 2]
        if hasattr(clock_cls, "linearization"):
            bottom.append(rrb.Spatial2DView(origin="model", name="eigenvalues (1/s): discovered (blue), true (grey)"))
            shares.append(1)
        timelines = CpuTimeline(cpus or {}, dict.fromkeys(tasks, 1), "").views(rrb)
        return rrb.Blueprint(
            rrb.Vertical(
                *rows,
                rrb.Horizontal(*tet_views),
                *([rrb.Horizontal(*timelines)] if timelines else []),
                rrb.Horizontal(*histograms),
                rrb.Horizontal(*bottom, column_shares=shares),
                row_shares=[3] * (len(rows) + 1) + ([2] if timelines else []) + [2, 2],
            ),
            collapse_panels=True,
        )  # fmt: skip

    # ---------------------------------------------------------- input
    def _add(self, entity: str, t_s: np.ndarray, values: np.ndarray) -> None:
        if t_s.size:
            self._buffers.setdefault(entity, []).append((t_s, values))

    def clock_rows(self, rows: dict) -> None:
        """Consecutive ticks of the clock task's columns (its class's record columns, with a
        `step` column): its phase changes, and its signals every self.decimation ticks."""
        ticks = np.asarray(rows["step"])
        if ticks.size == 0:
            return
        if "phase" in rows:
            phase = np.asarray(rows["phase"])
            changes = np.flatnonzero(np.diff(phase, prepend=-1 if self._last_phase is None else self._last_phase))
            for i in changes:
                self._phases.append((float(ticks[i]) * self.dt_s, PHASE_NAMES[int(phase[i])]))
            self._last_phase = int(phase[-1])
        keep = ticks % self.decimation == 0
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
        step_s = period_ns / 1e9
        for entity, t_s, values in self.timeline.steps(task, steps, release_ns, start_ns, end_ns, ran):
            self._add(entity, t_s, values)
        # Fractions of the period: the TET, and the response (end - release), what decides a miss.
        fractions = np.column_stack([end_ns - start_ns, end_ns - release_ns]) / period_ns
        bad = ~ran | (end_ns > release_ns + period_ns)
        if bad.any():  # where the step ended; a skipped one on the period line
            self._misses(task, steps[bad], np.where(ran[bad], log_fraction(fractions[bad, 1]), 0.0), step_s)
        done = fractions[ran]
        if done.size:
            counts = self._hist.setdefault(task, np.zeros((2, HIST_BINS), dtype=np.int64))
            for row, column in zip(counts, done.T):
                row += np.bincount(histogram_bins(column), minlength=HIST_BINS)
            self._hist_due[task] = float(steps[-1]) * step_s
        if task == self.clock:  # 1000 points a second: the largest of each window, so no spike is hidden
            self._add_timing(task, *self._clock_windows(steps[ran], done))
        else:
            self._add_timing(task, steps[ran] * step_s, done)

    def _add_timing(self, task: str, t_s: np.ndarray, fractions: np.ndarray) -> None:
        """Rows of (TET, response) fractions: log10 of each, and the period's 0 beside them."""
        if t_s.size:
            self._add(f"timing/{task}/fraction", t_s, np.column_stack([log_fraction(fractions), np.zeros(t_s.size)]))

    def _misses(self, task: str, steps: np.ndarray, y: np.ndarray, step_s: float) -> None:
        """Missed steps, in order, at `y`; told ours or the machine's by the first step of
        their episode (consecutive missed steps, across batches) where the task's misses
        are attributed."""
        t_s = steps * step_s
        ours = self.attribution.get(task)
        if ours is None:
            self._add(f"timing/{task}/misses", t_s, y[:, None])
            return
        new = np.ones(steps.size, dtype=bool)
        new[1:] = np.diff(steps) != 1
        latest = self._episodes.get(task)
        if latest is not None and steps[0] == latest[1] + 1:
            new[0] = False  # the episode of the previous batch goes on
        starts = np.maximum.accumulate(np.where(new, np.arange(steps.size), 0))
        firsts = steps[starts]
        if not new[0]:
            firsts[starts == 0] = latest[0]
        self._episodes[task] = (int(firsts[-1]), int(steps[-1]))
        mine = np.isin(firsts, ours)
        self._add(f"timing/{task}/misses_ours", t_s[mine], y[mine, None])
        self._add(f"timing/{task}/misses_machine", t_s[~mine], y[~mine, None])

    def _clock_windows(self, ticks: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The largest of each column of `values` over each window of self.decimation ticks,
        at the window's first tick once the window is complete (a window a batch ends
        inside waits for the next batch)."""
        if ticks.size == 0:
            return np.zeros(0), np.zeros((0, values.shape[1]))
        windows = ticks // self.decimation
        starts = np.flatnonzero(np.r_[True, np.diff(windows) != 0])
        w, peaks = windows[starts], np.maximum.reduceat(values, starts, axis=0)
        if self._clock_window is not None:
            pending, peak = self._clock_window
            if pending == w[0]:
                peaks[0] = np.maximum(peaks[0], peak)
            else:
                w, peaks = np.r_[pending, w], np.vstack([peak, peaks])
        if ticks[-1] % self.decimation == self.decimation - 1:  # the last window is complete
            self._clock_window = None
        else:
            self._clock_window = (int(w[-1]), peaks[-1])
            w, peaks = w[:-1], peaks[:-1]
        return w * self.decimation * self.dt_s, peaks

    def model(self, effective_tick: int, A_d, dt_s: float) -> None:
        """A published model: its eigenvalues in the continuous plane, from when it acts."""
        if dt_s > 0:
            self._models.append((effective_tick * self.dt_s, continuous_eigenvalues(np.asarray(A_d, dtype=float), dt_s)))

    def event(self, event: dict, t_s: float | None = None) -> None:
        """An event; placed at its tick, else at `t_s`, else at the latest simulated time seen."""
        kind = event_kind(event)
        if kind == "phase":
            return  # shown in the phase view, from the clock task's own phase column
        tick = int(event.get("tick", -1))
        if tick >= 0:
            t_s = tick * self.dt_s
        elif t_s is None:
            t_s = self.last_sim_s
        self._texts.append((t_s, event_line(event), "WARN" if warns(kind) else "INFO"))

    # ---------------------------------------------------------- output
    def due(self) -> bool:
        return time.monotonic() - self._last_flush >= FLUSH_S

    def flush(self, force: bool = False, final: bool = False) -> None:
        """Send everything gathered, if FLUSH_S has passed since the last send (or `force`);
        the histograms every HIST_EVERY_S of simulated time (or when `final`)."""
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
        if self._hist_due:
            self._send_histograms(final)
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

    def _send_histograms(self, final: bool) -> None:
        """Each task's steps so far by TET and by response, at the time of its latest step
        (scrubbing back shows the histogram as it was then), and the period's marker as
        tall as the next power of ten of the tallest bin (so it is sent again only then)."""
        rr = self.rr
        for task, t_s in list(self._hist_due.items()):
            sent_s, marker = self._hist_sent.get(task, (-np.inf, 0.0))
            if not final and t_s - sent_s < HIST_EVERY_S - self.dt_s / 2:  # half a tick: float rounding
                continue
            heights = np.log10(1.0 + self._hist[task])
            tall = float(max(1.0, np.ceil(heights.max())))
            rows = [("tet", heights[0]), ("response", heights[1])] + ([("period", [tall])] if tall != marker else [])
            for name, values in rows:
                values = rr.TensorData(array=np.asarray(values, dtype=float))
                rr.send_columns(f"timing/{task}/histogram/{name}", indexes=[rr.TimeColumn("sim_time", duration=[t_s])],
                                columns=[rr.ComponentColumn(rr.BarChart.descriptor_values(),
                                                            rr.components.TensorDataBatch(values))],
                                recording=self.rec)  # fmt: skip
            self.samples_sent += heights.size
            self._hist_sent[task] = (t_s, tall)
            del self._hist_due[task]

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
        """Send the clock task's last partial timing window and everything still buffered."""
        if self._clock_window is not None:
            w, peak = self._clock_window
            self._add_timing(self.clock, np.array([w * self.decimation * self.dt_s]), peak[None, :])
            self._clock_window = None
        self.flush(force=True, final=True)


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
                 application_id: str = "rt_target", cpus: dict | None = None):  # fmt: skip
        """`cpus`: task -> the CPU it runs on (default: the scenario's `core`), for the per-core timeline."""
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
        cpus = cpus if cpus is not None else {name: graph[name].core for name in self.periods_ns}
        self.rec.connect_grpc(f"rerun+http://127.0.0.1:{self.viewer.grpc_port}/proxy",
                              default_blueprint=RerunLayout.blueprint(list(self.periods_ns), clock_cls,
                                                                      scenario.phases.end_s, self.periods_ns,
                                                                      cpus=cpus))  # fmt: skip
        self.layout = RerunLayout(self.rec, scenario.tick_s, self.periods_ns, self.clock, clock_cls, cpus=cpus)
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
