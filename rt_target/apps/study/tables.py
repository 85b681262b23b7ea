"""The study report's Markdown tables, each with the thesis's column beside ours.

Cells of aggregated figures read "mean ± std [min, max]" (one seed: the value alone);
a criterion cell adds whether the mean meets it and in how many seeds it holds.
"""

from __future__ import annotations

import math

import numpy as np

from rt_target.core import thesis
from plant_node.metrics import REQUIREMENTS
from rt_target.apps.study.aggregate import stat
from rt_target.apps.study.cases import case_key, method
from rt_target.apps.study.thesis_printed import DISCOVERED, EIGENVALUES, MEAN_ELEMENT_ERROR_TEXT, TRUE_EIGENVALUES, thesis_element_errors

MODES = ("dutch_roll", "roll", "spiral")
MODE_LABELS = {"dutch_roll": "Dutch roll", "roll": "roll", "spiral": "spiral"}
TABLE_OF = {
    "identification": {"clean": "5.1", "medium": "5.4", "high": "5.5"},
    "usage": {"clean": "5.8", "medium": "5.10", "high": "5.12"},
    "compliance": {"clean": "5.9", "medium": "5.11", "high": "5.13"},
}


def cell(node, spec: str = ".2f", spread: bool = True) -> str:
    """'mean ± std [min, max]' of an aggregated number (or a plain number)."""
    if node is None:
        return "n/a"
    if not isinstance(node, dict):
        return format(node, spec) if isinstance(node, (int, float)) else str(node)
    if node.get("mean") is None:
        return "n/a"
    if node.get("n", 1) <= 1 or not spread:
        return format(node["mean"], spec)
    return f"{node['mean']:{spec}} ± {node['std']:{spec}} [{node['min']:{spec}}, {node['max']:{spec}}]"


def _z(z: complex) -> str:
    return f"{z.real:.3f}{z.imag:+.3f}i" if abs(z.imag) > 1e-9 else f"{z.real:.4f}"


def _mean_pair(node) -> str:
    if not isinstance(node, dict) or node.get("mean") is None:
        return "n/a"
    re, im = node["mean"]
    return _z(complex(re, im))


def _row(cells) -> str:
    return "| " + " | ".join(cells) + " |"


def identification_table(cases: dict, noise: str, methods) -> list[str]:
    """Tables 5.1/5.4/5.5: each mode's eigenvalue and its error, thesis beside ours."""
    head = ["mode", "true (Table 4.4)", f"thesis DMDc (Table {TABLE_OF['identification'][noise]}): eigenvalue, error %"]
    head += [f"{method(m).label}: eigenvalue (mean), error %" for m in methods]
    lines = [_row(head), _row(["---"] * len(head))]
    for mode in MODES:
        row = [MODE_LABELS[mode], _z(TRUE_EIGENVALUES[mode]),
               f"{_z(EIGENVALUES[noise][mode])}, **{thesis.MODE_ERROR_PCT[noise][mode]:.2f}**"]  # fmt: skip
        for m in methods:
            ident = (cases.get(case_key(noise, "mpc", m)) or {}).get("identification") or {}
            eigenvalue = _mean_pair(((ident.get("modes") or {}).get(mode) or {}).get("eigenvalue"))
            row.append(f"{eigenvalue}, **{cell((ident.get('mode_error_pct') or {}).get(mode))}**")
        lines.append(_row(row))
    return lines


def _matrix(values, spec=".3f") -> list[str]:
    return ["[" + ", ".join(format(v, spec) for v in row) + "]" for row in values]


def model_block(cases: dict, noise: str, methods) -> list[str]:
    """Eqs 5.4/5.8/5.9 beside our discovered A_d and B_d (means over seeds)."""
    eq = {"clean": "5.4", "medium": "5.8", "high": "5.9"}[noise]
    A, B = DISCOVERED[noise]
    blocks = [(f"thesis, eq {eq}", A, B)]
    for m in methods:
        ident = (cases.get(case_key(noise, "mpc", m)) or {}).get("identification") or {}
        if isinstance(ident.get("A_d"), dict):
            blocks.append((f"{method(m).label} (mean)", np.array(ident["A_d"]["mean"]), np.array(ident["B_d"]["mean"])))
    lines = ["```"]
    for label, a, b in blocks:
        lines.append(f"{label}:")
        for ra, rb in zip(_matrix(a), _matrix(b)):
            lines.append(f"  A_d {ra:<34}  B_d {rb}")
    lines.append("```")
    return lines


