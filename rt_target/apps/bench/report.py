"""What `rt-target bench` prints: a headline table, the BENCHMARKS.md Markdown, and the
flat list of every figure (for tests: each must be present and positive)."""

from __future__ import annotations

import math

from rt_target.apps.bench.mpc import TABLE_5_7

SECTIONS = (
    "## Machine",
    "## How to read the figures",
    "## Headline",
    "## 1. MPC step over the horizons",
    "## 2. DMDc discovery",
    "## 3. Plant step, the node's tick and lockstep simulation",
    "## 4. Transport: zenoh one-way latency and the end-to-end delay",
    "## 5. TET as a fraction of the period",
    "## 6. What the safety checks cost",
)


def num(x, unit: str = "") -> str:
    """3 significant digits, no exponent for the sizes we print."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    a = abs(x)
    if a >= 100:
        text = f"{x:.0f}"
    elif a >= 10:
        text = f"{x:.1f}"
    elif a >= 1:
        text = f"{x:.2f}"
    else:
        text = f"{x:.3g}"
    return text + unit


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.2g} %" if 100 * x < 10 else f"{100 * x:.0f} %"


def sp(s: dict | None, scale: float = 1.0, unit: str = "") -> str:
    """A spread as 'median (min-max)'; just the median when there was one repeat."""
    if not s or s.get("median") is None:
        return "n/a"
    med = num(s["median"] * scale, unit)
    if s.get("repeats", 1) <= 1 or s["min"] == s["max"]:
        return med
    return f"{med} ({num(s['min'] * scale)}–{num(s['max'] * scale)})"


def sp_pct(s: dict | None) -> str:
    if not s or s.get("median") is None:
        return "n/a"
    if s.get("repeats", 1) <= 1 or s["min"] == s["max"]:
        return pct(s["median"])
    return f"{pct(s['median'])} ({pct(s['min'])}–{pct(s['max'])})"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def _cell(results: dict, P: int, M: int) -> dict | None:
    return next((c for c in results["mpc"]["cells"] if c["P"] == P and c["M"] == M), None)


def _fit_text(fit: dict | None, what: str) -> str:
    if not fit:
        return "n/a"
    lo, hi = fit["range"]
    return f"{fit['exponent']:.2f} ({what} {lo:,.0f}–{hi:,.0f})"


def _fits_row(fits: dict, what: str) -> list[str]:
    """[full range, upper range] cells of an exponents table."""
    return [_fit_text(fits.get("full"), what), _fit_text(fits.get("upper"), what) if fits.get("upper") else "—"]


# ---------------------------------------------------------------- figures, flat


def figures(results: dict) -> dict[str, float]:
    """Every timing, ratio, size and fraction the report shows, by name."""
    out: dict[str, float] = {}

    def put(name, value):
        out[name] = value

    for c in results["mpc"]["cells"]:
        key = f"P={c['P']},M={c['M']}"
        for what in ("step_us", "solve_us", "closed_form_us", "build_us"):
            for stat in ("median", "p99"):
                put(f"mpc.{what}.{stat}[{key}]", c[what][stat]["median"])
        put(f"mpc.ratio_solve_to_closed_form[{key}]", c["ratio_solve_to_closed_form"]["median"])
        put(f"mpc.ratio_step_to_closed_form[{key}]", c["ratio_step_to_closed_form"]["median"])
        put(f"mpc.memory_bytes[{key}]", c["memory_bytes"]["total"])
    for what, exps in results["mpc"]["exponents"].items():
        for axis in ("vs_P", "vs_M"):
            for fixed, fits in exps[axis].items():
                put(f"mpc.exponent.{what}.{axis}[{fixed}]", fits["full"]["exponent"])
        put(f"mpc.exponent.{what}.joint_P", exps["joint"]["exponent_P"])
        put(f"mpc.exponent.{what}.joint_M", exps["joint"]["exponent_M"])
    d = results["dmdc"]
    for c in d["cells"]:
        for stat in ("median", "p99"):
            put(f"dmdc.fit_us.{stat}[n={c['states']},m={c['snapshots']}]", c["fit_us"][stat]["median"])
    for axis, series in d["exponents"].items():
        for fixed, fits in series.items():
            put(f"dmdc.exponent.{axis}[{fixed}]", fits["full"]["exponent"])
    for what in ("discovery_us", "ordinary_step_us"):
        for stat in ("median", "p99"):
            put(f"dmdc.task.{what}.{stat}", d["task_discovery"][what][stat]["median"])
    p = results["plant"]
    for stat in ("median", "p99"):
        put(f"plant.step_us.{stat}", p["plant_step_us"][stat]["median"])
        put(f"plant.cold_step_us.{stat}", p["cold_step_us"][stat]["median"])
        put(f"plant.python.step_us.{stat}", p["python"]["plant_step_us"][stat]["median"])
        put(f"plant.python.cold_step_us.{stat}", p["python"]["cold_step_us"][stat]["median"])
    put("plant.cold_over_paced", p["cold_over_paced"]["median"])
    for how in ("python", "compiled"):
        for stat in ("median", "p99"):
            put(f"plant.tick.{how}.step_us.{stat}", p["tick"][how]["plant_step_us"][stat]["median"])
            put(f"plant.tick.{how}.cold_step_us.{stat}", p["tick"][how]["cold_step_us"][stat]["median"])
    for what, r in p["tick"]["python_over_compiled"].items():
        put(f"plant.tick.python_over_compiled.{what}", r["median"])
    for what, r in p["python_over_compiled"].items():
        put(f"plant.python_over_compiled.{what}", r["median"])
    put("plant.lockstep.realtime_multiple", p["lockstep"]["realtime_multiple"]["median"])
    put("plant.lockstep.wall_s", p["lockstep"]["wall_s"]["median"])
    put("plant.lockstep.tick_by_tick.realtime_multiple", p["lockstep"]["tick_by_tick"]["realtime_multiple"]["median"])
    for name, share in p["lockstep"]["shares"].items():
        put(f"plant.lockstep.share.{name}", share["median"])
    t = results["transport"]
    for size, s in t["sizes"].items():
        put(f"transport.{size}.bytes", s["bytes"])
        for stat in ("p50", "p99", "max"):
            put(f"transport.{size}.one_way_us.{stat}", s["one_way_us"][stat]["median"])
    r = results["realtime"]["summary"]
    for part, stats in r["end_to_end_us"].items():
        for stat in ("p50", "p99", "max"):
            put(f"realtime.end_to_end_us.{part}.{stat}", stats[stat]["median"])
    for task in ("plant", "mpc", "dmdc", "mpc_control_phase"):
        for stat in ("p50", "p99", "max"):
            put(f"realtime.tet_fraction.{task}.{stat}", r["tet"][task][stat]["median"])
    if "dmdc_discovery_step" in r["tet"]:
        put("realtime.tet_fraction.dmdc_discovery_step", r["tet"]["dmdc_discovery_step"]["fraction"]["median"])
    return out


# ---------------------------------------------------------------- the headline


def headline_rows(results: dict) -> list[tuple[str, str, str]]:
    """(figure, value, beside) for the table printed at the end of a run."""
    rows = []
    P, M = TABLE_5_7
    c = _cell(results, P, M)
    if c:
        rows.append((f"MPC step on Clarabel, QP included (Table 5.7: P {P}, M {M}; {c['variables']} variables, "
                     f"{c['inequalities']} inequalities)",
                     f"median {sp(c['step_us']['median'], unit=' us')}, p99 {sp(c['step_us']['p99'], unit=' us')}",
                     f"{pct(c['step_us']['median']['median'] / 1e4)} of the 10 ms MPC period"))  # fmt: skip
        d = results["mpc"].get("table_5_7_daqp")
        if d:
            rows.append((f"MPC step with `[mpc] solver = \"daqp\"` (P {P}, M {M}; the default: docs/mpc.md)",
                         f"median {sp(d['step_us']['median'], unit=' us')}, p99 {sp(d['step_us']['p99'], unit=' us')}",
                         f"{pct(d['step_us']['median']['median'] / 1e4)} of the 10 ms MPC period; the aim: p99 "
                         "at most 150 us"))  # fmt: skip
        grid = results["mpc"]["ratio_solve_to_closed_form_over_grid"]
        rows.append((f"Clarabel QP / unconstrained closed form, same problems (P {P}, M {M})",
                     f"{sp(c['ratio_solve_to_closed_form'])}x",
                     f"QP {num(c['solve_us']['median']['median'], ' us')}, closed form "
                     f"{num(c['closed_form_us']['median']['median'], ' us')}; over the grid "
                     f"{num(grid['min'])}–{num(grid['max'])}x"))  # fmt: skip
    exps = results["mpc"]["exponents"]["step_us"]
    joint = exps["joint"]
    vs_m = exps["vs_M"].get(str(TABLE_5_7[0]), {})
    rows.append(("MPC step time growth, least squares on log-log (every cell)",
                 f"~ P^{joint['exponent_P']:.2f} M^{joint['exponent_M']:.2f}",
                 f"P {joint['P_range'][0]}–{joint['P_range'][1]}, M {joint['M_range'][0]}–{joint['M_range'][1]}; "
                 f"vs M at P {TABLE_5_7[0]}: {_fit_text(vs_m.get('full'), 'M')}, "
                 f"{_fit_text(vs_m.get('upper'), 'M')}"))  # fmt: skip
    build = results["mpc"]["exponents"]["build_us"]["joint"]
    if c:
        rows.append(("Building the MPC for a new model (prediction matrices, H, constraints, solver)",
                     f"median {sp(c['build_us']['median'], 1e-3, ' ms')} at P {P}, M {M}",
                     f"~ P^{build['exponent_P']:.2f} M^{build['exponent_M']:.2f}; paid once per model update"))  # fmt: skip
    big = _cell(results, 160, 20)
    if big:
        rows.append(("MPC step, largest grid cell (P 160, M 20)",
                     f"median {sp(big['step_us']['median'], unit=' us')}",
                     f"{pct(big['step_us']['median']['median'] / 1e4)} of 10 ms; prediction + QP matrices "
                     f"{num(big['memory_bytes']['total'] / 1024, ' KiB')}"))  # fmt: skip
    task = results["dmdc"]["task_discovery"]
    rows.append((f"DMDc task's discovery step (default scenario, {task['snapshots']} snapshots, "
                 f"{task['regressors']} regressors)",
                 f"median {sp(task['discovery_us']['median'], 1e-3, ' ms')}",
                 f"{pct(task['discovery_us']['median']['median'] / 1e5)} of the 100 ms DMDc period"))  # fmt: skip
    d_big = next((c for c in results["dmdc"]["cells"] if c["states"] == max(results["dmdc"]["states"])
                  and c["snapshots"] == max(results["dmdc"]["snapshots"])), None)  # fmt: skip
    if d_big:
        rows.append((f"DMDc core fit, {d_big['states']} states, 2 inputs, {d_big['snapshots']:,} snapshots",
                     f"median {sp(d_big['fit_us']['median'], 1e-3, ' ms')}",
                     "exponent vs snapshots "
                     + _fit_text(results["dmdc"]["exponents"]["vs_snapshots"][str(d_big["states"])]["full"],
                                 "m")))  # fmt: skip
    p = results["plant"]
    rows.append((f"Plant step (1 ms of flight: sensors, noise, Heun on 16 states; Heun step {p['implementation']})",
                 f"median {sp(p['plant_step_us']['median'], unit=' us')}, p99 {sp(p['plant_step_us']['p99'], unit=' us')}",
                 f"{pct(p['plant_step_us']['median']['median'] / 1e3)} of the 1 ms plant period"))  # fmt: skip
    rows.append(("Plant step paced at 1 kHz, as it comes / from cold caches (64 MB read just before)",
                 f"median {sp(p['paced_step_us']['median'], unit=' us')} / {sp(p['cold_step_us']['median'], unit=' us')}",
                 f"cold {sp(p['cold_over_paced'])}x as long; cold max {sp(p['cold_step_us']['max'], unit=' us')}; "
                 f"with the Python Heun step {sp(p['python_over_compiled']['cold'])}x the cold median"))  # fmt: skip
    tick = p["tick"]
    rows.append(("The node's plant tick compiled (step and row writes in one C call), paced / from cold caches",
                 f"median {sp(tick['compiled']['paced_step_us']['median'], unit=' us')} / "
                 f"{sp(tick['compiled']['cold_step_us']['median'], unit=' us')}",
                 f"the same tick in Python (compiled Heun step): {sp(tick['python_over_compiled']['paced'])}x paced, "
                 f"{sp(tick['python_over_compiled']['cold'])}x cold"))  # fmt: skip
    lock = p["lockstep"]
    rows.append((f"Lockstep {lock['sim_s']:g} s scenario (all tasks in one process, the plant {_clock_ticks(lock)})",
                 f"{sp(lock['realtime_multiple'])}x real time",
                 f"wall {sp(lock['wall_s'], unit=' s')}; the plant tick by tick "
                 f"{sp(lock['tick_by_tick']['realtime_multiple'])}x; {_shares(lock['shares'])}"))  # fmt: skip
    for size, s in results["transport"]["sizes"].items():
        label = "MPC sample" if size == "sample" else "DMDc frame"
        rows.append((f"zenoh one-way, two processes, loopback, {label} ({s['bytes']} B) at 1 kHz",
                     f"p50 {sp(s['one_way_us']['p50'], unit=' us')}, p99 {sp(s['one_way_us']['p99'], unit=' us')}",
                     f"max {sp(s['one_way_us']['max'], unit=' us')}, lost {s['lost']}"))  # fmt: skip
    r = results["realtime"]["summary"]
    e2e = r["end_to_end_us"]["total"]
    rows.append((f"Plant sample -> answering command in the plant's slot (real run, {r['scenario']})",
                 f"p50 {sp(e2e['p50'], unit=' us')}, p99 {sp(e2e['p99'], unit=' us')}",
                 f"max {sp(e2e['max'], unit=' us')}; due 10 ms after the sample"))  # fmt: skip
    tet = r["tet"]
    rows.append(("TET / period in the real run: plant, MPC, DMDc (median over runs)",
                 "max " + ", ".join(pct(tet[t]["max"]["median"]) for t in ("plant", "mpc", "dmdc"))
                 + "; p99 " + ", ".join(pct(tet[t]["p99"]["median"]) for t in ("plant", "mpc", "dmdc")),
                 "thesis: TET well under the period (Figure 5.33, no numbers in its text)"))  # fmt: skip
    return rows


def table(results: dict) -> str:
    """The plain-text headline table."""
    rows = headline_rows(results)
    w1 = max(len(r[0]) for r in rows)
    w2 = max(len(r[1]) for r in rows)
    s = results["suite"]
    lines = [f"rt-target bench{' --quick' if s['quick'] else ''}: {s['repeats']} repeats, "
             f"{s['wall_s']:.0f} s; median (min-max across repeats)", ""]  # fmt: skip
    lines += [f"  {a:<{w1}}  {b:<{w2}}  {c}" for a, b, c in rows]
    verdict = _load_verdict(results)
    if verdict:
        lines += ["", "  " + verdict]
    return "\n".join(lines)


# ---------------------------------------------------------------- Markdown


def _load_text(load: dict) -> str:
    top = ", ".join(f"{p['name']} {pct(p['cpu_fraction'])}" for p in load.get("top_processes", [])[:3]
                    if p["cpu_fraction"] >= 0.05)  # fmt: skip
    return (f"{load['when']}: busy {pct(load['busy_fraction'])} of all CPUs, steal {pct(load['steal_fraction'])}, "
            f"load average {load['loadavg'][0]:.2f}" + (f"; busiest: {top} of one CPU" if top else ""))  # fmt: skip


def _load_verdict(results: dict) -> str | None:
    """One sentence when other work was running: during the measurements, or at a check."""
    during = [f"{pct(w['other_fraction'])} of the machine's CPU time during the {name}"
              for name, w in results.get("other_work", {}).items() if w and w.get("busy")]  # fmt: skip
    checks = [name.replace("_", " ") for name, load in results.get("load", {}).items() if load.get("busy")]
    if not during and not checks:
        return None
    parts = []
    if during:
        parts.append(f"other processes used {' and '.join(during)}")
    if checks:
        parts.append(f"it was over 10 % busy at the check{'s' if len(checks) > 1 else ''} {', '.join(checks)}")
    return (f"The machine was BUSY with other work: {'; '.join(parts)}. The figures, the real-time ones most, "
            "are worse than on a quiet machine.")  # fmt: skip


def _machine(results: dict) -> list[str]:
    m = results["machine"]
    s = results["suite"]
    pk = m["packages"]
    rows = [
        ["CPU", m["cpu_model"]],
        ["cores", f"{m['cpus']} ({m['cpus_usable']} usable by the suite)"],
        ["RAM", num(m["ram_gib"], " GiB")],
        ["kernel", m["kernel"]],
        ["virtual machine", m["virtual_machine"] or "not detected"],
        ["Python", m["python"]],
        ["numpy, scipy, clarabel, eclipse-zenoh",
         ", ".join(str(pk.get(k)) for k in ("numpy", "scipy", "clarabel", "eclipse-zenoh"))],
        ["BLAS threads in the compute benchmarks", str(s.get("blas_threads") or "library default")],
    ]  # fmt: skip
    for name, load in results.get("load", {}).items():
        rows.append([f"load, {name.replace('_', ' ')}", _load_text(load)])
    for name, w in results.get("other_work", {}).items():
        if w:
            rows.append([f"other work during the {name}",
                         f"{pct(w['other_fraction'])} of the machine's CPU time over {w['wall_s']:.0f} s (all "
                         "busy CPU time less this suite's and its children's)"])  # fmt: skip
    lines = ["## Machine", ""] + _table(["", ""], rows)
    if _load_verdict(results) is None:
        lines += ["", "The machine was quiet: other work took under 10 % of it at every check and during every part."]
    return lines


def _times(n: int) -> str:
    return {1: "once", 2: "twice"}.get(n, f"{n} times")


def _method(results: dict) -> list[str]:
    s = results["suite"]
    return [
        "## How to read the figures",
        "",
        f"- Every timing is repeated {s['repeats']} times, the real-time run "
        f"{_times(results['realtime']['summary']['runs'])}; "
        "a figure is the **median over the repeats**, followed by the **(min–max) across the repeats**. One value "
        "alone means a single repeat (or identical ones).",
        "- Within a repeat many calls are timed one by one (`time.perf_counter_ns`); the repeat keeps their "
        "median and p99, and it is those per-repeat values that are summarised.",
        "- A ratio (QP / closed form) is formed inside each repeat from figures of that repeat, on the same "
        "problems, then summarised the same way.",
        "- Repeats are interleaved across a grid (all cells once, then all again), so a noisy spell of this VM "
        "spreads over the grid instead of landing on one cell.",
        "- The compute benchmarks run in the suite's own process with one BLAS thread and the garbage "
        "collector off, as in a node; the transport and the real run use real node processes with the "
        "run's real-time settings (pinned CPUs, SCHED_FIFO, memory locked).",
        "- Growth exponents are least-squares slopes of log(time) on log(size); the range they cover is "
        "given beside each.",
        "- The suite runs the transport and the real-time runs first, right after its load check, and the "
        "compute benchmarks after them: other work on the machine disturbs the real-time figures most. The "
        "machine table says how much other work there was during each part.",
    ]


def _headline(results: dict) -> list[str]:
    rows = [[a, b, c] for a, b, c in headline_rows(results)]
    return ["## Headline", ""] + _table(["figure", "value", "beside"], rows)


def _mpc(results: dict) -> list[str]:
    m = results["mpc"]
    Ps, Ms = m["prediction_horizons"], m["control_horizons"]
    first = m["cells"][0]

    def grid(fmt):
        rows = []
        for P in Ps:
            row = [f"**{P}**"]
            for M in Ms:
                c = _cell(results, P, M)
                row.append(fmt(c) if c else "— (M > P)")
            rows.append(row)
        return _table(["P \\ M"] + [str(M) for M in Ms], rows)

    lines = [
        "## 1. MPC step over the horizons",
        "",
        f"Problem: {m['problem']}. Built by mpc_node's own `MpcTask` → `ModelController` → "
        "`prediction_matrices`, `MpcQp` with only the horizons changed. "
        f"{first['steps_per_repeat']} timed steps per cell and repeat (after a warm-up), the task flying the "
        "true linear aircraft at 10 ms. Variables 2M, inequalities 8M (rate and amplitude bounds).",
        "",
        "**`MpcTask.step`, QP included: median per step, us**",
        "",
        *grid(lambda c: sp(c["step_us"]["median"])),
        "",
        "**`MpcTask.step`: p99 per step, us**",
        "",
        *grid(lambda c: sp(c["step_us"]["p99"])),
        "",
        "**Clarabel solve alone: median, us**",
        "",
        *grid(lambda c: sp(c["solve_us"]["median"])),
        "",
        "**Unconstrained closed form −H⁻¹f (gradient + Cholesky solve): median, us**",
        "",
        *grid(lambda c: sp(c["closed_form_us"]["median"])),
        "",
        "**Building the MPC for a new model** (`MpcTask.take_model`: prediction matrices, H, the constraint "
        "matrix, the Clarabel solver, the integral gains; what a model update costs the task): median, ms",
        "",
        *grid(lambda c: sp(c["build_us"]["median"], 1e-3)),
        "",
        "**Clarabel QP / closed form, ratio of medians in the same repeat** (whole step / closed form in brackets)",
        "",
        *grid(lambda c: f"{sp(c['ratio_solve_to_closed_form'])} [{num(c['ratio_step_to_closed_form']['median'])}]"),
        "",
        "**Constraint activity: % of steps with some bound active in the QP's solution / with the applied first "
        "move at its rate bound**",
        "",
        *grid(lambda c: f"{c['steps_with_bound_active_pct']:.0f} / {c['steps_at_rate_bound_pct']:.0f}"),
        "",
        "**Memory as stored (float64): Sx, Su1, Su, H and the constraint matrix, KiB**",
        "",
        *grid(lambda c: num(c["memory_bytes"]["total"] / 1024)),
        "",
        "Bytes = 8·(16P + 8P + 8PM + 4M² + 16M²) with 4 outputs, 4 states, 2 inputs: Sx 4P×4, Su1 4P×2, "
        "Su 4P×2M, H 2M×2M, A 8M×2M. Clarabel keeps its own sparse copies and factors besides.",
        "",
        "**Growth exponents**: least-squares slope of log(median time) on log(horizon), over the whole "
        "series and over its three largest horizons",
        "",
    ]
    rows = []
    names = {"step_us": "`MpcTask.step`", "solve_us": "Clarabel solve", "closed_form_us": "closed form",
             "build_us": "build for a new model"}  # fmt: skip
    for key, label in names.items():
        e = m["exponents"][key]
        for M, fits in e["vs_P"].items():
            rows.append([label, f"vs P, M = {M}", *_fits_row(fits, "P")])
        for P, fits in e["vs_M"].items():
            rows.append([label, f"vs M, P = {P}", *_fits_row(fits, "M")])
        j = e["joint"]
        rows.append([label, "both, every cell",
                     f"P^{j['exponent_P']:.2f} · M^{j['exponent_M']:.2f} (P {j['P_range'][0]}–{j['P_range'][1]}, "
                     f"M {j['M_range'][0]}–{j['M_range'][1]})", ""])  # fmt: skip
    me = m["memory_exponents"]["joint"]
    rows.append(["memory", "both, every cell", f"P^{me['exponent_P']:.2f} · M^{me['exponent_M']:.2f}", ""])
    lines += _table(["what", "against", "exponent (range)", "upper range"], rows)
    return lines


def _dmdc(results: dict) -> list[str]:
    d = results["dmdc"]
    rows = []
    for m in d["snapshots"]:
        row = [f"**{m:,}**"]
        for n in d["states"]:
            c = next(c for c in d["cells"] if c["states"] == n and c["snapshots"] == m)
            row.append(sp(c["fit_us"]["median"], 1e-3))
        rows.append(row)
    task = d["task_discovery"]
    rt = results["realtime"]["summary"]["tet"].get("dmdc_discovery_step")
    lines = [
        "## 2. DMDc discovery",
        "",
        f"`dmdc_node.dmdc.Dmdc().fit(X, U)` (rank check on unit-RMS rows, economy SVD of Ω = [X; U], "
        f"G = X′ V S⁻¹ U*) on {d['data']}; n states and 2 inputs.",
        "",
        "**Fit time, median per call, ms** (rows: snapshots; columns: states)",
        "",
        *_table(["snapshots \\ states"] + [str(n) for n in d["states"]], rows),
        "",
        "**Growth exponents**: least-squares slope of log(median time) on log(size), over the whole series "
        "and over its three largest sizes",
        "",
    ]
    erows = [["vs snapshots", f"n = {n}", *_fits_row(fits, "m")] for n, fits in d["exponents"]["vs_snapshots"].items()]
    erows += [["vs states", f"{int(m):,} snapshots", *_fits_row(fits, "n")]
              for m, fits in d["exponents"]["vs_states"].items()]  # fmt: skip
    lines += _table(["against", "fixed", "exponent (range)", "upper range"], erows)
    lines += [
        "",
        f"**The DMDc task's discovery step on the default scenario** (the step the real-time run pays at "
        f"{task['discovery_tick'] / 1000:g} s: {task['snapshots']} snapshot pairs of {task['regressors']} regressors "
        "— states, deflections, their slopes and the nuisance terms — conditioning, fit, the negative-eigenvalue "
        "check, and the identification report with its fit figures), timed in-process from the same state:",
        "",
        *_table(["step", "median", "p99", "of the 100 ms period"], [
            ["discovery", sp(task["discovery_us"]["median"], 1e-3, " ms"), sp(task["discovery_us"]["p99"], 1e-3, " ms"),
             pct(task["discovery_us"]["median"]["median"] / 1e5)],
            ["an ordinary sampling step", sp(task["ordinary_step_us"]["median"], unit=" us"),
             sp(task["ordinary_step_us"]["p99"], unit=" us"), pct(task["ordinary_step_us"]["median"]["median"] / 1e5)],
        ]),  # fmt: skip
    ]
    if rt:
        lines += ["", f"In the real run ({results['realtime']['summary']['scenario']}) the DMDc node's TET at its "
                      f"discovery step was {sp(rt['tet_us'], 1e-3, ' ms')} ({sp_pct(rt['fraction'])} of its "
                      "period)."]  # fmt: skip
    return lines


def _plant(results: dict) -> list[str]:
    p = results["plant"]
    py, ratio = p["python"], p["python_over_compiled"]
    tick_py, tick_c, tick_ratio = p["tick"]["python"], p["tick"]["compiled"], p["tick"]["python_over_compiled"]
    lock = p["lockstep"]
    return [
        "## 3. Plant step, the node's tick and lockstep simulation",
        "",
        *_table(["figure", "median", "p99", "beside"], [
            [f"`PlantTask.step`: 1 ms of flight (sensors and noise, phase logic, Heun on 16 states), Heun step "
             f"{p['implementation']}",
             sp(p["plant_step_us"]["median"], unit=" us"), sp(p["plant_step_us"]["p99"], unit=" us"),
             f"{sp_pct(p['plant_step_over_period'])} of the 1 ms period"],
            ["... with the Python Heun step (which the compiled one equals bit for bit)",
             sp(py["plant_step_us"]["median"], unit=" us"), sp(py["plant_step_us"]["p99"], unit=" us"),
             f"{sp(ratio['step'])}x the step above"],
            ["the step paced as the node paces it, one a millisecond",
             sp(p["paced_step_us"]["median"], unit=" us"), sp(p["paced_step_us"]["p99"], unit=" us"),
             f"Python Heun step: median {sp(py['paced_step_us']['median'], unit=' us')}, {sp(ratio['paced'])}x"],
            ["... and from cold caches: right after reading 64 MB of other memory (past the core's L2 and TLBs)",
             sp(p["cold_step_us"]["median"], unit=" us"), sp(p["cold_step_us"]["p99"], unit=" us"),
             f"{sp(p['cold_over_paced'])}x the paced step; max {sp(p['cold_step_us']['max'], unit=' us')}. "
             f"Python Heun step: median {sp(py['cold_step_us']['median'], unit=' us')}, {sp(ratio['cold'])}x; "
             f"max {sp(py['cold_step_us']['max'], unit=' us')}"],
            ["the node's tick in Python: `PlantTask.step` (Heun step compiled) and `PlantLog.add` (the row writes)",
             sp(tick_py["plant_step_us"]["median"], unit=" us"), sp(tick_py["plant_step_us"]["p99"], unit=" us"),
             f"paced median {sp(tick_py['paced_step_us']['median'], unit=' us')}, cold median "
             f"{sp(tick_py['cold_step_us']['median'], unit=' us')}, cold max {sp(tick_py['cold_step_us']['max'], unit=' us')}"],
            ["**the node's tick compiled** (plant_node/compiled_tick.py: the same bytes in one C call)",
             sp(tick_c["plant_step_us"]["median"], unit=" us"), sp(tick_c["plant_step_us"]["p99"], unit=" us"),
             f"{sp(tick_ratio['step'])}x faster; paced median {sp(tick_c['paced_step_us']['median'], unit=' us')} "
             f"({sp(tick_ratio['paced'])}x), cold median {sp(tick_c['cold_step_us']['median'], unit=' us')} "
             f"({sp(tick_ratio['cold'])}x), cold max {sp(tick_c['cold_step_us']['max'], unit=' us')}"],
            [f"`rt_target.sim.engine.simulate`, the {lock['sim_s']:g} s '{lock['scenario']}' scenario, controller "
             f"{lock['controller']} (plant 1 kHz, DMDc 10 Hz with its discovery, MPC 100 Hz from 50 s), the plant "
             f"{_clock_ticks(lock)}",
             f"{sp(lock['wall_s'], unit=' s')} wall", "", f"**{sp(lock['realtime_multiple'])}x real time**; "
             f"{_shares(lock['shares'])}"],
            ["... the plant tick by tick (`PlantTask.step`; `Engine(batch_clock=False)`, the same run bit for bit)",
             f"{sp(lock['tick_by_tick']['wall_s'], unit=' s')} wall", "",
             f"{sp(lock['tick_by_tick']['realtime_multiple'])}x real time"],
        ]),  # fmt: skip
        "",
        "The shares of the lockstep's wall time are each task's steps timed one by one in a third run (the plant's: "
        "its batches' setup and flight), the engine's the rest: routing, the readers' samples and frames, the trace.",
        "",
        f"Plant step over {p['ticks_per_repeat']} ticks of the training phase per repeat (open-loop excitation); "
        f"paced, {p['paced_pairs_per_repeat']} of each kind per repeat. A tick that finds its core's caches cold "
        "(the machine ran something else there) takes that much longer; the plant's ticks that overrun without a "
        "cyclictest stall look like such ticks (docs/soak.md).",
    ]


def _clock_ticks(lock: dict) -> str:
    """How the lockstep flew the plant: in batches, or tick by tick and why."""
    if lock["clock_ticks"] == "batches":
        return "in batches of compiled ticks, plant_node/lockstep.py"
    return f"{lock['clock_ticks']}"


def _shares(shares: dict) -> str:
    """The lockstep's wall time by task, largest first."""
    ordered = sorted(shares.items(), key=lambda item: -item[1]["median"])
    return "of its wall time: " + ", ".join(f"{name} {sp_pct(share)}" for name, share in ordered)


