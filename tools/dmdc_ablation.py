"""The evidence behind the default DMDc sampling: each option on or off, per noise case.

`python tools/dmdc_ablation.py` simulates the default scenario's open-loop 0-50 s (the
same data an MPC run trains on) for the clean, medium and high noise cases, plus the
clean case seen through ideal sensors and with the excitation halved, and prints the
mode eigenvalue errors of every sampling variant as markdown tables (docs/dmdc.md).
Nothing here is tuned: each variant is a fixed set of options.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dmdc_node.config import NUISANCE_TERMS  # noqa: E402
from dmdc_node.replay import frames  # noqa: E402
from dmdc_node.task import DmdcTask  # noqa: E402
from plant_node.open_loop import open_loop_rows as simulate_rows  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.core import thesis  # noqa: E402

# (label, input_sampling, sensor_alignment, nuisance_terms)
VARIANTS = (
    ("plain (thesis): u(t_k), y(t_k)", "instant", "none", ()),
    ("interval-mean u", "mean", "none", ()),
    ("mean u + group-delay alignment", "mean", "group_delay", ()),
    ("mean u + sensor-matched", "mean", "sensor_matched", ()),
    ("mean+slope u + sensor-matched", "mean_and_slope", "sensor_matched", ()),
    ("... + beta^2, beta^3", "mean_and_slope", "sensor_matched", ("beta2", "beta3")),
    ("... + all EoM terms (default)", "mean_and_slope", "sensor_matched", NUISANCE_TERMS),
)
# With ideal sensors there is nothing to align: the same input samplings, alignment "none".
IDEAL_VARIANTS = tuple(
    (label.replace(" + sensor-matched", "").replace(" (default)", ""), sampling, "none", terms)
    for label, sampling, alignment, terms in VARIANTS
    if alignment != "group_delay" and not (sampling == "mean" and alignment == "sensor_matched")
)


def with_method(scenario, input_sampling: str, alignment: str, terms) -> object:
    dmdc = replace(
        scenario.config_of("dmdc"), input_sampling=input_sampling, sensor_alignment=alignment, nuisance_terms=tuple(terms)
    )
    return scenario.with_config("dmdc", dmdc)


def evaluate(scenario, rows: np.ndarray) -> dict:
    """Mode errors, validation fit and discovery-step time of one configuration on recorded rows."""
    task = DmdcTask(scenario)
    state = task.initial_state()
    discovery_ms = None
    for frame in frames(rows, task.period_ticks):
        started = time.perf_counter()
        state, _ = task.take_frame(state, frame)
        if frame.tick == task.discovery_tick:
            discovery_ms = (time.perf_counter() - started) * 1e3
    report = task.report(state)
    if report.get("error"):
        return {"error": report["error"]}
    return {
        "mode_error_pct": report["mode_error_pct"],
        "vs_jacobian_pct": report["mode_error_vs_plant_jacobian_pct"],
        "validation_fit_pct": report["fit"]["validation"]["fit_pct"] if report["fit"]["validation"] else None,
        "discovery_ms": discovery_ms,
    }


def _row(label: str, result: dict) -> str:
    if "error" in result:
        return f"| {label} | refused: {result['error']} | | |"
    e = result["mode_error_pct"]
    return f"| {label} | {e['dutch_roll']:.2f} | {e['roll']:.2f} | {e['spiral']:.1f} |"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/dmdc_ablation.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", default="clean,medium,high", help="noise cases, comma-separated")
    args = parser.parse_args(argv)
    base = load_scenario()
    for case in args.cases.split(","):
        scenario = base.with_overrides(noise=replace(base.noise, case=case))
        rows = simulate_rows(scenario)
        theirs = thesis.MODE_ERROR_PCT[case]
        print(f"\n#### {case}: mode eigenvalue error vs Table 4.4 [%]\n")
        print("| method | Dutch roll | roll | spiral |\n|---|---|---|---|")
        print(f"| thesis (Table {dict(clean='5.1', medium='5.4', high='5.5')[case]}) | {theirs['dutch_roll']:.2f} | "
              f"{theirs['roll']:.2f} | {theirs['spiral']:.1f} |")  # fmt: skip
        for label, *options in VARIANTS:
            print(_row(label, evaluate(with_method(scenario, *options), rows)))
    if "clean" in args.cases:
        _clean_details(base)
    return 0


def _clean_details(base) -> None:
    print("\n#### clean: where the remaining error comes from [%]\n")
    print("| data | method | DR vs Table 4.4 | roll vs Table 4.4 | DR vs plant Jacobian | roll vs plant Jacobian | "
          "validation fit p | validation fit phi | discovery [ms] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    halved = base.with_overrides(sweeps=tuple(replace(s, amplitude_deg=0.5 * s.amplitude_deg) for s in base.sweeps))
    sources = (
        ("measured", base, simulate_rows(base), VARIANTS),
        ("ideal sensors", base, simulate_rows(base, "ideal"), IDEAL_VARIANTS),
        ("measured, sweeps halved", halved, simulate_rows(halved), VARIANTS[:1] + VARIANTS[-3:]),
        ("measured, linear aircraft", base, simulate_rows(base, linear_aircraft=True), VARIANTS[:1] + VARIANTS[3:5]),
    )
    for data, scenario, rows, variants in sources:
        for label, *options in variants:
            r = evaluate(with_method(scenario, *options), rows)
            if "error" in r:
                print(f"| {data} | {label} | refused: {r['error']} |")
                continue
            e, j, fit = r["mode_error_pct"], r["vs_jacobian_pct"], r["validation_fit_pct"] or {}
            print(f"| {data} | {label} | {e['dutch_roll']:.2f} | {e['roll']:.2f} | {j['dutch_roll']:.3f} | "
                  f"{j['roll']:.3f} | {fit.get('p', float('nan')):.1f} | {fit.get('phi', float('nan')):.1f} | "
                  f"{r['discovery_ms']:.2f} |")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
