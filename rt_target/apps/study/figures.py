"""The study's PNG figures, each the counterpart of a thesis figure, with means and spreads
over the noise seeds (a line for the mean, a band for +-1 std).

Every function takes the raw per-seed results (`runner.run_plan`) and writes one file,
returning its name, or None when the study holds nothing to draw for it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rt_target.core import thesis  # noqa: E402
from rt_target.apps.study.cases import case_key, method  # noqa: E402
from rt_target.apps.study.thesis_printed import EIGENVALUES, TRUE_EIGENVALUES, thesis_element_errors  # noqa: E402

DPI = 72
COLORS = {"classic": "tab:gray", "thesis": "tab:purple", "default": "tab:blue", "iv": "tab:olive",
          "robust": "tab:red", "adaptive": "tab:orange"}  # fmt: skip
CONTROL_LINES = (("classic", None), ("mpc", "default"), ("mpc", "robust"))
STATES = ("beta", "p", "r", "phi")
UNITS = {"beta": "deg", "p": "deg/s", "r": "deg/s", "phi": "deg"}


def _label(controller: str, method_key: str | None) -> str:
    return "classic law" if controller == "classic" else f"MPC, {method(method_key).label}"


def _color(controller: str, method_key: str | None) -> str:
    return COLORS["classic" if controller == "classic" else method_key]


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


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    return name


def _seeds(raw: dict, noise: str) -> int:
    return sum(1 for s in raw["seeds"] if s["noise"] == noise)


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


def control_response(raw: dict, noise: str, out: Path) -> str | None:
    """Figures 5.17, 5.22, 5.26: the control phase's p, beta and phi for both controllers."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    if not _control_bands(raw, noise, axes, ("p", "beta", "phi")):
        plt.close(fig)
        return None
    first = next(s for s in raw["seeds"] if s["noise"] == noise)
    any_case = next(iter(first["cases"].values()))["series"]
    axes[0].plot(any_case["t_s"], any_case["p_com"], "k--", lw=0.8, label="p_com")
    axes[1].axhspan(-thesis_beta_limit(), thesis_beta_limit(), color="tab:green", alpha=0.12, label="|beta| <= 2 deg")
    for ax, name in zip(axes, ("p", "beta", "phi")):
        ax.set_ylabel(f"{name} [{UNITS[name]}]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    axes[1].legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"Control phase, {noise} data: mean and +-1 std over {_seeds(raw, noise)} seed(s)")
    return _save(fig, out, f"control_{noise}.png")


def thesis_beta_limit() -> float:
    from plant_node.metrics import REQUIREMENTS

    return REQUIREMENTS["beta_max_deg_max"]


def actuators(raw: dict, noise: str, out: Path) -> str | None:
    """Figures 5.18-5.19, 5.23-5.24, 5.27-5.28: deflections and rates in the control phase."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    if not _control_bands(raw, noise, axes, ("da", "dr", "da_rate", "dr_rate"), lw=0.7):
        plt.close(fig)
        return None
    for ax, name, unit in zip(axes, ("da", "dr", "da rate", "dr rate"), ("deg", "deg", "deg/s", "deg/s")):
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"Actuator activity, control phase, {noise} data ({_seeds(raw, noise)} seed(s))")
    return _save(fig, out, f"actuators_{noise}.png")


def fits(raw: dict, noise: str, out: Path, methods=("thesis", "default", "iv")) -> str | None:
    """Figures 5.4, 5.8, 5.11: the discovered model's free run over training and validation."""
    fig, axes = plt.subplots(4, 2, figsize=(10, 8), sharex="col")
    drawn = False
    for j, window in enumerate(("training", "validation")):
        for m in methods:
            key = case_key(noise, "mpc", m)
            pick = lambda c, w=window: (c["fit"] or {}).get(w)  # noqa: E731
            t = _stack(raw, noise, key, lambda c, p=pick: None if p(c) is None else p(c)["t_s"])
            if t is None:
                continue
            drawn = True
            predicted = _stack(raw, noise, key, lambda c, p=pick: p(c)["predicted"])
            if m == methods[-1]:
                measured = _stack(raw, noise, key, lambda c, p=pick: p(c)["measured"])[0]
                for i in range(4):
                    axes[i, j].plot(t[0], measured[:, i], color="k", lw=0.6, label="samples (seed 1)")
            for i in range(4):
                _band(axes[i, j], t[0], predicted[:, :, i], COLORS[m], f"{method(m).label}", lw=0.8)
    if not drawn:
        plt.close(fig)
        return None
    for i, name in enumerate(STATES):
        axes[i, 0].set_ylabel(f"{name} [{UNITS[name]}]")
        for j in range(2):
            axes[i, j].grid(alpha=0.3)
    axes[0, 0].set_title(f"Training, {noise} data: free run of the discovered model")
    axes[0, 1].set_title("Validation")
    axes[0, 1].legend(fontsize=7)
    for j in range(2):
        axes[-1, j].set_xlabel("t [s]")
    return _save(fig, out, f"fits_{noise}.png")


def element_errors(cases: dict, noise: str, out: Path, methods=("default", "iv")) -> str | None:
    """Figures 5.5, 5.9, 5.12: eq 5.5 per element of A_d and B_d, log scale, means dashed."""
    theirs = thesis_element_errors(noise)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"width_ratios": [2, 1]})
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
    for ax, idx, name in ((axes[0], 2, "A_d"), (axes[1], 3, "B_d")):
        for k, s in enumerate(series):
            values = np.asarray(s[idx], dtype=float).ravel()
            std = None if s[idx + 2] is None else np.asarray(s[idx + 2], dtype=float).ravel()
            x = np.arange(values.size) + (k - (len(series) - 1) / 2) * width
            ax.bar(x, np.nan_to_num(values, nan=0.0), width, yerr=std, color=s[1], label=s[0], error_kw={"lw": 0.6})
            ax.axhline(np.nanmean(values), color=s[1], ls="--", lw=0.8)
        rows, cols = (4, 4) if name == "A_d" else (4, 2)
        ax.set_xticks(range(rows * cols), [f"{i + 1}{j + 1}" for i in range(rows) for j in range(cols)], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylim(1e-2, 1e4)
        ax.set_title(f"{name} element error (eq 5.5) [%], {noise}")
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=7)
    return _save(fig, out, f"element_errors_{noise}.png")