def _checks(results: dict) -> list[str]:
    c = results.get("checks")
    if not c:
        return []
    rows = []
    for kind, t in c["tag"].items():
        rows.append([f"{kind} ({t['bytes']} B): the tag (keyed BLAKE2b-128)", sp(t["tag"], unit=" us"),
                     f"encode, tag included: {sp(t['encode'], unit=' us')}; decode with verification: "
                     f"{sp(t['decode'], unit=' us')}"])  # fmt: skip
    sup = c["supervision"]
    rows.append(["the plant's supervision of the MPC command (`PlantTask.supervise`), per MPC effective tick",
                 sp(sup["supervise_per_mpc_tick_us"], unit=" us"),
                 f"**{sp(sup['supervise_per_plant_tick_us'], unit=' us')} a plant tick** (once every "
                 f"{results['plant'].get('mpc_period_ticks', 10) if 'plant' in results else 10} ticks); the compiled "
                 "tick's departure check is a few comparisons inside its C call (§ 3)"])  # fmt: skip
    rows.append(["the departure check in Python (the Python tick and the lockstep, every tick)",
                 sp(sup["departure_check_python_us"], unit=" us"), ""])
    return [
        "## 6. What the safety checks cost",
        "",
        "Per call, medians over the repeats (min-max): the tag every message carries and every receiver verifies "
        "(rt_target.transport.wire, docs/faults.md), and the plant's checks of what it takes from the MPC "
        "(plant_node/supervision.py).",
        "",
        *_table(["check", "median", "beside"], rows),
    ]