def element_error_table(cases: dict, noises, methods) -> list[str]:
    """Eq 5.6 means of the eq 5.5 element errors (Figures 5.5, 5.9, 5.12)."""
    head = ["noise", "thesis text", "thesis, from its printed matrices: A_d / B_d"]
    head += [f"{method(m).label}: A_d / B_d" for m in methods]
    lines = [_row(head), _row(["---"] * len(head))]
    for noise in noises:
        theirs = thesis_element_errors(noise)
        row = [noise, MEAN_ELEMENT_ERROR_TEXT[noise], f"{theirs['mean_A_d']:.1f} / {theirs['mean_B_d']:.1f}"]
        for m in methods:
            errors = ((cases.get(case_key(noise, "mpc", m)) or {}).get("identification") or {}).get("element_error_pct") or {}
            row.append(f"{cell(errors.get('mean_A_d'), '.1f')} / {cell(errors.get('mean_B_d'), '.1f')}")
        lines.append(_row(row))
    return lines


def fit_table(cases: dict, noises, methods) -> list[str]:
    """Fit % of the free run per state (Figures 5.4, 5.8, 5.11)."""
    head = ["noise", "method", "window", "beta", "p", "r", "phi"]
    lines = [_row(head), _row(["---"] * len(head))]
    for noise in noises:
        for m in methods:
            fit = ((cases.get(case_key(noise, "mpc", m)) or {}).get("identification") or {}).get("fit") or {}
            for window in ("training", "validation"):
                pct = (fit.get(window) or {}).get("fit_pct") or {}
                lines.append(_row([noise, method(m).label, window] + [cell(pct.get(s), ".1f", spread=False) for s in ("beta", "p", "r", "phi")]))
    return lines


def usage_table(cases: dict, noise: str, methods) -> list[str]:
    """Tables 5.8/5.10/5.12: CE and CRE per surface, thesis beside ours."""
    columns = [("classic", None)] + [("mpc", m) for m in methods]
    head = ["metric", "thesis MPC", "thesis classic"] + [("classic law" if c == "classic" else f"MPC, {method(m).label}") for c, m in columns]
    lines = [_row(head), _row(["---"] * len(head))]
    t_mpc, t_classic = thesis.CONTROL_RESULTS[(noise, "MPC")], thesis.CONTROL_RESULTS[(noise, "CLAW")]
    for key, label, unit in (("ce_deg_s", "CE", "deg s"), ("cre_deg", "CRE", "deg")):
        for surface in ("dr", "da"):
            row = [f"{label} {surface} [{unit}]", f"{t_mpc[key][surface]}", f"{t_classic[key][surface]}"]
            for c, m in columns:
                row.append(cell(((cases.get(case_key(noise, c, m)) or {}).get("metrics") or {}).get(key, {}).get(surface), ".1f"))
            lines.append(_row(row))
    return lines


def _criterion(entry, path, requirement: str, ok) -> str:
    node = entry
    for p in path:
        node = (node or {}).get(p) if isinstance(node, dict) else None
    if not isinstance(node, dict) or node.get("mean") is None:
        return "n/a"
    per_seed = [v for v in node.get("per_seed", []) if v is not None]
    passed = sum(bool(ok(v)) for v in per_seed)
    verdict = "meets" if ok(node["mean"]) else "**fails**"
    count = f", {passed}/{len(node['per_seed'])} seeds" if len(node["per_seed"]) > 1 else ""
    return f"{cell(node, '.3g' if 'tau' in path[-1] else '.2f')} — {verdict}{count}"


def _margin_cell(entry, surface: str, kind: str) -> str:
    """GM as the thesis prints it, [lower, upper] dB, or DM in s; with several seeds the
    means and the range over the seeds. It meets the criterion only if every seed does."""
    margins = (entry or {}).get("margins")
    if not margins or "surfaces" not in margins:
        return "—"
    m = margins["surfaces"].get(surface) or {}
    seeds = margins.get("seeds", [])
    several = len(seeds) > 1

    def spread(node, spec):
        return f"; {node['min']:{spec}}..{node['max']:{spec}} over {len(seeds)} seeds" if several and isinstance(node, dict) else ""

    if kind == "gm":
        upper, lower = m.get("gm_upper_db"), m.get("gm_lower_db")
        up_mean = 99.0 if upper is None else stat(upper)
        lo_mean = None if lower is None else stat(lower)
        lo_s = "-inf" if lo_mean is None else f"{lo_mean:.1f}"
        up_s = "> 20" if upper is None else f"{up_mean:.2f}"
        worst_up = 99.0 if upper is None else stat(upper, key="min")
        worst_lo = None if lower is None else stat(lower, key="max")
        ok = worst_up >= 6 and (worst_lo is None or worst_lo <= -6)
        return f"[{lo_s}, {up_s}] dB — {'meets' if ok else '**fails**'}{spread(upper, '.2f')}"
    dm = m.get("dm_s")
    if dm is None:
        return "> 1 s — meets"
    return f"{stat(dm):.3f} s — {'meets' if stat(dm, key='min') >= 0.1 else '**fails**'}{spread(dm, '.3f')}"


