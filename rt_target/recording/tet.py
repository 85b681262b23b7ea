"""`rt-target tet RUN.mcap`: per-task TET and release-latency figures and histograms.

The figures come from the recording's /<task>/timing messages, one topic per task of the
graph that ran, rebuilt into the arrays each node kept and passed through the same
`rt_target.runtime.loop.timing_stats` that summary.json uses, so the two agree exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rt_target.recording.messages import Loaded, TaskTiming, all_task_timing, load
from rt_target.recording.reader import RecordingError

STAT_KEYS = ("min", "p50", "p99", "p999", "max")


def analyse(path: str | Path) -> tuple[Loaded, dict[str, TaskTiming], dict]:
    """(the recording, each task's rebuilt timing log, the report). RecordingError if the
    file cannot be read or has no timing messages at all."""
    loaded = load(path)
    problems: list[str] = []
    timing = all_task_timing(loaded, problems)
    if not timing:
        why = f" ({'; '.join(problems)})" if problems else ""
        raise RecordingError(f"{loaded.path}: no usable /<task>/timing messages{why}")
    tasks = {}
    for task, log in timing.items():
        stats = log.stats()
        period_us = log.period_ns / 1e3
        p99 = stats["tet_us"]["p99"]
        stats["period_us"] = period_us
        stats["tet_over_period_p99"] = None if p99 is None else p99 / period_us
        tasks[task] = stats
    run = loaded.run
    report = {
        "file": str(loaded.path),
        "truncated": loaded.truncated,
        "run_id": run.get("run_id"),
        "scenario": run.get("scenario"),
        "controller": run.get("controller"),
        "recorded_s": loaded.last_log_time_s(),
        "end_tick": int(run["end_tick"]) if run.get("end_tick", "").isdigit() else None,
        "tasks": {t: tasks[t] for t in loaded.tasks if t in tasks} | tasks,
        "gaps": loaded.gaps(),
        "notes": problems + notes(loaded, timing),
    }
    return loaded, timing, report


def notes(loaded: Loaded, timing: dict[str, TaskTiming]) -> list[str]:
    """What a reader of the figures must know about the file they came from."""
    out = []
    if loaded.truncated:
        ticks = loaded.topics.get(loaded.clock_topic or "")
        upto = f" up to {loaded.clock} tick {ticks[-1].data['tick']}" if ticks else ""
        out.append(f"{loaded.path} is truncated (its writer did not finish it): the figures are of the complete "
                   f"chunks that survived{upto}, and may stop short of summary.json's")  # fmt: skip
    for gap in loaded.gaps():
        out.append(f"the recorder lost {gap.get('task')} steps {gap.get('from_step')}..{gap.get('to_step', 0) - 1}: "
                   "they count as skipped here, but ran")  # fmt: skip
    return out


def _fmt(value, width=8, digits=1) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:{width}.{digits}f}"


def table(report: dict) -> str:
    head = f"TET and release latency: {report['file']}"
    facts = [f"run {report['run_id']}" if report.get("run_id") else None,
             f"scenario '{report['scenario']}'" if report.get("scenario") else None,
             f"controller {report['controller']}" if report.get("controller") else None,
             f"{report['recorded_s']:.3f} s recorded" if report.get("recorded_s") is not None else None]  # fmt: skip
    lines = [head, "  " + ", ".join(f for f in facts if f), ""]
    lines.append("  task    rate   steps skipped  misses  figure        min      p50      p99    p99.9      max"
                 "   TET/period max     p99")  # fmt: skip
    lines.append("            Hz                                         us       us       us       us       us")
    for task, s in report["tasks"].items():
        tet, lat = s["tet_us"], s["latency_us"]
        lines.append(f"  {task:<6}{s['rate_hz']:>6g}{s['steps']:>8}{s['skipped']:>8}{s['misses']:>8}  TET     "
                     + "".join(_fmt(tet[k], 9) for k in STAT_KEYS)
                     + f"{_fmt(s['tet_over_period_max'], 17, 3)}{_fmt(s['tet_over_period_p99'], 8, 3)}")  # fmt: skip
        lines.append(f"  {'':<6}{'':>6}{'':>8}{'':>8}{'':>8}  latency " + "".join(_fmt(lat[k], 9) for k in STAT_KEYS))
    lines.append("")
    lines.append("  TET: start of a step's work to its end; latency: wake-up - release; a miss: a step not finished")
    lines.append("  by its next release, or skipped (overrun policy 'skip'). Same figures as summary.json's tasks.")
    return "\n".join(lines)


# ---------------------------------------------------------------- picture
def _log_bins(values_us: np.ndarray, period_us: float, n: int = 60) -> np.ndarray:
    positive = values_us[values_us > 0]
    low = max(min(float(positive.min()) if positive.size else 1.0, period_us) * 0.8, 0.01)
    high = max(float(values_us.max()) if values_us.size else period_us, period_us) * 1.25
    return np.geomspace(low, high, n + 1)


def save_png(report: dict, timing: dict[str, TaskTiming], path: Path, attribution: dict | None = None) -> Path:
    """Histograms of TET and latency per task, log-count axes, the period marked; below
    them, when the misses happened: a time axis with each task's misses marked, ours and
    the machine's told apart where `attribution` (task -> the first steps of its episodes
    that were ours, rt_target.recording.attribution) has the task."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    tasks = list(report["tasks"])
    fig = plt.figure(figsize=(13, 3.3 * len(tasks) + 2.4))
    grid = fig.add_gridspec(len(tasks) + 1, 2, height_ratios=[3.3] * len(tasks) + [2.0])
    axes = [[fig.add_subplot(grid[row, col]) for col in range(2)] for row in range(len(tasks))]
    _miss_times(fig.add_subplot(grid[len(tasks), :]), report, timing, attribution or {})
    for row, task in enumerate(tasks):
        log, stats = timing[task], report["tasks"][task]
        period_us = log.period_ns / 1e3
        ran = log.ran
        series = {
            "TET": ((log.end_ns[ran] - log.start_ns[ran]) / 1e3, stats["tet_us"]),
            "release latency": ((log.wake_ns[ran] - log.release_ns[ran]) / 1e3, stats["latency_us"]),
        }
        for col, (what, (values, figures)) in enumerate(series.items()):
            ax = axes[row][col]
            xlabel = f"{what} (us, log scale)"
            if values.size:
                bins = _log_bins(values, period_us)
                below = int(np.count_nonzero(values < bins[0]))
                if below:
                    xlabel += f"; {below} values under {bins[0]:.2g} us in the first bin"
                ax.hist(np.clip(values, bins[0], bins[-1]), bins=bins, color="tab:blue" if col == 0 else "tab:green")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.axvline(period_us, color="tab:red", linestyle="--", linewidth=1.5, label=f"period {period_us:g} us")
            for key, style in (("p99", ":"), ("max", "-.")):
                if figures[key] is not None and figures[key] > 0:
                    ax.axvline(figures[key], color="0.3", linestyle=style, linewidth=1,
                               label=f"{key} {figures[key]:.1f} us")  # fmt: skip
            ax.set_title(f"{task} ({stats['rate_hz']:g} Hz): {what}, {stats['steps']} steps, "
                         f"{stats['misses']} misses", fontsize=10)  # fmt: skip
            ax.set_xlabel(xlabel)
            ax.set_ylabel("steps (log)")
            ax.legend(fontsize=8, loc="upper right")
            ax.grid(True, which="major", alpha=0.3)
    title = f"TET and release latency per task: {Path(report['file']).name}"
    if report.get("run_id"):
        title += f", run {report['run_id']} '{report.get('scenario')}'"
    if report["truncated"]:
        title += " (TRUNCATED file: the complete chunks only)"
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _miss_times(ax, report: dict, timing: dict[str, TaskTiming], attribution: dict) -> None:
    """Each task's misses against the run's time (a late step at its release, a skipped one too)."""
    from rt_target.recording.attribution import whose_steps
    from rt_target.runtime.loop import missed_steps

    tasks = list(report["tasks"])
    styles = {"ours": ("x", "tab:red", "ours"), "machine's": ("x", "0.55", "the machine's (cyclictest stalled)"),
              None: ("+", "black", "deadline miss (whose: not known)")}  # fmt: skip
    shown, end_s = set(), 0.0
    for row, task in enumerate(tasks):
        log = timing[task]
        missed, release = missed_steps(log.release_ns, log.end_ns, log.ran, log.period_ns)
        end_s = max(end_s, log.ran.size * log.period_ns / 1e9)
        whose = whose_steps(log, attribution[task]) if task in attribution else {}
        at_s = missed * (log.period_ns / 1e9)
        for verdict in ("ours", "machine's", None):
            pick = np.array([whose.get(int(s)) == verdict for s in missed], dtype=bool) if missed.size else missed
            if pick.any():
                marker, color, label = styles[verdict]
                ax.scatter(at_s[pick], np.full(int(pick.sum()), row), marker=marker, color=color, s=40,
                           label=None if label in shown else label)  # fmt: skip
                shown.add(label)
    ax.set_yticks(range(len(tasks)), [f"{t} ({'attributed' if t in attribution else 'not attributed'})"
                                      for t in tasks])  # fmt: skip
    ax.set_ylim(-0.6, len(tasks) - 0.4)
    ax.set_xlim(0, max(end_s, 1e-3))
    ax.invert_yaxis()
    ax.set_xlabel("run time (s): when each miss's step was released")
    ax.grid(True, axis="x", alpha=0.3)
    total = sum(report["tasks"][t]["misses"] for t in tasks)
    title = f"when the misses happened: {total} misses"
    title += ("; ours red, the machine's grey (summary.json of a --beside run beside the recording)" if attribution
              else "; whose each was: not known (no summary.json of a --beside run beside the recording)")
    ax.set_title(title, fontsize=10)
    if shown:
        ax.legend(fontsize=8, loc="upper right")