def _transport(results: dict) -> list[str]:
    t = results["transport"]
    rows = []
    for size, s in t["sizes"].items():
        label = "MPC sample" if size == "sample" else "DMDc frame (100 rows)"
        rows.append([label, str(s["bytes"]), sp(s["one_way_us"]["p50"]), sp(s["one_way_us"]["p99"]),
                     sp(s["one_way_us"]["max"]), str(s["lost"]), num(s["sender_put_us_p50"])])  # fmt: skip
    r = results["realtime"]["summary"]
    offset = r.get("mpc_offset_us")
    offset_text = (f"by design: the MPC is released {num(offset / 1e3)} ms after its tick" if offset else
                   "negative: the MPC is released with its tick, before the sample is out, and waits for it")
    names = {
        "sample_sent_to_mpc_release": f"sample sent → MPC release ({offset_text}; docs/rate-transitions.md)",
        "mpc_release_latency": "MPC release → wake-up (release latency)",
        "mpc_input_wait": "MPC wake-up → work start (waiting for the sample, and taking it from its subscriber)",
        "mpc_work_to_command_in_slot": "MPC work start → the command in the plant's slot (model updates due, the "
                                       "step with its QP, the put, the transit to the plant's I/O process)",
        "mpc_tet": "of which the MPC's TET (the above, and its records, but not the transit)",
        "total": "**total: sample sent → command in the plant's slot**",
    }  # fmt: skip
    e2e_rows = [[label, sp(r["end_to_end_us"][k]["p50"]), sp(r["end_to_end_us"][k]["p99"]),
                 sp(r["end_to_end_us"][k]["max"])] for k, label in names.items()]  # fmt: skip
    spare = r["ticks_to_spare"]
    rt_settings = t.get("realtime", {})
    applied = "; ".join(f"{role}: {', '.join((rep or {}).get('applied', []))}" for role, rep in rt_settings.items())
    return [
        "## 4. Transport: zenoh one-way latency and the end-to-end delay",
        "",
        f"Two processes (the sender as the plant node, the receiver as the MPC node, through `NodeRuntime`), "
        f"the run's session config (unix-domain socket, no scouting, low-latency transport, no shared memory), "
        f"{t['messages_per_repeat']} messages of each size per repeat at {t['rate_hz']} Hz on the plant's "
        "`FixedRateLoop`. One-way = receive time − the wire header's `sender_time_ns` (CLOCK_MONOTONIC, "
        "one clock for all processes of the machine); the receiver blocks on its subscriber.",
        "",
        *_table(["message", "bytes", "p50 us", "p99 us", "max us", "lost", "sender encode + put, p50 us"], rows),
        "",
        f"Settings applied — {applied}." if applied else "",
        "",
        f"**End-to-end delay in the real run** ({r['scenario']}, {r['duration_s']:g} s, "
        f"{', '.join(str(n) for n in r['commands_per_run'])} answered commands per run; from plant_io.npz's "
        "`sample_sent_ns` and `command_arrived_ns` and mpc.npz's timing). The command answering the sample of "
        "tick 10j is due at tick 10j + 10; `command_arrived_ns` is when the plant's I/O process wrote it into "
        "the plant's command slot.",
        "",
        *_table(["part", "p50 us", "p99 us", "max us"], e2e_rows),
        "",
        f"Commands reached the plant with {_ticks(spare['p50'])} plant ticks to spare at the median "
        f"(fewest {_ticks(spare['min'])}; 0 would be just in time); missing at their tick: "
        f"{', '.join(map(str, r['missing_commands']))}, "
        f"late: {', '.join(map(str, r['late_commands']))} (per run; those are not in the delay figures).",
    ]