THESIS_MARGINS_TEXT = {
    "mpc": {"gm": {"da": "[-inf, 8.13]", "dr": "[-inf, 8.76]"}, "dm": {"da": "0.2", "dr": "0.15"}},
    "classic": {"gm": {"da": "[-inf, 8.13]", "dr": "[-inf, 9.54]"}, "dm": {"da": "0.16", "dr": "0.35"}},
}


def compliance_table(cases: dict, noise: str, methods) -> list[str]:
    """Tables 5.9/5.11/5.13: every Table 5.6 requirement, thesis beside ours."""
    columns = [("classic", None)] + [("mpc", m) for m in methods]
    head = ["requirement (Table 5.6)", "", "thesis MPC", "thesis classic"]
    head += [("classic law" if c == "classic" else f"MPC, {method(m).label}") for c, m in columns]
    lines = [_row(head), _row(["---"] * len(head))]
    t_mpc, t_classic = thesis.CONTROL_RESULTS[(noise, "MPC")], thesis.CONTROL_RESULTS[(noise, "CLAW")]
    entries = [cases.get(case_key(noise, c, m)) for c, m in columns]
    has_margins = any((e or {}).get("margins") for e in entries)
    if noise == "clean" or has_margins:
        for kind, label, req in (("gm", "single-loop GM", "GM >= 6 dB"), ("dm", "single-loop DM", "DM >= 0.1 s")):
            for surface, name in (("da", "aileron"), ("dr", "rudder")):
                theirs = ("not analysed",) * 2
                if noise == "clean":
                    theirs = (THESIS_MARGINS_TEXT["mpc"][kind][surface], THESIS_MARGINS_TEXT["classic"][kind][surface])
                lines.append(_row([f"{label} at {name}", req, *theirs] + [_margin_cell(e, surface, kind) for e in entries]))
    lines.append(_row(["effective roll-mode time constant τ_r [s]", "<= 1", f"{t_mpc['tau_r_s']}", f"{t_classic['tau_r_s']}"]
                      + [_criterion(e, ("metrics", "tau_r_s"), "<= 1", lambda v: v <= REQUIREMENTS["tau_r_s_max"]) for e in entries]))  # fmt: skip
    lines.append(_row(["maximum roll rate \\|p_max\\| [°/s]", ">= 30", ">= 30", ">= 30"]
                      + [_criterion(e, ("metrics", "p_max_dps"), ">= 30", lambda v: v >= REQUIREMENTS["p_max_dps_min"]) for e in entries]))  # fmt: skip
    lines.append(_row(["sideslip due to roll \\|β\\| [°]", "<= 2", f"<= {t_mpc['beta_max_deg']:g}", f"<= {t_classic['beta_max_deg']:g}"]
                      + [_criterion(e, ("metrics", "beta_max_deg"), "<= 2", lambda v: v <= REQUIREMENTS["beta_max_deg_max"]) for e in entries]))  # fmt: skip
    return lines


