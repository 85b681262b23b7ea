"""The study's PNG figures, each the counterpart of a thesis figure, with means and spreads
over the noise seeds (a line for the mean, a band for ±1 std).

Each figure function takes the raw per-seed results (`runner.run_plan`; the element errors:
the aggregated cases) and returns a matplotlib Figure, or None when the study holds nothing
to draw for it; `study_figures` yields every figure with its file name and `write_figures`
saves them. Legends sit outside the axes, so they never hide a curve, and every shading,
limit line and unusual tick is named in a legend entry or an axis label.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from rt_target.core import thesis
from rt_target.core.modes import MODES
from rt_target.apps.study.cases import case_key, method
from rt_target.apps.study.thesis_printed import EIGENVALUES, TRUE_EIGENVALUES, thesis_element_errors

DPI = 150
LEGEND_PT = 9
COLORS = {"classic": "tab:gray", "thesis": "tab:purple", "default": "tab:blue", "iv": "tab:olive",
          "robust": "tab:red", "adaptive": "tab:orange"}  # fmt: skip
NOISE_COLORS = {"clean": "tab:blue", "medium": "tab:orange", "high": "tab:red"}
CONTROL_LINES = (("classic", None), ("mpc", "default"), ("mpc", "robust"))
STATES = ("beta", "p", "r", "phi")
UNITS = {"beta": "deg", "p": "deg/s", "r": "deg/s", "phi": "deg"}
SURFACES = {"da": "aileron", "dr": "rudder"}
MODE_NAMES = {"dutch_roll": "Dutch roll", "roll": "roll", "spiral": "spiral"}
MODE_MARKERS = {"dutch_roll": "o", "roll": "s", "spiral": "^"}
FRAME_RE, FRAME_IM = (6.0, 1.5), 3.0  # the eigenvalue plots' largest frame: Re in [-6, 1.5], |Im| <= 3
PHASE_COLORS = {"training": "tab:blue", "validation": "tab:orange", "control": "tab:green"}


def _label(controller: str, method_key: str | None) -> str:
    return "classic law" if controller == "classic" else f"MPC, {method(method_key).label}"


def _color(controller: str, method_key: str | None) -> str:
    return COLORS["classic" if controller == "classic" else method_key]


def _figure(figsize, nrows=1, ncols=1, **kwargs):
    """A Figure on its own Agg canvas (no pyplot state), laid out so that legends outside
    the axes get their room."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def _legend(fig, axes, extra=(), where="outside right upper", **kwargs) -> None:
    """One legend for the figure, outside the axes: every labelled artist of `axes` (one
    entry per label) and the `extra` proxy handles."""
    entries: dict[str, object] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            entries.setdefault(label, handle)
    for handle in extra:
        entries.setdefault(handle.get_label(), handle)
    fig.legend(list(entries.values()), list(entries), loc=where, fontsize=LEGEND_PT, **kwargs)


def _beside(ax, handles=None) -> None:
    """The axes' own legend, right of it, top-aligned."""
    kwargs = {} if handles is None else {"handles": handles}
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=LEGEND_PT, **kwargs)


def _band_note(n_seeds: int) -> list:
    """The legend entry that says what a line's shading is (drawn only with several seeds)."""
    if n_seeds < 2:
        return []
    return [Patch(color="0.5", alpha=0.25, lw=0, label=f"shading around a line: ±1 std over {n_seeds} seeds")]


def _stack(raw: dict, noise: str, key: str, pick) -> np.ndarray | None:
    rows = [pick(s["cases"][key]) for s in raw["seeds"] if s["noise"] == noise and key in s["cases"]]
    rows = [r for r in rows if r is not None]
    return np.array(rows, dtype=float) if rows else None


def _band(ax, t, stack, color, label, lw=1.0):
    mean = stack.mean(axis=0)
    ax.plot(t, mean, color=color, lw=lw, label=label)
    if stack.shape[0] > 1:
        std = stack.std(axis=0)
        ax.fill_between(t, mean - std, mean + std, color=color, alpha=0.25, lw=0)


