"""Print docs/study.md's finer grid of DMDc sampling intervals (Appendix A) and the timing
experiment that explains where the thesis's DMDc has its smallest error.

    python tools/sampling_grid.py [--noise clean medium high] [--seeds N] [--from 0.05 --to 0.25 --step 0.01]

The identifications are `rt-target study --sampling`'s (rt_target/apps/study/sampling.py,
`identify_at`: each method's DMDc task built at the interval and the training prefix's
1 kHz rows replayed through it), at every whole-tick interval of the grid. The study itself
takes only intervals whose rate divides the clock's (a graph's task must); a replay needs
no graph, so here 0.13 s (130 ticks) is as good as 0.125 s.

The timing experiment, on clean data: the measured deflections are shifted against the
measured states by s ms (the rows' deflection columns moved by s ticks, before the DMDc
conditions them) and the thesis's DMDc identified again at each s; printed per interval T
is the shift s* with the smallest MEE. The thesis's DMDc holds u(t_k) over [t_k, t_k + T]
where the interval's mean, u near t_k + T/2, is what has the same effect, and its states
lag the aircraft by the sensors' delays d: the two errors cancel when s* = T/2 - d = 0.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rt_target.apps.study.cases import roles, scenario_for  # noqa: E402
from rt_target.apps.study.sampling import identify_at, training_rows  # noqa: E402
from rt_target.apps.study.seed_run import prefix  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.sim.engine import Engine  # noqa: E402

METHODS = ("thesis", "default", "iv")
LABELS = {"thesis": "thesis's DMDc", "default": "default", "iv": "IV"}
DEFLECTIONS = slice(4, 6)  # the measured da, dr columns of a plant frame row
SHIFTS_MS = range(-80, 121, 5)


def prefix_rows(base, noise: str, seed: int):
    scenario = base.with_run_options(noise_case=noise, seed=seed)
    clock = Engine(scenario.with_run_options(controller="classic")).clock
    return training_rows(clock, prefix(scenario).records)


def mee(base, noise, seed, method, interval_s, rows, phases, alignment=None):
    scenario = scenario_for(base, noise, seed, method)
    _, identifier = roles(scenario)
    if alignment is not None:
        scenario = scenario.with_config(identifier, replace(scenario.config_of(identifier), sensor_alignment=alignment))
    summary, _ = identify_at(scenario, identifier, interval_s, rows, phases)
    return None if summary["refused"] else summary["mee_per_s"]


def shifted(rows: np.ndarray, ticks: int) -> np.ndarray:
    """The rows with the deflections `ticks` later (positive: u(t + s) beside x(t))."""
    out = rows.copy()
    if ticks > 0:
        out[:-ticks, DEFLECTIONS] = rows[ticks:, DEFLECTIONS]
    elif ticks < 0:
        out[-ticks:, DEFLECTIONS] = rows[:ticks, DEFLECTIONS]
    return out


def best_shift(base, interval_s, rows, phases, tick_s, alignment=None):
    """(s* [ms], its MEE, the unshifted MEE) of the thesis's DMDc at `interval_s`."""
    errors = {}
    for ms in SHIFTS_MS:
        value = mee(base, "clean", 1, "thesis", interval_s, shifted(rows, round(ms * 1e-3 / tick_s)), phases, alignment)
        if value is not None:
            errors[ms] = value
    best = min(errors, key=errors.get)
    return best, errors[best], errors.get(0)


def fmt(value) -> str:
    return "no model" if value is None else f"{value:.3g}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--noise", nargs="+", default=["clean"], choices=("clean", "medium", "high"))
    parser.add_argument("--seeds", type=int, default=20, help="noise seeds 1..N of a noisy case (clean: one run)")
    parser.add_argument("--from", dest="start", type=float, default=0.05)
    parser.add_argument("--to", dest="stop", type=float, default=0.25)
    parser.add_argument("--step", type=float, default=0.01)
    parser.add_argument("--no-shifts", action="store_true", help="leave out the timing experiment")
    args = parser.parse_args()
    base = load_scenario()
    tick_s = base.tick_s
    intervals = [round(t / tick_s) * tick_s for t in np.arange(args.start, args.stop + 1e-9, args.step)]
    for extra in (0.125,):  # the study's grid between 0.1 and 0.2 s
        if args.start <= extra <= args.stop and all(abs(extra - t) > 1e-9 for t in intervals):
            intervals.append(extra)
    intervals.sort()
    columns = [(noise, m) for noise in args.noise for m in METHODS]
    table = {c: {} for c in columns}
    for noise in args.noise:
        seeds = [1] if noise == "clean" else list(range(1, args.seeds + 1))
        for seed in seeds:
            rows, phases = prefix_rows(base, noise, seed)
            for m in METHODS:
                for t in intervals:
                    table[(noise, m)].setdefault(t, []).append(mee(base, noise, seed, m, t, rows, phases))
    print("MEE [1/s], the mean over the seeds (bold: each column's smallest):\n")
    print("| interval [s] | " + " | ".join(f"{n}: {LABELS[m]}" for n, m in columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    means = {c: {t: (np.mean([v for v in vs if v is not None]) if any(v is not None for v in vs) else None)
                 for t, vs in table[c].items()} for c in columns}  # fmt: skip
    best = {c: min((t for t in intervals if means[c][t] is not None), key=lambda t: means[c][t]) for c in columns}
    for t in intervals:
        cells = []
        for c in columns:
            text = fmt(means[c][t])
            refused = sum(v is None for v in table[c][t])
            if refused:
                text += f" ({refused}/{len(table[c][t])} no model)"
            cells.append(f"**{text}**" if t == best[c] else text)
        print(f"| {t:g} | " + " | ".join(cells) + " |")
    if args.no_shifts:
        return 0
    rows, phases = prefix_rows(base, "clean", 1)
    print("\nThe thesis's DMDc on clean data with the deflections shifted s ms against the states: "
          "the best s* and its MEE [1/s], beside the unshifted MEE; then the same with the sensors' "
          "lags aligned first (`sensor_alignment = \"sensor_matched\"`):\n")  # fmt: skip
    print("| interval T [s] | T/2 [ms] | as measured: s* [ms] | T/2 − s* [ms] | MEE at s* | MEE at 0 "
          "| lags aligned: s* [ms] | T/2 − s* [ms] | MEE at s* | MEE at 0 |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for t in [x for x in (0.05, 0.08, 0.1, 0.13, 0.15, 0.2) if args.start - 1e-9 <= x <= args.stop + 1e-9]:
        s1, e1, z1 = best_shift(base, t, rows, phases, tick_s)
        s2, e2, z2 = best_shift(base, t, rows, phases, tick_s, "sensor_matched")
        half = 500 * t
        print(f"| {t:g} | {half:.0f} | {s1:+d} | {half - s1:.0f} | {fmt(e1)} | {fmt(z1)} | {s2:+d} | {half - s2:.0f} "
              f"| {fmt(e2)} | {fmt(z2)} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
