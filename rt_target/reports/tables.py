"""What the commands print: JSON documents and readable tables beside the thesis's figures."""

from __future__ import annotations

import sys
import time

import numpy as np

from rt_target.core import thesis
from rt_target.reports.control_verdict import control_verdict, verdict_line
from rt_target.runtime.run_config import clock_io_name


def _eigen_pairs(values) -> list[list[float]]:
    ordered = sorted(np.asarray(values, dtype=complex), key=lambda z: (z.real, z.imag))
    return [[float(z.real), float(z.imag)] for z in ordered]


def model_json(model) -> dict:
    return {
        "A": model.A.tolist(),
        "B": model.B.tolist(),
        "eigenvalues": _eigen_pairs(model.eigenvalues()),
        "states": ["beta", "p", "r", "phi"],
        "inputs": ["da", "dr"],
        "units": "rad, rad/s; continuous time",
    }


def _matrix_rows(ours: np.ndarray, theirs: np.ndarray) -> list[str]:
    rows = []
    for a, b in zip(ours, theirs):
        rows.append("  " + "  ".join(f"{x:8.4f} ({y:7.3f})" for x, y in zip(a, b)))
    return rows


def model_table(model) -> str:
    lines = ["Continuous linearisation at trim, ours (thesis eq 4.30)", "A  (states beta, p, r, phi)"]
    lines += _matrix_rows(model.A, thesis.A_EQ_4_30)
    lines += ["B  (inputs da, dr)"]
    lines += _matrix_rows(model.B, thesis.B_EQ_4_30)
    lines += ["Eigenvalues, ours (Table 4.4)"]
    from rt_target.core.modes import label_modes

    for mode, value in label_modes(model.eigenvalues()).items():
        ref = thesis.EIGENVALUES_TABLE_4_4[mode]
        lines.append(f"  {mode:<10} {value.real:+.4f}{value.imag:+.4f}i   ({ref.real:+.4f}{ref.imag:+.4f}i)")
    return "\n".join(lines)


class Progress:
    """One status line on a terminal, sparse lines otherwise, for runs that take a while."""

    def __init__(self, label: str, stream=sys.stderr, every_s: float = 0.5):
        self.label, self.stream, self.every_s = label, stream, every_s
        self._tty = stream.isatty()
        self._last = 0.0
        self._last_decile = -1
        self._started = time.perf_counter()

    def __call__(self, done: float, total: float) -> None:
        now = time.perf_counter()
        fraction = done / total if total else 1.0
        if self._tty:
            if now - self._last >= self.every_s:
                self._last = now
                self.stream.write(f"\r{self.label}: {done:6.1f} / {total:.1f} s simulated ({100 * fraction:3.0f} %)")
                self.stream.flush()
        else:
            decile = int(fraction * 4)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label}: {done:.1f} / {total:.1f} s simulated\n")
                self.stream.flush()

    def done(self) -> None:
        elapsed = time.perf_counter() - self._started
        if self._tty:
            self.stream.write("\r" + " " * 60 + "\r")
        self.stream.write(f"{self.label}: finished in {elapsed:.2f} s\n")
        self.stream.flush()


def thesis_results(scenario, controller: str) -> dict | None:
    """The thesis's control figures for this noise case and the controller's counterpart;
    None for an aircraft the thesis did not fly (one that changes in flight, or a plant of
    one's own, whose modes are scored against its own linearisation)."""
    graph = scenario.graph
    if scenario.change is not None or getattr(graph.task_class(graph.clock.name), "mode_reference", "table_4_4") != "table_4_4":
        return None
    flier = graph.clock.name if controller == "classic" else controller
    counterpart = getattr(graph.task_class(flier), "thesis_counterpart", None)
    return thesis.CONTROL_RESULTS.get((scenario.noise.case, counterpart))


def clock_metrics(scenario, trace) -> dict | None:
    """The clock task's figures of the control phase (the plant's: Table 5.6), if it flew one."""
    if np.count_nonzero(trace.phase == 2) <= 1:
        return None
    return scenario.graph.task_class(scenario.graph.clock.name).metrics(trace)


def change_report(scenario, trace) -> dict:
    """The scenario's [change] and the clock task's figures after it (`sim --json` and
    summary.json "change")."""
    change = scenario.change
    return {"at_s": change.at_s, "airspeed_m_s": change.airspeed_m_s,
            "aileron_effectiveness": change.aileron_effectiveness, "describe": change.describe(),
            "metrics_after": _change_metrics(scenario, trace)}  # fmt: skip