def _ticks(s: dict) -> str:
    """A spread of tick counts, whole numbers."""
    if not s or s.get("median") is None:
        return "n/a"
    if s["min"] == s["max"]:
        return f"{s['median']:g}"
    return f"{s['median']:g} ({s['min']:g}–{s['max']:g})"


def _failed_attempts(results: dict) -> list[str]:
    failed = results["realtime"].get("failed_attempts") or []
    if not failed:
        return []
    return ["", f"Real-time attempts that failed and were run again ({len(failed)}): " + "; ".join(failed) + "."]


def _cyclictest_line(results: dict) -> str:
    ct = results.get("cyclictest")
    if not ct:
        return f"Machine noise floor: cyclictest not run{' (--quick)' if results['suite']['quick'] else ''}."
    if not ct.get("available"):
        return f"Machine noise floor: cyclictest unavailable ({ct.get('reason')})."
    lat = ct["latency_us"]
    return (f"Machine noise floor just before the runs: `cyclictest` (a C program, SCHED_FIFO 80, 1 kHz) on CPU "
            f"{ct['cpu']} for {ct['seconds']:g} s woke up p50 {num(lat['p50'])} us, p99 {num(lat['p99'])} us, max "
            f"{num(lat['max'])} us late, {ct['later_than_period']} wake-ups later than the 1 ms period: misses "
            "and the largest TETs of the runs are to be read against this VM's own stalls.")  # fmt: skip