def margin_detail_table(cases: dict, noises) -> list[str]:
    """Each computed margin: the edge, the first unstable value and why it was judged so."""
    head = ["case", "seeds", "surface", "GM upper [dB]", "GM lower [dB]", "DM [s]", "first unstable: gain / delay", "judged unstable because"]
    lines = [_row(head), _row(["---"] * len(head))]
    for key, entry in cases.items():
        margins = entry.get("margins")
        if not margins or key.split("/")[0] not in noises:
            continue
        if "surfaces" not in margins:
            error = margins.get("error")
            error = error.get("per_seed") if isinstance(error, dict) else error
            lines.append(_row([key, str(margins.get("seeds")), "", "", "", "", "", f"no margin: {error}"]))
            continue
        for surface, m in margins["surfaces"].items():
            first = m.get("first_unstable") or {}
            why = m.get("why_unstable") or {}
            reason = why.get("gain_up") if isinstance(why.get("gain_up"), str) else ((why.get("gain_up") or {}).get("per_seed") or [""])[0]
            lines.append(_row([
                key, ", ".join(map(str, margins.get("seeds", []))), surface,
                "> 20" if m.get("gm_upper_db") is None else cell(m["gm_upper_db"], ".2f"),
                "-inf" if m.get("gm_lower_db") is None else cell(m["gm_lower_db"], ".1f"),
                "> 1" if m.get("dm_s") is None else cell(m["dm_s"], ".3f"),
                f"{cell(first.get('gain_up_db'), '.2f', spread=False)} dB / {cell(first.get('delay_s'), '.3f', spread=False)} s",
                str(reason or "")[:90],
            ]))  # fmt: skip
    return lines


def fmt_minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if math.isfinite(seconds) else "n/a"


def pct(value) -> str:
    """An error in % to about three significant figures, over the 1e-3 .. 1e4 it spans."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if abs(value) >= 100:
        return f"{value:.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}" if abs(value) >= 0.1 else f"{value:.2g}"


def _refused(node) -> str:
    refused = (node or {}).get("refused") or {}
    return f"; no model in {refused['count']}/{refused['of']} seeds" if refused.get("count") else ""


def mee(value) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.3g}"


def _by_interval(section: dict, head: list[str], column) -> list[str]:
    """A row per DMDc interval, a column per method: `column(method, interval key)`."""
    lines = [_row(["interval [s]", *head]), _row(["---"] * (len(head) + 1))]
    for interval_s in section["intervals_s"]:
        key = f"{interval_s:g}"
        lines.append(_row([key, *(column(m, key) for m in section["methods"])]))
    return lines


def sampling_identification_table(section: dict, noise: str, best: dict) -> list[str]:
    """Each method's eigenvalue errors at each DMDc interval: the MEE [1/s] (± std over the
    seeds) and each mode's error % (mean over the seeds); `best`: method -> the interval
    key of its smallest MEE, set in bold."""

    def column(m, key):
        node = section["identification"][noise][m][key]
        mean = node.get("mee_per_s") or {}
        if mean.get("mean") is None:
            return f"no model ({node['refused']['count']}/{node['refused']['of']} seeds)"
        text = mee(mean["mean"]) + (f" ± {mee(mean['std'])}" if mean.get("n", 1) > 1 else "")
        text = f"**{text}**" if best.get(m) == key else text
        modes = node["mode_error_vs_plant_jacobian_pct"]
        return f"{text} ({' / '.join(pct(stat(modes, mode)) for mode in MODES)}){_refused(node)}"

    head = [f"{method(m).label}: MEE [1/s] (DR / roll / spiral %)" for m in section["methods"]]
    return _by_interval(section, head, column)


def sampling_flight_table(section: dict, noise: str) -> list[str]:
    """What the MPC flew with each interval's model: the Table 5.6 criteria (means over the
    flights the MPC flew throughout) and in how many flights each is met."""
    from rt_target.apps.study.sampling import CRITERIA

    def column(m, key):
        node = section["flights"][noise][m][key]
        meets = node["meets"]
        counts = ", ".join(f"{meets[c]['count']}/{meets[c]['of']}" for c in CRITERIA)
        figures = " / ".join(cell(node.get(k), spec, spread=False) for k, spec in
                             (("tau_r_s", ".3f"), ("p_max_dps", ".1f"), ("beta_max_deg", ".2f")))  # fmt: skip
        ok, departed, flown = node["control_ok"], node["departed"], node["flown"]
        not_mpc = ""
        if ok["count"] < ok["of"]:
            how = [f"{n['count']} {what}" for n, what in ((departed, "departed"), ({"count": flown["of"] - flown["count"]},
                   "had no model")) if n["count"]]  # fmt: skip
            not_mpc = f"; the MPC flew {ok['count']}/{ok['of']} throughout" + (f" ({', '.join(how)})" if how else "")
        return f"{figures}; {counts}{not_mpc}"

    head = [f"MPC, {method(m).label}: τ_r [s] / \\|p\\|max [°/s] / \\|β\\|max [°]; met τ_r, p, β"
            for m in section["methods"]]  # fmt: skip
    return _by_interval(section, head, column)