def _change_metrics(scenario, trace) -> dict | None:
    """The clock task's figures of the control phase from the aircraft's change on, if it flew there."""
    at_s = scenario.change.at_s
    if np.count_nonzero((trace.phase == 2) & (trace.t_s >= at_s)) <= 1:
        return None
    metrics = scenario.graph.task_class(scenario.graph.clock.name).metrics(trace, at_s)
    steps = metrics.get("tau_r_steps_s") or [None]
    metrics["tau_r_last_s"] = steps[-1]  # the last roll-rate step: what time to adapt has bought
    return metrics


def ticks_run(trace) -> int:
    """The clock ticks a run flew from tick 0 (a study case's trace starts at its checkpoint)."""
    return int(trace.tick[-1]) + 1 if len(trace) else 0


def task_reports(result, ticks: int) -> dict:
    """Every task that ran: its rate, its steps (in lockstep every release steps) and its
    `report()` (what summary.json has under transfers.<name>.report)."""
    graph = result.scenario.graph
    return {name: {"rate_hz": graph[name].rate_hz, "steps": -(-ticks // graph[name].period_ticks),
                   "report": report} for name, report in result.reports.items()}  # fmt: skip


def sim_json(result) -> dict:
    scenario = result.scenario
    trace = result.trace
    clock_report = result.reports.get(result.clock)
    metrics = clock_metrics(scenario, trace)
    control = None
    if clock_report is not None:
        control = control_verdict(scenario, result.controller, ticks_run(trace), clock_report, result.controller_report,
                                  result.identification, metrics)  # fmt: skip
    data = {
        "scenario": scenario.name,
        "controller": result.controller,
        "noise": {"case": scenario.noise.case, "seed": scenario.noise.seed},
        "control": control,
        "metrics": metrics,
        "thesis": thesis_results(scenario, result.controller),
        "wall_s": result.wall_s,
        "sim_s": result.sim_s,
        "realtime_ratio": result.sim_s / result.wall_s if result.wall_s > 0 else None,
        "clock_ticks": result.clock_ticks,  # the clock task in batches, or tick by tick and why
    }
    if scenario.change is not None:
        data["change"] = change_report(scenario, trace)
    if result.identification is not None:
        data["identification"] = result.identification
    data["tasks"] = task_reports(result, ticks_run(trace))
    if result.commands:
        fallbacks = [c for c in result.commands if c.fallback]
        data[result.controller] = {
            "steps": len(result.commands),
            "fallbacks": len(fallbacks),
            "fallback_statuses": sorted({c.solve_status for c in fallbacks}),
        }
        report = result.controller_report or {}
        for key in ("solver", "daqp_fallbacks"):  # a controller with a choice of QP solvers says which, and how it went
            if key in report:
                data[result.controller][key] = report[key]
    return data


def _fmt(value, spec=".3f") -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "n/a"
    return format(value, spec)


def sim_table(data: dict) -> str:
    m, ref = data["metrics"], data.get("thesis") or {}
    ok = lambda flag: "meets" if flag else "FAILS"  # noqa: E731
    lines = [
        f"Lockstep run '{data['scenario']}': controller {data['controller']}, noise {data['noise']['case']} "
        f"(seed {data['noise']['seed']})",
        f"  {data['sim_s']:.1f} s simulated in {data['wall_s']:.2f} s wall ({_fmt(data['realtime_ratio'], '.1f')}x real time)"
        + (f"; the clock task's ticks: {data['clock_ticks']}" if data.get("clock_ticks") else ""),
    ]
    if data.get("control"):
        lines.append("  " + verdict_line(data["control"]))
    if m is None:
        return "\n".join(lines)
    # The thesis's column where its aircraft flew (thesis_results): beside another, nothing.
    col = (lambda text: f"{text:>12}") if ref else (lambda text: f"{'':>12}")  # noqa: E731

    def criteria(metrics, tau_label, theirs):
        """The three Table 5.6 rows of `metrics`, `theirs` the thesis's cells beside them."""
        return [f"  {tau_label:<28}{_fmt(metrics['tau_r_s']):>12}{theirs[0]}   <= 1      {ok(metrics['meets']['tau_r'])}",
                f"  {'|p|max [deg/s]':<28}{_fmt(metrics['p_max_dps'], '.2f'):>12}{theirs[1]}   >= 30     {ok(metrics['meets']['p_max'])}",
                f"  {'|beta|max [deg]':<28}{_fmt(metrics['beta_max_deg'], '.2f'):>12}{theirs[2]}   <= 2      {ok(metrics['meets']['beta'])}"]  # fmt: skip

    lines += ["", f"  {'control phase':<28}{'ours':>12}{col('thesis')}   requirement (Table 5.6)"]
    lines += criteria(m, "tau_r [s]", (col(_fmt(ref.get("tau_r_s"))), col(">= 30"), col("<= " + _fmt(ref.get("beta_max_deg"), ".1f"))))
    for key, label in (("ce_deg_s", "CE [deg s]"), ("cre_deg", "CRE [deg]")):
        for surface in ("da", "dr"):
            theirs = (ref.get(key) or {}).get(surface)
            lines.append(f"  {label + ' ' + surface:<28}{_fmt(m[key][surface], '.2f'):>12}{col(_fmt(theirs, '.2f'))}".rstrip())
    change = data.get("change")
    if change and change.get("metrics_after"):
        a = change["metrics_after"]
        steps = ", ".join(_fmt(t) for t in a["tau_r_steps_s"])
        lines += ["", f"  after the aircraft's change {change['describe']}"]
        lines += criteria(a, "tau_r [s] (first roll after)", (f"{'':>12}",) * 3)
        lines.append(f"  tau_r of each roll after it [s]: {steps}")
    lines.append(f"  tau_r: {m['tau_r_definition']}")
    ident = data.get("identification")
    if ident and ident.get("error"):
        lines.append(f"  identification refused: {ident['error']}")
    elif ident and ident.get("mode_error_pct"):
        # The thesis's errors are on its aircraft: beside ours only where ours are against it too.
        own = ident.get("mode_error_reference", "table_4_4") != "table_4_4"
        against = " (against the aircraft's own linearisation)" if own else ""
        lines += ["", f"  identification              ours{'' if own else '       thesis'}{against}"]
        theirs = {} if own else thesis.MODE_ERROR_PCT.get(data["noise"]["case"], {})
        for mode, err in ident["mode_error_pct"].items():
            lines.append(f"  {mode + ' error [%]':<24}{err:>10.2f}" + ("" if own else f"{_fmt(theirs.get(mode), '.2f'):>12}"))
    if data.get("tasks"):
        lines.append("")
        for name, t in data["tasks"].items():
            brief = report_brief(t["report"])
            lines.append(f"  {name}: {t['steps']} steps at {t['rate_hz']:g} Hz" + (f"; report: {brief}" if brief else ""))
    if data.get("files"):
        lines += ["", "  files: " + ", ".join(data["files"].values())]
    return "\n".join(lines)


def report_brief(report, most_chars: int = 100) -> str:
    """A task's report in a line: its figures (numbers, words, flags) as `key value`, in its
    own order, those of its tables one level down as `table.key value`; cut with "..."
    where the line would grow past `most_chars` (sim --json has it whole)."""
    if not isinstance(report, dict):
        return "" if report is None else _brief_value(report)
    items = []
    for key, value in report.items():
        if isinstance(value, dict):
            items += [(f"{key}.{k}", v) for k, v in value.items() if _is_figure(v)]
        elif _is_figure(value):
            items.append((key, value))
    text = ""
    for key, value in items:
        part = f"{key} {_brief_value(value)}"
        if text and len(text) + len(part) + 2 > most_chars:
            return text + ", ..."
        text = f"{text}, {part}" if text else part
    return text


def _is_figure(value) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def _brief_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


class StatusLine:
    """A live one-line status on a terminal; elsewhere (a log file, CI) a plain line a minute,
    so that a long soak shows it is alive."""

    def __init__(self, stream=sys.stderr, log_every_s: float = 60.0):
        self.stream = stream
        self._tty = stream.isatty()
        self._shown = False
        self.log_every_s = log_every_s
        self._last_logged = time.monotonic()

    def __call__(self, text: str) -> None:
        if self._tty:
            self.stream.write("\r" + text.ljust(60))
            self.stream.flush()
            self._shown = True
        elif time.monotonic() - self._last_logged >= self.log_every_s:
            self._last_logged = time.monotonic()
            self.stream.write(f"{time.strftime('%H:%M:%S')} {text.strip()}\n")
            self.stream.flush()

    def clear(self) -> None:
        if self._shown:
            self.stream.write("\r" + " " * 60 + "\r")
            self.stream.flush()
            self._shown = False


def realtime_lines(realtime: dict) -> list[str]:
    """One line for what every node could not apply (nothing when all was applied)."""
    missing = {}
    for node, rep in realtime.items():
        for item in (rep or {}).get("not_applied", []):
            missing.setdefault(item, []).append(node)
    return [f"not applied: {item} (nodes: {', '.join(nodes)}); running without it" for item, nodes in missing.items()]


def _us(stats: dict, key: str) -> str:
    v = stats.get(key)
    return "-" if v is None else f"{v:.0f}"


def beside_lines(beside: dict | None) -> list[str]:
    """What cyclictest beside the tasks saw, and whose each task's misses were."""
    if not beside:
        return []
    lines = []
    for cpu, seen in beside["cpus"].items():
        if not seen.get("available"):
            lines.append(f"  cyclictest beside the tasks on CPU {cpu}: not run ({seen.get('reason')})")
        else:
            lines.append(f"  cyclictest beside the tasks on CPU {cpu} (SCHED_FIFO {seen['priority']}, every "
                         f"{seen['interval_us']} us): {seen['samples']} wake-ups, max {seen['max_us']:.0f} us")  # fmt: skip
    for task, a in beside["tasks"].items():
        ours = a["ours_at_s"]
        lines.append(
            f"  {task} miss episodes: {a['miss_episodes']}; with cyclictest stalled on CPU {a['cpu']} at the same "
            f"time (the machine's): {a['machine']}; without (ours): {a['ours']}"
            + (" at " + ", ".join(f"{t:.3f}" for t in ours[:8]) + (" ..." if len(ours) > 8 else "") + " s" if ours else "")
            + (f"; {a['ours_while_another_cpu_stalled']} of those while another CPU stalled"
               if a.get("ours_while_another_cpu_stalled") else "")
            + (f" (a miss would be excused by coincidence {100 * a['chance_of_a_false_excuse']:.1f} % of the time)"
               if a.get("chance_of_a_false_excuse") is not None and a["miss_episodes"] else "")
        )
        lines += [f"    {line}" for line in ours_explained_lines(a.get("ours_explained", []), a.get("stall_us"))]
    return lines


def ours_explained_lines(explained: list[dict], stall_us: int | None, most: int = 10) -> list[str]:
    """One line per miss left ours: where its first step's time went."""
    lines = []
    for e in explained[:most]:
        witness = e["witness_latest_wakeup_us"]
        lines.append(
            f"ours at {e['at_s']:.3f} s (step {e['step']}): woke {e['latency_us']:.0f} us late, worked "
            f"{e['tet_us']:.0f} us (CPU {e['cpu_us']:.0f} us from its wake-up, usually {e['usual_cpu_us']:.0f}), preempted "
            f"{e['preempted']}x, over its deadline by {e['overrun_us']:.0f} us; cyclictest's latest wake-up around it: "
            + (f"{witness} us late" if witness is not None else "none recorded")
            + (f" (a stall is {stall_us} us or more)" if stall_us else "")
        )
    if len(explained) > most:
        lines.append(f"... {len(explained) - most} more in soak.json")
    return lines


def sched_trace_lines(trace: dict | None) -> list[str]:
    """What `--trace` captured of the scheduler on the tasks' CPUs."""
    if not trace:
        return []
    if not trace.get("available"):
        return [f"  scheduler trace: not captured ({trace.get('reason')})"]
    lost = trace.get("dropped_events", 0)
    return [f"  scheduler trace on CPUs {', '.join(map(str, trace['cpus']))}: {trace['sched_switch']} switches, "
            f"{trace['sched_wakeup']} wake-ups in {trace['file']}"
            + (f"; {lost} events DROPPED (the buffer filled: the trace is whole only up to its last event)" if lost
               else "; none dropped") + "; `rt-target profile RUN/run.mcap` merges it in"]  # fmt: skip


def run_table(summary: dict) -> str:
    w = max([7, *(len(name) + 2 for name in summary["tasks"])])  # the name column fits every task's name
    lines = [
        f"Real-time run {summary['run_id']} '{summary['scenario']}': controller {summary['controller']}, "
        f"noise {summary['noise']['case']}, {summary['duration_s']:.1f} s"
        + (f" (interrupted in its {summary.get('stopped_in') or 'run'})" if summary.get("interrupted") else ""),
        "",
        f"  {'task':<{w}}{'core':>5}{'rate':>7}{'steps':>8}{'TET p50':>9}{'p99':>7}{'max':>7}"
        f"{'latency p50':>13}{'p99':>7}{'max':>7}{'misses':>14}{'late wake-ups':>15}",
        f"  {'':<{w}}{'':>5}{'Hz':>7}{'':>8}{'us':>9}{'us':>7}{'us':>7}{'us':>13}{'us':>7}{'us':>7}"
        f"{'(episodes)':>14}{'(episodes)':>15}",
    ]
    for name, t in summary["tasks"].items():
        core = summary["cores"].get(name)
        lines.append(
            f"  {name:<{w}}{'-' if core is None else core:>5}{t['rate_hz']:>7.0f}{t['steps']:>8}"
            f"{_us(t['tet_us'], 'p50'):>9}{_us(t['tet_us'], 'p99'):>7}{_us(t['tet_us'], 'max'):>7}"
            f"{_us(t['latency_us'], 'p50'):>13}{_us(t['latency_us'], 'p99'):>7}{_us(t['latency_us'], 'max'):>7}"
            f"{str(t['misses']) + ' (' + str(t['miss_episodes']) + ')':>14}"
            f"{str(t['late_wakeups']) + ' (' + str(t['late_wakeup_episodes']) + ')':>15}"
        )
    transfers = summary.get("transfers", {})
    clock = next((n for n, t in transfers.items() if "ticks" in (t or {})), None)
    io = clock_io_name(clock) if clock else None
    if io and (clock_io := summary.get(io)) is not None:
        sent = clock_io["sent_after_tick_us"]
        lines.append(
            f"  {clock} I/O ({_cpu(summary['cores'].get(io))}): {clock_io['steps']} steps put the {clock}'s "
            f"samples and frames {_us(sent, 'p50')} / {_us(sent, 'p99')} / {_us(sent, 'max')} us (p50/p99/max) "
            f"after their tick's release; TET p99 {_us(clock_io['tet_us'], 'p99')} us"
        )
    for when, ct in (summary.get("cyclictest") or {}).items():
        if when == "during":
            continue
        if isinstance(ct, dict) and ct.get("available"):
            lat = ct["latency_us"]
            lines.append(
                f"  {'cyclic':<{w}}{summary['cyclictest']['cpu']:>5}{1e6 / ct['interval_us']:>7.0f}{ct['samples']:>8}"
                f"{'':>9}{'':>7}{'':>7}{lat['p50']:>13.0f}{lat['p99']:>7.0f}{lat['max']:>7.0f}{'':>14}"
                f"{str(ct['later_than_period']) + ' (' + str(ct.get('late_episodes', '?')) + ')':>15}   cyclictest {when} the run"
            )
    if (summary.get("cyclictest") or {}).get("not_run"):
        lines.append(f"  cyclictest: not run ({summary['cyclictest']['not_run']})")
    for node, problem in (summary.get("unreadable_logs") or {}).items():
        lines.append(f"  {node}: {problem}")
    lines += beside_lines((summary.get("cyclictest") or {}).get("during"))
    lines += sched_trace_lines(summary.get("sched_trace"))
    lines += transfer_lines(summary, clock)
    forged = {n: t.get("forged_messages", 0) for n, t in transfers.items() if (t or {}).get("forged_messages")}
    dropped = {n: t.get("wire_errors", 0) for n, t in transfers.items() if (t or {}).get("wire_errors")}
    if dropped:
        lines.append("  messages dropped (malformed or forged): " + ", ".join(
            f"{n} {count}" + (f" ({forged[n]} forged)" if forged.get(n) else "") for n, count in dropped.items()))
    if summary.get("control"):
        lines.append("  " + verdict_line(summary["control"]))
    m = summary.get("metrics")
    if m:
        ok = lambda flag: "meets" if flag else "FAILS"  # noqa: E731
        lines += [
            "",
            f"  control phase: tau_r {_fmt(m['tau_r_s'])} s ({ok(m['meets']['tau_r'])} <= 1), "
            f"|p|max {m['p_max_dps']:.1f} deg/s ({ok(m['meets']['p_max'])} >= 30), "
            f"|beta|max {m['beta_max_deg']:.2f} deg ({ok(m['meets']['beta'])} <= 2)",
            f"  CE da {m['ce_deg_s']['da']:.1f} dr {m['ce_deg_s']['dr']:.1f} deg s, "
            f"CRE da {m['cre_deg']['da']:.1f} dr {m['cre_deg']['dr']:.1f} deg",
        ]
        after = (summary.get("change") or {}).get("metrics_after")
        if after:
            lines.append(f"  after the aircraft's change {summary['change']['describe']}: tau_r {_fmt(after['tau_r_s'])} s "
                         f"({ok(after['meets']['tau_r'])}), |p|max {after['p_max_dps']:.1f} deg/s "
                         f"({ok(after['meets']['p_max'])}), |beta|max {after['beta_max_deg']:.2f} deg "
                         f"({ok(after['meets']['beta'])})")  # fmt: skip
    if summary.get("lockstep_skipped"):
        lines.append(f"  lockstep match: not compared ({summary['lockstep_skipped']})")
    if "lockstep_match" in summary:
        match = summary["lockstep_match"]
        verdict = "bit for bit" if summary.get("bit_identical") else f"first difference at tick {summary.get('first_differing_tick')}"
        miss = summary.get("first_transfer_miss_tick")
        if not summary.get("bit_identical"):
            verdict += (f", after the first transfer miss at tick {miss}" if miss is not None and miss < summary["first_differing_tick"]
                        else ", with no transfer miss before it: a fault")  # fmt: skip
        shown = "n/a" if match is None else f"{match:.3g}"
        lines.append(f"  lockstep match: max |difference| {shown} over {summary['compared_ticks']} {clock or 'clock'} ticks "
                     f"({verdict})")  # fmt: skip
    lines += ["", "  misses: steps not finished by their next release; late wake-ups: steps woken more than a",
              "  period after their release, as cyclictest counts them; episodes: runs of consecutive steps",
              "", f"  files: {summary['run_dir']} ({run_files(summary)})"]
    return "\n".join(lines)


def run_files(summary: dict) -> str:
    """What a run directory holds: the recording too when there is one."""
    recorded = ["run.mcap"] if summary.get("recording") else []
    traced = ["sched_trace.npz"] if (summary.get("sched_trace") or {}).get("available") else []
    return ", ".join(["summary.json", "run.json", *recorded, *traced, "<node>.npz", "<node>.log"])


def _cpu(cpu) -> str:
    return "unpinned" if cpu is None else f"CPU {cpu}"


def transfer_lines(summary: dict, clock: str | None) -> list[str]:
    """What did not come, or came late, between the tasks (nothing when all came in time
    and nothing was lost; the commands' line whenever a controller flies)."""
    transfers = summary.get("transfers", {})
    parts = []
    clock_done = transfers.get(clock) or {}
    for key in clock_done:
        if key.startswith("missing_") and key.endswith("s") and isinstance(clock_done[key], int):
            name = key[len("missing_"):]
            parts.append(f"{name} missing at their tick: {clock_done[key]}, arrived late: "
                         f"{clock_done.get('late_' + name, 0)}")  # fmt: skip
    for node, done in transfers.items():
        if node == clock or not isinstance(done, dict) or "report" not in done:
            continue
        items = [f"{node} {k[len('missing_'):]} missing: {v}" for k, v in done.items()
                 if k.startswith("missing_") and isinstance(v, int) and (v or "samples" in k)]  # fmt: skip
        items += [f"{k[len('late_'):]} applied late: {len(v)}" for k, v in done.items()
                  if k.startswith("late_") and isinstance(v, list)]  # fmt: skip
        report = done.get("report") or {}
        if "fallbacks" in report:
            items.append(f"{node} fallbacks: {report['fallbacks']}")
        if report.get("daqp_fallbacks"):
            items.append(f"{node} QPs DAQP left to Clarabel: {report['daqp_fallbacks']}")
        data = report.get("data") or {}
        if data.get("lost_frames") or data.get("refused_frames"):
            items.append(f"the identification lost {data.get('lost_frames', 0)} and refused "
                         f"{data.get('refused_frames', 0)}, and dropped {data.get('training_pairs_dropped')} of "
                         f"{data.get('training_pairs_expected')} training pairs")  # fmt: skip
        if items:
            parts.append(", ".join(items))
    return ["  " + "; ".join(parts)] if parts else []