def _tet(results: dict) -> list[str]:
    r = results["realtime"]["summary"]
    tet = r["tet"]
    runs = results["realtime"]["runs"]
    rows = []
    labels = {"plant": "plant (1 kHz)", "mpc": "MPC (100 Hz), every step", "dmdc": "DMDc (10 Hz), every step"}
    for task, label in labels.items():
        t = tet[task]
        period = runs[0]["tet"][task]["period_us"]
        rows.append([label, num(period / 1e3, " ms"), sp(t["tet_us"]["p50"]), sp(t["tet_us"]["p99"]),
                     sp(t["tet_us"]["max"]), sp_pct(t["p50"]), sp_pct(t["p99"]), sp_pct(t["max"]),
                     ", ".join(f"{s:.2f}" for s in t.get("max_at_s", [])), ", ".join(map(str, t["misses"]))])  # fmt: skip
    c = tet["mpc_control_phase"]
    rows.append(["MPC, control phase only (QP every step)", "10.0 ms", sp(c["tet_us"]["p50"]), sp(c["tet_us"]["p99"]),
                 sp(c["tet_us"]["max"]), sp_pct(c["p50"]), sp_pct(c["p99"]), sp_pct(c["max"]), "", ""])  # fmt: skip
    if "dmdc_discovery_step" in tet:
        dd = tet["dmdc_discovery_step"]
        rows.append(["DMDc, the discovery step", "100 ms", "", "", sp(dd["tet_us"]), "", "", sp_pct(dd["fraction"]),
                     "", ""])  # fmt: skip
    cores = r.get("cores") or {}
    where = ", ".join(f"{n} on CPU {c}" if c is not None else f"{n} unpinned" for n, c in cores.items())
    lines = [
        "## 5. TET as a fraction of the period",
        "",
        f"The default real-time run (`rt-target run`"
        f"{'' if r['scenario'] == 'thesis-default' else ', here the --quick 6 s scenario'}: "
        f"{where or 'core map of the scenario'}), from summary.json's "
        "`tasks.*.tet_us` and `rate_hz`; TET is a step's work, sleeping and waiting excluded. \"max at\" is the "
        "release of the step with the largest TET, in seconds from the run's start (the DMDc discovers its "
        f"model at {r.get('discovery_s', 0):g} s, the control phase starts at {r.get('control_start_s', 0):g} s).",
        "",
        *_table(["task", "period", "TET p50 us", "p99 us", "max us", "TET/period p50", "p99", "max",
                 "max at (s, per run)", "misses (per run)"], rows),  # fmt: skip
        "",
        _cyclictest_line(results),
        *_failed_attempts(results),
        "",
        "Thesis (sec. 5.3, Figure 5.33): on the Speedgoat (Intel Atom 1.6 GHz, 4 cores, Simulink Real-Time) the "
        "TET of every core stays well under its period, with a spike on the DMDc core at 25 s (identification) "
        "and a rise on the MPC core from 50 s (control). The thesis gives no TET numbers in its text, so the "
        "comparison is with that claim only.",
    ]
    return lines