# ---------------------------------------------------------------- Rerun
def save_rrd(report: dict, timing: dict[str, TaskTiming], path: Path) -> Path:
    """TET and latency of every step against simulated time, histograms as bar charts,
    and the table as a text document."""
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream("rt_target_tet", recording_id=f"tet-{report.get('run_id') or 'file'}")
    tasks = list(report["tasks"])
    views = []
    for task in tasks:
        k_period = np.log2(timing[task].period_ns / 1e3)
        views.append(rrb.Horizontal(
            rrb.TimeSeriesView(origin=f"tet/{task}/series", name=f"{task}: TET and latency per step (us)"),
            rrb.BarChartView(origin=f"tet/{task}/tet_histogram",
                             name=f"{task}: TET histogram (x: k for [2^k, 2^k+1) us, period at k = {k_period:.2f}; "
                                  "y: log10(1 + steps))"),
            rrb.BarChartView(origin=f"tet/{task}/latency_histogram",
                             name=f"{task}: latency histogram (x: k for [2^k, 2^k+1) us, period at k = {k_period:.2f}; "
                                  "y: log10(1 + steps))"),
        ))  # fmt: skip
    blueprint = rrb.Blueprint(rrb.Vertical(rrb.TextDocumentView(origin="tet/table", name="figures"), *views),
                              collapse_panels=True)  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(path), default_blueprint=blueprint)
    rec.log("tet/table", rr.TextDocument("```\n" + table(report) + "\n```", media_type="text/markdown"), static=True)
    for task in tasks:
        log = timing[task]
        ran = log.ran
        steps = np.flatnonzero(ran)
        t_s = steps * (log.period_ns / 1e9)
        tet = (log.end_ns[ran] - log.start_ns[ran]) / 1e3
        lat = (log.wake_ns[ran] - log.release_ns[ran]) / 1e3
        period = np.full(steps.size, log.period_ns / 1e3)
        entity = f"tet/{task}/series"
        colors = [[31, 119, 180], [44, 160, 44], [214, 39, 40]]
        rec.log(entity, rr.SeriesLines(names=["TET", "latency", "period"], colors=colors), static=True)
        values = np.column_stack([tet, lat, period]).ravel()
        rec.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=t_s)],
                         columns=rr.Scalars.columns(scalars=values).partition([3] * steps.size))  # fmt: skip
        for name, v in (("tet_histogram", tet), ("latency_histogram", lat)):
            exponents, counts = _log2_histogram(v)
            # x: k for the bin [2^k, 2^(k+1)) us; y: log10(1 + steps), a log-count axis
            rec.log(f"tet/{task}/{name}", rr.BarChart(np.log10(1.0 + counts), abscissa=exponents.astype(float),
                                                      widths=[0.9] * exponents.size), static=True)  # fmt: skip
    rec.flush()
    rec.disconnect()
    return path


def _log2_histogram(values_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, steps in [2^k, 2^(k+1)) us) for k = 0.. the largest; values under 1 us count in k = 0."""
    if values_us.size == 0:
        return np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    k = np.floor(np.log2(np.maximum(values_us, 1.0))).astype(np.int64)
    counts = np.bincount(k)
    return np.arange(counts.size), counts.astype(np.int64)
