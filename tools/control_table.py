"""Print docs/control.md's tables: every controller and noise case, lockstep, beside the thesis.

    python tools/control_table.py [--scenario NAME_OR_FILE ...]
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rt_target.core import thesis  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402
from plant_node.metrics import control_metrics  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402

NOISES = ("clean", "medium", "high")


def one_case(args):
    scenario_name, noise, controller = args
    scenario = load_scenario(None if scenario_name == "default" else scenario_name).with_run_options(controller, noise)
    result = simulate(scenario)
    m = control_metrics(result.trace)
    ident = result.identification or {}
    fallbacks = sum(c.fallback for c in result.commands)
    return scenario_name, noise, controller, m, ident.get("mode_error_pct"), fallbacks


def fmt(v, spec=".2f"):
    return "n/a" if v is None else format(v, spec)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", nargs="*", default=["default", "bank_to_bank"])
    args = parser.parse_args()
    cases = [(s, n, c) for s in args.scenario for n in NOISES for c in ("mpc", "classic")]
    with ProcessPoolExecutor() as pool:
        results = list(pool.map(one_case, cases))
    for name in args.scenario:
        print(f"\n### Scenario `{name}`\n")
        print("| noise | controller | τ_r [s] (thesis) | \\|p\\|max [°/s] | \\|β\\|max [°] (thesis) | CE δa / δr [° s] (thesis) | CRE δa / δr [°] (thesis) | QP fallbacks |")
        print("|---|---|---|---|---|---|---|---|")
        for s, noise, ctrl, m, _, fallbacks in results:
            if s != name:
                continue
            ref = thesis.CONTROL_RESULTS[(noise, {"mpc": "MPC", "classic": "CLAW"}[ctrl])]
            print(
                f"| {noise} | {ctrl} | {fmt(m['tau_r_s'], '.3f')} ({ref['tau_r_s']}) | {m['p_max_dps']:.1f} "
                f"| {m['beta_max_deg']:.2f} (≤ {ref['beta_max_deg']:g}) "
                f"| {m['ce_deg_s']['da']:.1f} / {m['ce_deg_s']['dr']:.1f} ({ref['ce_deg_s']['da']} / {ref['ce_deg_s']['dr']}) "
                f"| {m['cre_deg']['da']:.1f} / {m['cre_deg']['dr']:.1f} ({ref['cre_deg']['da']} / {ref['cre_deg']['dr']}) "
                f"| {fallbacks if ctrl == 'mpc' else '-'} |"
            )
    print("\n### Identification (training 0-25 s, same in every scenario)\n")
    print("| noise | Dutch roll % (thesis) | roll % (thesis) | spiral % (thesis) |")
    print("|---|---|---|---|")
    seen = set()
    for s, noise, ctrl, _, errors, _ in results:
        if ctrl != "mpc" or noise in seen or errors is None:
            continue
        seen.add(noise)
        ref = thesis.MODE_ERROR_PCT[noise]
        print(f"| {noise} | " + " | ".join(f"{errors[k]:.2f} ({ref[k]})" for k in ("dutch_roll", "roll", "spiral")) + " |")


if __name__ == "__main__":
    main()