def _notes(results: dict) -> list[str]:
    """Comparisons the figures invite, computed from them (each worded by what they show)."""
    notes = []
    exps = results["mpc"]["exponents"]
    step, build = exps["step_us"]["joint"], exps["build_us"]["joint"]
    if abs(step["exponent_P"]) < 0.15:
        notes.append(f"The MPC step hardly depends on the prediction horizon (P exponent {step['exponent_P']:.2f}, "
                     f"M exponent {step['exponent_M']:.2f}): the condensed QP has 2M variables and 8M inequalities "
                     f"whatever P is, so P is paid in the build for a new model (P exponent {build['exponent_P']:.2f}) "
                     "and in memory, not per step.")  # fmt: skip
    c = _cell(results, *TABLE_5_7)
    r = results["realtime"]["summary"]
    mpc_run = r["tet"]["mpc_control_phase"]["p50"]["median"]
    if c and mpc_run:
        in_run_us = mpc_run * 1e4
        ratio = in_run_us / c["step_us"]["median"]["median"]
        text = (f"The MPC node's TET in the real run's control phase (median {num(in_run_us, ' us')}) is "
                f"{num(ratio)}x the in-process `MpcTask.step` at the same horizons (median "
                f"{num(c['step_us']['median']['median'], ' us')}).")  # fmt: skip
        if ratio > 1.2:
            text += (" Besides the step, the node's work takes the model update and the sample from their "
                     "subscribers, publishes the command and a record batch; it shares its CPU with the DMDc, the "
                     "recorder and zenoh's I/O threads, and, running once every 10 ms, probably starts on cold "
                     "caches; the in-process figure times the step back to back.")  # fmt: skip
        notes.append(text)
    tet = r["tet"]
    dmdc_at = tet["dmdc"].get("max_at_s") or []
    if dmdc_at and all(abs(t - r.get("discovery_s", -1)) < 1e-9 for t in dmdc_at):
        notes.append(f"The DMDc's largest TET is its discovery step at {r['discovery_s']:g} s in every run "
                     f"({sp(tet['dmdc_discovery_step']['tet_us'], 1e-3, ' ms')}, "
                     f"{sp_pct(tet['dmdc_discovery_step']['fraction'])} of its period): the spike the thesis shows "
                     "on its DMDc core at 25 s (Figure 5.33).")  # fmt: skip
    together = [i + 1 for i, (a, b) in enumerate(zip(tet["plant"].get("max_at_s", []), tet["mpc"].get("max_at_s", [])))
                if abs(a - b) <= 0.01]  # fmt: skip
    if together:
        notes.append(f"In run{'s' if len(together) > 1 else ''} {', '.join(map(str, together))} the plant's and the "
                     "MPC's largest TETs fell in the same 10 ms although they run on different CPUs: both were held up "
                     "at once, which points at the machine (the VM) rather than at either task.")  # fmt: skip
    sample = results["transport"]["sizes"].get("sample")
    e2e = r["end_to_end_us"]
    if sample:
        share = sample["one_way_us"]["p50"]["median"] / e2e["total"]["p50"]["median"]
        lead = ("Transport is a small part of the end-to-end delay" if share < 0.25
                else "Transport weighs in the end-to-end delay")  # fmt: skip
        notes.append(f"{lead}: a sample's one-way p50 is {num(sample['one_way_us']['p50']['median'], ' us')}, the "
                     f"delay's p50 {num(e2e['total']['p50']['median'], ' us')}, of which the MPC's deliberate "
                     f"start offset {num(e2e['sample_sent_to_mpc_release']['p50']['median'], ' us')}, its work "
                     f"to the command in the plant's slot "
                     f"{num(e2e['mpc_work_to_command_in_slot']['p50']['median'], ' us')} (p50 of each part).")  # fmt: skip
    frame = results["transport"]["sizes"].get("frame")
    if sample and frame:
        f50, s50 = frame["one_way_us"]["p50"]["median"], sample["one_way_us"]["p50"]["median"]
        f99, s99 = frame["one_way_us"]["p99"]["median"], sample["one_way_us"]["p99"]["median"]
        lead = ("Message size matters little to zenoh on loopback" if max(f50 / s50, f99 / s99) < 1.5
                else "A DMDc frame costs zenoh more than a sample")  # fmt: skip
        notes.append(f"{lead}: one-way p50 {num(f50, ' us')} against {num(s50, ' us')} ({num(f50 / s50)}x), p99 "
                     f"{num(f99, ' us')} against {num(s99, ' us')} ({num(f99 / s99)}x), for {frame['bytes']} B "
                     f"against {sample['bytes']} B, both at 1 kHz (a run sends frames at 10 Hz).")  # fmt: skip
    return (["## Notes", ""] + [f"- {n}" for n in notes]) if notes else []