def eigenvalues(raw: dict, noises, out: Path, methods=("default", "iv")) -> str | None:
    """Figures 5.6, 5.10, 5.13: continuous eigenvalues, Table 4.4 and the thesis's beside ours."""
    fig, axes = plt.subplots(1, len(noises), figsize=(4.2 * len(noises), 3.8), squeeze=False)
    for ax, noise in zip(axes[0], noises):
        for m in methods:
            key = case_key(noise, "mpc", m)
            for s in raw["seeds"]:
                ident = s["noise"] == noise and s["cases"].get(key, {}).get("data", {}).get("identification")
                if ident and ident.get("eigenvalues_continuous"):
                    lam = np.array(ident["eigenvalues_continuous"])
                    ax.plot(lam[:, 0], lam[:, 1], "o", ms=3, color=COLORS[m], alpha=0.6,
                            label=method(m).label if s["seed"] == raw["seeds"][0]["seed"] else None)  # fmt: skip
        for name, ref in TRUE_EIGENVALUES.items():
            ax.plot(ref.real, ref.imag, "k+", ms=10, label="true (Table 4.4)" if name == "roll" else None)
            ax.plot(ref.real, -ref.imag, "k+", ms=10)
        for name, z in EIGENVALUES[noise].items():
            ax.plot(z.real, z.imag, "x", color=COLORS["thesis"], ms=8, label="thesis DMDc" if name == "roll" else None)
            ax.plot(z.real, -z.imag, "x", color=COLORS["thesis"], ms=8)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlim(-3.2, 0.4)
        ax.set_title(f"{noise}: continuous eigenvalues")
        ax.set_xlabel("Re [1/s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("Im [rad/s]")
    axes[0][0].legend(fontsize=7)
    return _save(fig, out, "eigenvalues.png")


def per_seed(raw: dict, noises, out: Path, methods) -> str | None:
    """|beta|max and the roll-mode error of every seed, per case: the spread behind the means."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    groups = [("classic", None)] + [("mpc", m) for m in methods]
    for n_i, noise in enumerate(noises):
        for g_i, (controller, m) in enumerate(groups):
            key = case_key(noise, controller, m)
            x0 = n_i * (len(groups) + 1) + g_i
            betas = [s["cases"][key]["data"]["metrics"]["beta_max_deg"] for s in raw["seeds"] if s["noise"] == noise and key in s["cases"]]
            axes[0].plot([x0] * len(betas), betas, "o", ms=3, color=_color(controller, m), alpha=0.7,
                         label=_label(controller, m) if n_i == 0 else None)  # fmt: skip
            if controller == "mpc":
                rolls = [s["cases"][key]["data"]["identification"]["mode_error_pct"]["roll"] for s in raw["seeds"]
                         if s["noise"] == noise and key in s["cases"] and "mode_error_pct" in s["cases"][key]["data"].get("identification", {})]  # fmt: skip
                axes[1].plot([x0] * len(rolls), rolls, "o", ms=3, color=_color(controller, m), alpha=0.7)
    ticks = [n_i * (len(groups) + 1) + (len(groups) - 1) / 2 for n_i in range(len(noises))]
    for ax in axes:
        ax.set_xticks(ticks, noises)
        ax.grid(alpha=0.3, axis="y")
    axes[0].axhline(thesis_beta_limit(), color="tab:green", ls="--", lw=1, label="2 deg (Table 5.6)")
    axes[0].set_ylabel("|beta| max [deg]")
    axes[0].legend(fontsize=6, ncol=2)
    axes[1].set_yscale("log")
    axes[1].axhline(20, color="tab:green", ls="--", lw=1)
    for noise_i, noise in enumerate(noises):
        ref = thesis.MODE_ERROR_PCT[noise]["roll"]
        axes[1].plot(ticks[noise_i], ref, "x", color=COLORS["thesis"], ms=9)
    axes[1].set_ylabel("roll-mode eigenvalue error [%] (x: thesis)")
    return _save(fig, out, "per_seed.png")


def adaptive_history(raw: dict, noises, out: Path) -> str | None:
    """The adaptive model's mode errors each time it is republished."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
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
        t = np.array([h["tick"] for h in runs[0]["history"][:length]]) / 1000.0
        for ax, mode in zip(axes, ("roll", "dutch_roll")):
            stack = np.array([[h["mode_error_pct"][mode] for h in r["history"][:length]] for r in runs])
            _band(ax, t, stack, {"clean": "tab:blue", "medium": "tab:orange", "high": "tab:red"}[noise], noise)
    if not drawn:
        plt.close(fig)
        return None
    for ax, mode in zip(axes, ("roll", "Dutch roll")):
        ax.axvline(50, color="k", lw=0.6, ls=":")
        ax.set_xlabel("t [s] (model published; control from 50 s)")
        ax.set_ylabel(f"{mode} eigenvalue error [%]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return _save(fig, out, "adaptive.png")


def all_phases(raw: dict, noises, out: Path) -> str | None:
    """Figures 5.7 and 5.16/5.21/5.25: one seed's 70 s, measured beta and p beside the truth."""
    firsts = [next((s for s in raw["seeds"] if s["noise"] == n and "prefix_series" in s), None) for n in noises]
    if not any(firsts):
        return None
    fig, axes = plt.subplots(3, len(noises), figsize=(4.2 * len(noises), 6.5), sharex=True, squeeze=False)
    for j, (noise, first) in enumerate(zip(noises, firsts)):
        if first is None:
            continue
        pre = first["prefix_series"]
        robust = first["cases"].get(case_key(noise, "mpc", "robust")) or next(iter(first["cases"].values()))
        ctl = robust["series"]
        for i, (name, col) in enumerate((("beta", 0), ("p", 1), ("phi", 3))):
            ax = axes[i, j]
            ax.plot(pre["t_s"], pre["measured"][:, col], color="0.7", lw=0.5, label="measured")
            ax.plot(pre["t_s"], pre[name], color="k", lw=0.7, label="true")
            ax.plot(ctl["t_s"], ctl[name], color=COLORS["robust"], lw=0.7, label="control (MPC, robust)")
            ax.axvline(25, color="k", lw=0.5, ls=":")
            ax.axvline(50, color="k", lw=0.5, ls=":")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{name} [{UNITS[name]}]")
        axes[0, j].set_title(f"{noise}, seed {first['seed']}: training | validation | control")
        axes[-1, j].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=6)
    return _save(fig, out, "all_phases.png")
