"""The per-core timeline of the Rerun view: on each CPU, a lane per task pinned there that
is up while a step of the task runs (from its start to its end) and down between steps,
so the view reads as the execution profile does (`rt-target profile`), against the run's
time: the time axis is `sim_time`, whose tick k is the clock task's release k, and a step's
start and end sit at their own nanosecond on it. A deadline miss is a cross on its
task's lane where the step ended (a skipped step: where it was released); with the run's
attribution (a replay beside the summary.json of a --beside run) red for ours, grey for
the machine's. The view shows TIMELINE_WINDOW_S before the time cursor, so played or live
it scrolls past like a logic analyser's trace; zoom out for more.

  timeline/cpu<N>/<task>                   the task's lane: lane index + 0.8 while a step runs
  timeline/cpu<N>/misses[_ours|_machine]   its misses, on the lane
"""

from __future__ import annotations

import numpy as np

TIMELINE_WINDOW_S = 0.05  # what the view shows before the time cursor
LANE_HEIGHT = 0.8
_COLORS = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [148, 103, 189], [140, 86, 75], [227, 119, 194]]
_RED, _GREY = [214, 39, 40], [150, 150, 150]


class CpuTimeline:
    """`cpus`: task -> its CPU (None or absent: unpinned, not drawn); `clock`: the clock task,
    whose first release is the run's t0 (tick 0 of sim_time)."""

    def __init__(self, cpus: dict, periods_ns: dict[str, int], clock: str, attribution: dict | None = None):
        self.periods_ns = periods_ns
        self.clock = clock
        self.cpus = {t: int(c) for t, c in (cpus or {}).items() if c is not None and t in periods_ns}
        by_cpu: dict[int, list[str]] = {}
        for task in periods_ns:
            if task in self.cpus:
                by_cpu.setdefault(self.cpus[task], []).append(task)
        self.lanes = {task: (cpu, lane) for cpu, tasks in by_cpu.items() for lane, task in enumerate(tasks)}
        self.by_cpu = dict(sorted(by_cpu.items()))
        self.attribution = {t: set(int(s) for s in firsts) for t, firsts in (attribution or {}).items()}
        self.t0_ns: int | None = None
        self._waiting: list[tuple] = []  # steps that came before the clock task's first one
        self._episode: dict[str, tuple[int, bool]] = {}  # task -> (last missed step, whether its episode is ours)

    def log_static(self, rr, rec) -> None:
        for task, (cpu, lane) in self.lanes.items():
            # Every edge drawn: averaging the points that share a pixel would smear steps into ramps.
            rec.log(f"timeline/cpu{cpu}/{task}", rr.SeriesLines(names=[task], colors=[_COLORS[lane % len(_COLORS)]],
                                                                widths=[1.5], aggregation_policy="off"),
                    static=True)  # fmt: skip
        for cpu in self.by_cpu:
            if any(t in self.attribution for t in self.by_cpu[cpu]):
                marks = {"misses_ours": ("miss: ours", _RED), "misses_machine": ("miss: the machine's", _GREY)}
            else:
                marks = {"misses": ("deadline miss", _RED)}
            for entity, (name, color) in marks.items():
                rec.log(f"timeline/cpu{cpu}/{entity}", rr.SeriesPoints(names=[name], colors=[color], markers=["cross"],
                                                                      marker_sizes=[4.0]), static=True)  # fmt: skip

    def views(self, rrb, periods: dict | None = None) -> list:
        """One time-series view per CPU, framed TIMELINE_WINDOW_S back from the cursor."""
        window = [rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TIMELINE_WINDOW_S),
                                       end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0))]  # fmt: skip
        out = []
        for cpu, tasks in self.by_cpu.items():
            lanes = ", ".join(f"{t} at {i}" for i, t in enumerate(tasks))
            out.append(rrb.TimeSeriesView(origin=f"timeline/cpu{cpu}", time_ranges=window,
                                          name=f"CPU {cpu}: each task's steps, up from start to end ({lanes}); "
                                               f"misses crossed; the last {TIMELINE_WINDOW_S * 1e3:g} ms"))  # fmt: skip
        return out

    def steps(self, task: str, steps, release_ns, start_ns, end_ns, ran) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(entity, sim_time s, values) rows for a batch of a task's steps (`ran` False: skipped)."""
        if task == self.clock and self.t0_ns is None and len(steps):
            self.t0_ns = int(release_ns[0]) - int(steps[0]) * self.periods_ns[task]
        if task not in self.lanes:
            return []
        if self.t0_ns is None:
            self._waiting.append((task, steps, release_ns, start_ns, end_ns, ran))
            return []
        out = []
        waiting, self._waiting = self._waiting, []
        for batch in [*waiting, (task, steps, release_ns, start_ns, end_ns, ran)]:
            out += self._rows(*batch)
        return out

    def _rows(self, task, steps, release_ns, start_ns, end_ns, ran) -> list:
        cpu, lane = self.lanes[task]
        period = self.periods_ns[task]
        steps = np.asarray(steps)
        ran = np.asarray(ran, dtype=bool)
        start, end, release = (np.asarray(a, dtype=np.int64)[ran] for a in (start_ns, end_ns, release_ns))
        # A step's edges a nanosecond apart: two values at one time would be drawn as their mean.
        t = (np.column_stack([start - 1, start, end, end + 1]).ravel() - self.t0_ns) / 1e9
        y = np.tile([lane, lane + LANE_HEIGHT, lane + LANE_HEIGHT, lane], start.size).astype(float)
        out = [(f"timeline/cpu{cpu}/{task}", t, y[:, None])]
        # Misses: late steps where they ended, skipped ones at their release (rebuilt from the steps' numbers).
        all_release = np.asarray(release_ns, dtype=np.int64).copy()
        if ran.any():
            k = int(np.flatnonzero(ran)[0])
            all_release[~ran] = all_release[k] + (steps[~ran] - steps[k]) * period
        all_end = np.asarray(end_ns, dtype=np.int64)
        missed = ~ran | (all_end > all_release + period)
        if missed.any():
            at = np.where(ran[missed], all_end[missed], all_release[missed])
            t_miss = (at - self.t0_ns) / 1e9
            y_miss = np.full((t_miss.size, 1), lane + LANE_HEIGHT)
            if task in self.attribution:
                ours = np.array([self._ours(task, int(s)) for s in steps[missed]], dtype=bool)
                out += [(f"timeline/cpu{cpu}/misses_ours", t_miss[ours], y_miss[ours]),
                        (f"timeline/cpu{cpu}/misses_machine", t_miss[~ours], y_miss[~ours])]  # fmt: skip
            else:
                out.append((f"timeline/cpu{cpu}/misses", t_miss, y_miss))
        return out

    def _ours(self, task: str, step: int) -> bool:
        """Whether a missed step's episode (consecutive missed steps) was ours: by its first step."""
        last, ours = self._episode.get(task, (None, False))
        if last is None or step != last + 1:
            ours = step in self.attribution[task]
        self._episode[task] = (step, ours)
        return ours