def _peers(results: dict) -> list[str]:
    """The same problems solved by others, in the same run (rt_target/apps/bench/peers.py)."""
    peers = results.get("peers")
    if not peers:
        return []
    lines = ["## Peers: the same problems solved by others, in the same run", ""]
    qp = peers.get("qp")
    if qp:
        names = {"clarabel": "Clarabel (the reference)", "daqp": "DAQP (dual active set, warm-started)",
                 "osqp": "OSQP (ADMM, tolerances 1e-9)"}  # fmt: skip
        rows = []
        for name, r in qp["solvers"].items():
            if "error" in r:
                rows.append([names.get(name, name), r["error"], "", "", ""])
                continue
            rows.append([names.get(name, name), num(r["median"]), num(r["p99"]), num(r["max_first_move_diff"]),
                         num(r["max_objective_diff"])])  # fmt: skip
        lines += [f"The MPC's QP ({qp['variables']} variables, {qp['inequalities']} inequalities), "
                  f"{qp['problems']} QPs of a clean default flight's control phase, each solved by each solver from "
                  "the same data (CPU time per solve, µs; differences against Clarabel's solution, whose own "
                  "distance from the optimum is up to ~4e-4 rad: docs/mpc.md):", "",
                  *_table(["solver", "median", "p99", "first move max abs diff (rad)", "objective max rel diff"],
                          rows), ""]  # fmt: skip
    d = peers.get("dmdc")
    if d:
        names = {"ours": "dmdc_node's Dmdc", "pydmd": "PyDMD's DMDc (full rank)", "numpy_lstsq": "numpy least squares"}
        rows = [[names[k], *(["—", "—", d[k]["error"]] if "error" in d[k] else
                             [num(d[k]["median"]), num(d[k]["p99"]), f"{d[k]['max_abs_diff']:.1e}"])]
                for k in names if k in d]  # fmt: skip
        lines += [f"DMDc fit on the same snapshots ({d['states']} states, 2 inputs, {d['snapshots']} snapshots; "
                  "µs per fit; largest difference of A and B from ours):", "",
                  *_table(["fit", "median", "p99", "max abs diff"], rows), ""]  # fmt: skip
    floor = peers.get("transport_floor")
    if floor:
        zen = results.get("transport", {}).get("sizes", {})
        rows = []
        for size in ("sample", "frame"):
            if size in floor and size in zen:
                z, f = zen[size]["one_way_us"], floor[size]
                rows.append([f"{'MPC sample' if size == 'sample' else 'DMDc frame'} ({floor[size]['bytes']} B)",
                             sp(z["p50"]), num(f["p50"]), sp(z["p99"]), num(f["p99"])])  # fmt: skip
        note = "" if floor.get("realtime") else " (the floor at normal priority: no root)"
        lines += ["Transport: our zenoh link against a raw AF_UNIX datagram between two processes (the floor: the "
                  "same bytes at the same rate, the receiver blocking on recv, the same CPUs and priorities)"
                  f"{note}; one-way µs:", "",
                  *_table(["message", "zenoh p50", "AF_UNIX p50", "zenoh p99", "AF_UNIX p99"], rows), ""]  # fmt: skip
    return lines


def markdown(results: dict) -> str:
    s = results["suite"]
    mode = "--quick " if s["quick"] else ""
    lines = [
        "# Benchmarks: what the target costs and how the cost grows",
        "",
        f"Generated by `rt-target bench {mode}--out BENCHMARKS.md` on {s['started']} in {s['wall_s'] / 60:.1f} min "
        f"({'quick: fewer steps and repeats' if s['quick'] else 'the full suite'}). Rerun it with the same command; "
        "`rt-target bench --quick` (about a minute) gives every figure with fewer steps and repeats, "
        "`--json` all of them as JSON.",
        *(["", f"**{_load_verdict(results)}**"] if _load_verdict(results) else []),
        "",
        *_machine(results),
        "",
        *_method(results),
        "",
        *_headline(results),
        "",
        *_mpc(results),
        "",
        *_dmdc(results),
        "",
        *_plant(results),
        "",
        *_transport(results),
        "",
        *_tet(results),
        "",
        *_checks(results),
        "",
        *_peers(results),
        *_notes(results),
    ]
    return "\n".join(lines).rstrip() + "\n"