def _seeds(raw: dict, noise: str) -> int:
    return sum(1 for s in raw["seeds"] if s["noise"] == noise)


def _facts(raw: dict) -> dict:
    """The phase ends and surface limits of the flight (the same for every seed)."""
    return raw["seeds"][0]


def _control_bands(raw: dict, noise: str, axes, names, **style) -> bool:
    """Mean and spread over seeds of each control-phase series in `names`, one axis each,
    for every controller line; False when no case of this noise has series."""
    drawn = False
    for controller, method_key in CONTROL_LINES:
        key = case_key(noise, controller, method_key)
        t = _stack(raw, noise, key, lambda c: c["series"]["t_s"])
        if t is None:
            continue
        drawn = True
        for ax, name in zip(axes, names):
            _band(ax, t[0], _stack(raw, noise, key, lambda c, n=name: c["series"][n]), _color(controller, method_key),
                  _label(controller, method_key), **style)  # fmt: skip
    return drawn


def control_response(raw: dict, noise: str) -> Figure | None:
    """Figures 5.17, 5.22, 5.26: the control phase's p, beta and phi for both controllers."""
    fig, axes = _figure((10, 7), 3, 1, sharex=True)
    if not _control_bands(raw, noise, axes, ("p", "beta", "phi")):
        return None
    first = next(s for s in raw["seeds"] if s["noise"] == noise)
    any_case = next(iter(first["cases"].values()))["series"]
    axes[0].plot(any_case["t_s"], any_case["p_com"], "k--", lw=0.8, label="p_com: roll-rate command")
    limit = thesis_beta_limit()
    axes[1].axhspan(-limit, limit, color="tab:green", alpha=0.12, label=f"green shading: |beta| <= {limit:g} deg (Table 5.6)")
    for ax, name in zip(axes, ("p", "beta", "phi")):
        ax.set_ylabel(f"{name} [{UNITS[name]}]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"Control phase, {noise} data: mean and ±1 std over {_seeds(raw, noise)} seed(s)")
    _legend(fig, axes, _band_note(_seeds(raw, noise)))
    return fig


def thesis_beta_limit() -> float:
    from plant_node.metrics import REQUIREMENTS

    return REQUIREMENTS["beta_max_deg_max"]


def actuators(raw: dict, noise: str) -> Figure | None:
    """Figures 5.18-5.19, 5.23-5.24, 5.27-5.28: deflections and rates in the control phase,
    with each surface's deflection and rate limits."""
    fig, axes = _figure((10, 8.5), 4, 1, sharex=True)
    if not _control_bands(raw, noise, axes, ("da", "dr", "da_rate", "dr_rate"), lw=0.7):
        return None
    limits = _facts(raw)["surface_limits"]
    rows = (("da", "deflection_deg", "deg", ""), ("dr", "deflection_deg", "deg", ""),
            ("da", "rate_dps", "deg/s", " rate"), ("dr", "rate_dps", "deg/s", " rate"))  # fmt: skip
    for i, (ax, (surface, key, unit, what)) in enumerate(zip(axes, rows)):
        value = limits[surface][key]
        ax.axhline(value, color="k", ls="--", lw=0.8, label=f"{SURFACES[surface]}{what} limit ±{value:g} {unit}")
        ax.axhline(-value, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{surface}{what} [{unit}]")
        ax.grid(alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        _beside(ax, handles + _band_note(_seeds(raw, noise)) if i == 0 else handles[-1:])
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"Actuator activity, control phase, {noise} data ({_seeds(raw, noise)} seed(s))")
    return fig


def fits(raw: dict, noise: str, methods=("thesis", "default", "iv")) -> Figure | None:
    """Figures 5.4, 5.8, 5.11: the discovered model's free run over training and validation."""
    fig, axes = _figure((11, 8.5), 4, 2, sharex="col")
    drawn = False
    first_seed = next((s["seed"] for s in raw["seeds"] if s["noise"] == noise), None)
    frames = {}
    for j, window in enumerate(("training", "validation")):
        for m in methods:
            key = case_key(noise, "mpc", m)
            # A seed whose discovery failed has no fit: None, and _stack leaves it out.
            pick = lambda c, field, w=window: ((c["fit"] or {}).get(w) or {}).get(field)  # noqa: E731
            t = _stack(raw, noise, key, lambda c: pick(c, "t_s"))
            if t is None:
                continue
            drawn = True
            predicted = _stack(raw, noise, key, lambda c: pick(c, "predicted"))
            if m == methods[-1]:
                measured = _stack(raw, noise, key, lambda c: pick(c, "measured"))[0]
                for i in range(4):
                    axes[i, j].plot(t[0], measured[:, i], color="k", lw=0.6, label=f"measured samples (seed {first_seed})")
                    frames[i, j] = np.nanmin(measured[:, i]), np.nanmax(measured[:, i])
            for i in range(4):
                _band(axes[i, j], t[0], predicted[:, :, i], COLORS[m], f"free run, {method(m).label}", lw=0.8)
    if not drawn:
        return None
    # At most one sample range beyond the samples: a diverging free run leaves the frame
    # instead of flattening every other curve to a line.
    for (i, j), (lo, hi) in frames.items():
        span = max(hi - lo, 1e-3)
        auto_lo, auto_hi = axes[i, j].get_ylim()
        axes[i, j].set_ylim(max(auto_lo, lo - span), min(auto_hi, hi + span))
    for i, name in enumerate(STATES):
        axes[i, 0].set_ylabel(f"{name} [{UNITS[name]}]")
        for j in range(2):
            axes[i, j].grid(alpha=0.3)
    axes[0, 0].set_title(f"Training, {noise} data: free run of the discovered model")
    axes[0, 1].set_title("Validation")
    for j in range(2):
        axes[-1, j].set_xlabel("t [s]")
    _legend(fig, axes, _band_note(_seeds(raw, noise)), where="outside lower center", ncol=3)
    return fig


def element_errors(cases: dict, noise: str, methods=("default", "iv")) -> Figure | None:
    """Figures 5.5, 5.9, 5.12: eq 5.5 per element of A_d and B_d, log scale, means dashed."""
    theirs = thesis_element_errors(noise)
    fig, axes = _figure((12.5, 4.4), 1, 2, gridspec_kw={"width_ratios": [2, 1]})
    series = [("thesis (eqs 5.3-5.9 as printed)", COLORS["thesis"], theirs["A_d"], theirs["B_d"], None, None)]
    for m in methods:
        entry = cases.get(case_key(noise, "mpc", m))
        errors = (entry or {}).get("identification", {}).get("element_error_pct") if entry else None
        if not errors or not isinstance(errors.get("A_d"), dict):
            continue
        series.append((method(m).label, COLORS[m], np.array(errors["A_d"]["mean"], dtype=float),
                       np.array(errors["B_d"]["mean"], dtype=float), np.array(errors["A_d"]["std"], dtype=float),
                       np.array(errors["B_d"]["std"], dtype=float)))  # fmt: skip
    width = 0.8 / len(series)
    axes_of = ((axes[0], 2, "A_d", "element ij = row i, column j (i, j: beta, p, r, phi)"),
               (axes[1], 3, "B_d", "element ij (i: beta, p, r, phi; j: da, dr)"))  # fmt: skip
    for ax, idx, name, xlabel in axes_of:
        for k, s in enumerate(series):
            values = np.asarray(s[idx], dtype=float).ravel()
            std = None if s[idx + 2] is None else np.asarray(s[idx + 2], dtype=float).ravel()
            x = np.arange(values.size) + (k - (len(series) - 1) / 2) * width
            ax.bar(x, np.nan_to_num(values, nan=0.0), width, yerr=std, color=s[1], label=s[0], error_kw={"lw": 0.6})
            ax.axhline(np.nanmean(values), color=s[1], ls="--", lw=0.8)
        rows, cols = (4, 4) if name == "A_d" else (4, 2)
        ax.set_xticks(range(rows * cols), [f"{i + 1}{j + 1}" for i in range(rows) for j in range(cols)], fontsize=8)
        ax.set_xlabel(xlabel)
        ax.set_yscale("log")
        ax.set_ylim(1e-2, 1e4)
        ax.set_title(f"{name} element error (eq 5.5) [%], {noise}")
        ax.grid(alpha=0.3, axis="y")
    notes = [Line2D([], [], color="k", ls="--", lw=0.8, label="dashed: mean over the elements (eq 5.6), bar colour"),
             Line2D([], [], color="k", marker="|", ms=10, ls="none", label="error bar: ±1 std over the seeds")]  # fmt: skip
    _legend(fig, axes, notes, where="outside lower center", ncol=3)
    return fig


def _roots(ident: dict) -> tuple[dict, list]:
    """A model's continuous eigenvalues by mode (the identification's own labelling,
    `rt_target.core.modes`; a pair's upper root), and the roots no mode was named after."""
    named = {m: complex(*ident["modes"][m]["eigenvalue"]) for m in MODES}
    taken = list(named.values()) + [z.conjugate() for z in named.values()]
    rest = [complex(*z) for z in ident["eigenvalues_continuous"]]
    rest = [z for z in rest if min(abs(z - w) for w in taken) > 1e-9 * max(1.0, abs(z))]
    return named, rest


def eigenvalues(raw: dict, noises, methods=("default", "iv")) -> Figure | None:
    """Figures 5.6, 5.10, 5.13: continuous eigenvalues, Table 4.4 and the thesis's beside ours,
    each named after its mode."""
    fig, axes = _figure((4.2 * len(noises) + 2.6, 4.4), 1, len(noises), squeeze=False)
    unnamed = False
    for ax, noise in zip(axes[0], noises):
        for m in methods:
            key = case_key(noise, "mpc", m)
            for s in raw["seeds"]:
                ident = s["noise"] == noise and s["cases"].get(key, {}).get("data", {}).get("identification")
                if not (ident and ident.get("modes")):
                    continue
                named, rest = _roots(ident)
                for mode, z in named.items():
                    ax.plot([z.real, z.real], [z.imag, -z.imag], MODE_MARKERS[mode], ms=3.5, color=COLORS[m], alpha=0.6,
                            label=method(m).label)  # fmt: skip
                if rest:
                    unnamed = True
                    ax.plot([z.real for z in rest], [z.imag for z in rest], "D", ms=3, color=COLORS[m], alpha=0.6)
        for name, ref in TRUE_EIGENVALUES.items():
            ax.plot([ref.real, ref.real], [ref.imag, -ref.imag], "k+", ms=10, label="true (Table 4.4)")
            below = name == "spiral"  # roll and spiral lie close on the real axis: one name above, one below
            ax.annotate(MODE_NAMES[name], (ref.real, ref.imag), xytext=(0, -15 if below else 9), textcoords="offset points",
                        ha="center", fontsize=9)  # fmt: skip
        for name, z in EIGENVALUES[noise].items():
            ax.plot([z.real, z.real], [z.imag, -z.imag], "x", color=COLORS["thesis"], ms=8, label="thesis, printed (Tables 5.1, 5.4, 5.5)")
            if abs(z - TRUE_EIGENVALUES[name]) > 0.3:  # far from the truth: name it where it lies
                ax.annotate(f"{MODE_NAMES[name]} (thesis)", (z.real, z.imag), xytext=(0, -15), textcoords="offset points",
                            ha="center", fontsize=9, color=COLORS["thesis"])  # fmt: skip
        # Every root in the frame, up to a bound past which the modes near the origin would
        # shrink to a point: a wild model's roots beyond it are counted in the x label.
        lim = ax.dataLim
        x0, x1 = max(min(-3.4, lim.x0 - 0.2), -FRAME_RE[0]), min(max(0.5, lim.x1 + 0.2), FRAME_RE[1])
        y1 = min(max(2.0, lim.y1 + 0.5), FRAME_IM)
        ax.set_xlim(x0, x1)
        ax.set_ylim(-y1, y1)
        points = {(x, y) for line in ax.get_lines() for x, y in line.get_xydata()}
        beyond = sum(1 for x, y in points if not (x0 <= x <= x1 and -y1 <= y <= y1))
        ax.axvline(0, color="k", lw=0.5)
        ax.set_title(f"{noise} data")
        ax.set_xlabel("Re [1/s]" + (f"; {beyond} roots beyond the frame" if beyond else ""))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("Im [rad/s]")
    fig.suptitle("Continuous eigenvalues of the discovered models")
    shapes = [(MODE_MARKERS[m], f"{MODE_NAMES[m]} root (ours)") for m in MODES if methods]
    shapes += [("D", "a root no mode is named after (ours)")] if unnamed else []
    shapes = [Line2D([], [], color="0.4", marker=marker, ls="none", label=label) for marker, label in shapes]
    _legend(fig, axes, shapes)
    return fig


def per_seed(raw: dict, noises, methods) -> Figure | None:
    """|beta|max and the roll-mode error of every seed, per case: the spread behind the means."""
    from rt_target.apps.study.report import SPEC_ROLL_LIMIT_PCT

    fig, axes = _figure((11, 4.6), 1, 2)
    groups = [("classic", None)] + [("mpc", m) for m in methods]
    for n_i, noise in enumerate(noises):
        for g_i, (controller, m) in enumerate(groups):
            key = case_key(noise, controller, m)
            x0 = n_i * (len(groups) + 1) + g_i
            betas = [s["cases"][key]["data"]["metrics"]["beta_max_deg"] for s in raw["seeds"] if s["noise"] == noise and key in s["cases"]]
            axes[0].plot([x0] * len(betas), betas, "o", ms=3, color=_color(controller, m), alpha=0.7, label=_label(controller, m))
            if controller == "mpc":
                rolls = [s["cases"][key]["data"]["identification"]["mode_error_pct"]["roll"] for s in raw["seeds"]
                         if s["noise"] == noise and key in s["cases"] and "mode_error_pct" in s["cases"][key]["data"].get("identification", {})]  # fmt: skip
                axes[1].plot([x0] * len(rolls), rolls, "o", ms=3, color=_color(controller, m), alpha=0.7)
    ticks = [n_i * (len(groups) + 1) + (len(groups) - 1) / 2 for n_i in range(len(noises))]
    for ax in axes:
        ax.set_xticks(ticks, noises)
        ax.set_xlabel("noise case; a column of seeds per case, by colour")
        ax.grid(alpha=0.3, axis="y")
    limit = thesis_beta_limit()
    axes[0].axhline(limit, color="tab:green", ls="--", lw=1, label=f"|beta| max bound {limit:g} deg (Table 5.6)")
    axes[0].set_ylabel("|beta| max [deg]")
    axes[1].set_yscale("log")
    axes[1].axhline(SPEC_ROLL_LIMIT_PCT, color="tab:green", ls="-.", lw=1,
                    label=f"roll-mode error bound {SPEC_ROLL_LIMIT_PCT:g} % (high noise)")  # fmt: skip
    for noise_i, noise in enumerate(noises):
        ref = thesis.MODE_ERROR_PCT[noise]["roll"]
        axes[1].plot(ticks[noise_i], ref, "x", color=COLORS["thesis"], ms=9, label="thesis's roll-mode error (Tables 5.1, 5.4, 5.5)")
    axes[1].set_ylabel("roll-mode eigenvalue error [%]")
    _legend(fig, axes, where="outside lower center", ncol=3)
    return fig


def adaptive_history(raw: dict, noises) -> Figure | None:
    """The adaptive model's mode errors each time it is republished."""
    fig, axes = _figure((11, 4.4), 1, 2)
    drawn = False
    for noise in noises:
        key = case_key(noise, "mpc", "adaptive")
        runs = [s["cases"][key]["data"]["identification"].get("adaptive") for s in raw["seeds"]
                if s["noise"] == noise and key in s["cases"]]  # fmt: skip
        runs = [r for r in runs if r and r["history"]]
        if not runs:
            continue
        drawn = True
        length = min(len(r["history"]) for r in runs)
        t = np.array([h["tick"] for h in runs[0]["history"][:length]]) * runs[0].get("tick_s", 1e-3)
        for ax, mode in zip(axes, ("roll", "dutch_roll")):
            stack = np.array([[h["mode_error_pct"][mode] for h in r["history"][:length]] for r in runs])
            _band(ax, t, stack, NOISE_COLORS[noise], f"{noise} data")
    if not drawn:
        return None
    control = _facts(raw)["phases_s"]["validation_end"]
    for ax, mode in zip(axes, ("roll-mode", "Dutch roll")):
        ax.axvline(control, color="k", lw=0.8, ls=":", label=f"control phase starts ({control:g} s)")
        ax.set_xlabel("t [s] at which the model was published")
        ax.set_ylabel(f"{mode} eigenvalue error [%]")
        ax.grid(alpha=0.3)
    n_seeds = max(_seeds(raw, n) for n in noises)
    _legend(fig, axes, _band_note(n_seeds), where="outside lower center", ncol=3)
    return fig


def all_phases(raw: dict, noises) -> Figure | None:
    """Figures 5.7 and 5.16/5.21/5.25: one seed's whole flight, measured beta and p beside the truth."""
    firsts = [next((s for s in raw["seeds"] if s["noise"] == n and "prefix_series" in s), None) for n in noises]
    if not any(firsts):
        return None
    fig, axes = _figure((4.2 * len(noises), 7.5), 3, len(noises), sharex=True, squeeze=False)
    phases = _facts(raw)["phases_s"]
    spans = (("training", 0.0, phases["training_end"]), ("validation", phases["training_end"], phases["validation_end"]),
             ("control", phases["validation_end"], phases["end"]))  # fmt: skip
    for j, (noise, first) in enumerate(zip(noises, firsts)):
        if first is None:
            continue
        pre = first["prefix_series"]
        robust = first["cases"].get(case_key(noise, "mpc", "robust")) or next(iter(first["cases"].values()))
        ctl = robust["series"]
        for i, (name, col) in enumerate((("beta", 0), ("p", 1), ("phi", 3))):
            ax = axes[i, j]
            ax.plot(pre["t_s"], pre["measured"][:, col], color="0.6", lw=0.5, label="measured")
            ax.plot(pre["t_s"], pre[name], color="k", lw=0.7, label="true")
            ax.plot(ctl["t_s"], ctl[name], color=COLORS["robust"], lw=0.7, label="true, control phase (MPC, IV DMDc + Kalman)")
            for phase, lo, hi in spans:
                ax.axvspan(lo, hi, color=PHASE_COLORS[phase], alpha=0.08, lw=0, zorder=0,
                           label=f"shading: {phase} phase ({lo:g}-{hi:g} s)")  # fmt: skip
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{name} [{UNITS[name]}]")
        axes[0, j].set_title(f"{noise}, seed {first['seed']}")
        axes[-1, j].set_xlabel("t [s]")
    _legend(fig, axes, where="outside lower center", ncol=3)
    return fig


def _sampling_axis(ax, intervals) -> None:
    """A log interval axis ticked at the intervals, the thesis's 0.1 s dotted if in range."""
    ax.set_xscale("log")
    ax.set_xticks(intervals, [f"{i:g}" for i in intervals])
    ax.minorticks_off()
    if min(intervals) <= 0.1 <= max(intervals):
        ax.axvline(0.1, color="k", ls=":", lw=0.9, label="0.1 s: the thesis's DMDc interval (Figure A.1)")
    ax.grid(alpha=0.3)


def _sampling_line(ax, intervals, nodes, n_seeds: int, color, label, what, log=False, slot=0) -> tuple[bool, bool]:
    """One method's mean over the seeds at each interval, shaded from the smallest to the
    largest seed; an X where some seeds have no figure (no model, or not the MPC's flight),
    near the top edge where none has (one row per method `slot`, so none hides another).
    Returns (some missing, all missing somewhere)."""
    stats = [what(node) or {} for node in nodes]
    mean = np.array([np.nan if s.get("mean") is None else s["mean"] for s in stats], dtype=float)
    lo = np.array([np.nan if s.get("min") is None else s["min"] for s in stats], dtype=float)
    hi = np.array([np.nan if s.get("max") is None else s["max"] for s in stats], dtype=float)
    n = np.array([s.get("n", 0) for s in stats])
    if log:  # an error of exactly 0 has no place on a log axis
        mean, lo, hi = (np.where(a > 0, a, np.nan) for a in (mean, lo, hi))
    x = np.asarray(intervals, dtype=float)
    ax.plot(x, mean, "o-", color=color, lw=1.2, ms=4, label=label)
    if n_seeds > 1:
        ax.fill_between(x, lo, hi, color=color, alpha=0.18, lw=0)
    partial = (n < n_seeds) & np.isfinite(mean)
    ax.plot(x[partial], mean[partial], "X", color=color, ms=9, mec="k", mew=0.6)
    none = n == 0
    ax.plot(x[none], np.full(none.sum(), 0.95 - 0.08 * slot), "X", color=color, ms=9, mec="k", mew=0.6,
            transform=ax.get_xaxis_transform())  # fmt: skip
    return bool(partial.any()), bool(none.any())


def _sampling_notes(n_seeds: int, partial: bool, none: bool, some: str, nothing: str) -> list:
    notes = []
    if n_seeds > 1:
        notes.append(Patch(color="0.5", alpha=0.25, lw=0, label=f"shading: smallest to largest of {n_seeds} seeds"))
    if partial:
        notes.append(Line2D([], [], color="0.5", marker="X", mec="k", ls="none", label=f"X on a line: {some}"))
    if none:
        notes.append(Line2D([], [], color="0.5", marker="X", mec="k", ls="none", label=f"X at the top: {nothing}"))
    return notes


def sampling_errors(raw: dict) -> Figure | None:
    """Appendix A (Figure A.1) and past it: each method's eigenvalue errors, mean over the
    modes and per mode, against the DMDc's sampling interval, per noise case."""
    from rt_target.apps.study.sampling import sampling_section

    section = sampling_section(raw)
    if section is None:
        return None
    noises = list(section["identification"])
    intervals = section["intervals_s"]
    panels = (("mee_per_s", "MEE: mean |lambda - lambda_true| [1/s]"),) + tuple(
        (m, MODE_NAMES[m] + " mode: error [%]") for m in MODES)  # fmt: skip
    fig, axes = _figure((13, 2.5 * len(noises) + 1.6), len(noises), len(panels), squeeze=False, sharex=True)
    partial = none = False
    for i, noise in enumerate(noises):
        n_seeds = len(section["seeds"][noise])
        for j, (what, title) in enumerate(panels):
            ax = axes[i, j]
            for slot, m in enumerate(section["methods"]):
                nodes = [section["identification"][noise][m][k] for k in map(_key, intervals)]
                pick = ((lambda node, w=what: node.get(w)) if what == "mee_per_s" else
                        (lambda node, w=what: (node.get("mode_error_vs_plant_jacobian_pct") or {}).get(w)))  # fmt: skip
                some, every = _sampling_line(ax, intervals, nodes, n_seeds, COLORS[m], method(m).label, pick, log=True,
                                             slot=slot)  # fmt: skip
                partial, none = partial or some, none or every
            ax.set_yscale("log")
            _sampling_axis(ax, intervals)
            ax.set_title(f"{noise}: {title}", fontsize=10)
            if j == 0:
                ax.set_ylabel(f"{noise} data")
    n = max(len(v) for v in section["seeds"].values())
    for ax in axes[-1]:
        ax.set_xlabel("DMDc sampling interval [s]")
    fig.suptitle("Continuous eigenvalue error of the discovered model against the DMDc's sampling interval "
                 "(truth: the plant's trim linearisation; mean over the seeds)")  # fmt: skip
    notes = _sampling_notes(n, partial, none, "the mean of the seeds whose DMDc published a model",
                            "no seed's DMDc published a model")  # fmt: skip
    _legend(fig, axes, notes, where="outside lower center", ncol=3)
    return fig


def sampling_control(raw: dict) -> Figure | None:
    """What the MPC flies with each interval's model: the Table 5.6 criteria against the interval."""
    from plant_node.metrics import REQUIREMENTS
    from rt_target.apps.study.sampling import sampling_section

    section = sampling_section(raw)
    if section is None or not section["flights"]:
        return None
    noises = list(section["flights"])
    intervals = section["intervals_s"]
    rows = (("tau_r_s", "tau_r [s]", REQUIREMENTS["tau_r_s_max"], "tau_r <= {:g} s (Table 5.6)"),
            ("p_max_dps", "|p| max [deg/s]", REQUIREMENTS["p_max_dps_min"], "|p| max >= {:g} deg/s (Table 5.6)"),
            ("beta_max_deg", "|beta| max [deg]", REQUIREMENTS["beta_max_deg_max"], "|beta| max <= {:g} deg (Table 5.6)"))  # fmt: skip
    fig, axes = _figure((max(11.0, 4.2 * len(noises) + 1.0), 8.5), len(rows), len(noises), squeeze=False, sharex=True)
    partial = none = False
    for j, noise in enumerate(noises):
        n_seeds = len(section["flight_seeds"][noise])
        for i, (what, ylabel, bound, bound_label) in enumerate(rows):
            ax = axes[i, j]
            for slot, m in enumerate(section["methods"]):
                nodes = [section["flights"][noise][m][k] for k in map(_key, intervals)]
                some, every = _sampling_line(ax, intervals, nodes, n_seeds, COLORS[m], f"MPC, {method(m).label}",
                                             lambda node, w=what: node.get(w), slot=slot)  # fmt: skip
                partial, none = partial or some, none or every
            ax.axhline(bound, color="tab:green", ls="--", lw=1, label=bound_label.format(bound))
            _sampling_axis(ax, intervals)
            if j == 0:
                ax.set_ylabel(ylabel)
        axes[0, j].set_title(f"{noise} data, {len(section['flight_seeds'][noise])} seed(s)")
        axes[-1, j].set_xlabel("DMDc sampling interval [s]")
    ts = f"T_s = {section['mpc_ts_s']:g} s" if section.get("mpc_ts_s") else "sample time"
    fig.suptitle(f"The MPC (its own {ts}) flying each interval's model, converted exactly to its sample time")
    n = max(len(v) for v in section["flight_seeds"].values())
    notes = _sampling_notes(n, partial, none, "the mean of the flights the MPC flew throughout",
                            "no flight the MPC flew throughout (it reverted, departed or had no model)")  # fmt: skip
    _legend(fig, axes, notes, where="outside lower center", ncol=2)
    return fig


def _key(interval_s: float) -> str:
    from rt_target.apps.study.sampling import interval_key

    return interval_key(interval_s)



def study_figures(raw: dict, cases: dict, noises, methods):
    """(file name, Figure) of every figure the study holds something for, in the report's order."""
    ident = [m for m in ("thesis", "default", "iv") if m in methods]
    yield "eigenvalues.png", eigenvalues(raw, noises, ident)
    for noise in noises:
        yield f"element_errors_{noise}.png", element_errors(cases, noise, [m for m in ("default", "iv") if m in methods])
        yield f"fits_{noise}.png", fits(raw, noise, tuple(ident))
        yield f"control_{noise}.png", control_response(raw, noise)
        yield f"actuators_{noise}.png", actuators(raw, noise)
    yield "per_seed.png", per_seed(raw, noises, methods)
    yield "adaptive.png", adaptive_history(raw, noises)
    yield "all_phases.png", all_phases(raw, noises)
    yield "sampling.png", sampling_errors(raw)
    yield "sampling_control.png", sampling_control(raw)
    from rt_target.apps.study.change import tracking_figure  # it draws with this module's helpers

    yield "change.png", tracking_figure(raw, noises)


def write_figures(out: Path, raw: dict, cases: dict, noises, methods) -> list[str]:
    """Saves every figure of `study_figures` into `out`; returns the file names written."""
    names = []
    for name, fig in study_figures(raw, cases, noises, methods):
        if fig is not None:
            fig.savefig(out / name, dpi=DPI)
            names.append(name)
    return names
