"""Does DAQP fly what Clarabel flies? Per study case, on the same QPs and in closed loop.

    .venv/bin/python tools/solver_agreement.py                 # every study case, seeds 1-2 of the noisy ones
    .venv/bin/python tools/solver_agreement.py --noise high --method robust --seeds 1 --json
    .venv/bin/python tools/solver_agreement.py --exact         # also both against a tight Clarabel

Per case (rt_target/apps/study/cases.py: noise x identification method, the MPC flying):
(i) the same QPs: the case is flown in lockstep on Clarabel's answers while DAQP solves every
    one of the flight's QPs too, warm-started from its own optimum of the step before, as it
    is when it flies; the first moves (the step's command, before the limiter) and whole plans
    are compared, and the objectives. Which one is right: where no bound is in DAQP's working
    set the optimum is -H^-1 f, and DAQP's KKT residual says how optimal its answer is. With
    --exact both are also compared with Clarabel at tolerances of 1e-12.
(ii) closed loop: the case flown with [mpc] solver = "daqp", its commands against Clarabel's
    flight step by step (the flights part slowly, so this is the loop's sensitivity, not the
    solver's error) and the Table 5.6 metrics (tau_r, |p|max, |beta|max).
A case agrees when (i) every first move is within FIRST_MOVE_TOLERANCE_RAD of Clarabel's and
(ii) the metrics are within METRIC_TOLERANCES with the same verdicts: the criterion for making
DAQP the default, stated before anything was measured (docs/mpc.md says how it came out).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import clarabel
import numpy as np
from scipy import sparse

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc_node.task import MpcTask  # noqa: E402
from plant_node.metrics import control_metrics  # noqa: E402
from rt_target.apps.study.cases import METHOD_KEYS, NOISES, scenario_for, seeds_for  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402

# 1e-4 rad (0.0057 deg): 0.7 % of the aileron's move in one 10 ms step at its rate limit
# (80 deg/s * 10 ms = 0.0140 rad), 0.02 % of its +-25 deg range.
FIRST_MOVE_TOLERANCE_RAD = 1e-4
# Closed loop: tau_r to one plant tick, the maxima to a few thousandths of the criteria.
METRIC_TOLERANCES = {"tau_r_s": 0.001, "p_max_dps": 0.05, "beta_max_deg": 0.01}


def with_solver(scenario, solver: str):
    return scenario.with_config("mpc", replace(scenario.config_of("mpc"), solver=solver))


def exact_solver(qp):
    """Clarabel on the QP's H and A at tolerances of 1e-12 (its defaults are 1e-8)."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.max_iter = 400
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
        setattr(settings, name, 1e-12)
    settings.max_threads = 1
    A = sparse.csc_matrix(qp.A)
    return clarabel.DefaultSolver(sparse.csc_matrix(np.triu(qp.H)), np.zeros(qp.n_moves), A, np.ones(A.shape[0]),
                                  [clarabel.NonnegativeConeT(A.shape[0])], settings)  # fmt: skip


def same_qps(scenario, exact: bool) -> tuple[dict, object]:
    """(i): the flight on Clarabel's answers, DAQP solving each QP beside it."""
    task = MpcTask(with_solver(scenario, "daqp"))
    rows = []
    build = task.build_controller

    def building(model):
        controller = build(model)
        qp = controller.qp
        tight = exact_solver(qp) if exact else None

        def solve(f, b, warm_start=None):
            f, b = np.asarray(f, float), np.asarray(b, float)
            reference = qp.solve_clarabel(f, b)
            ours = qp.solve_daqp(f, b, warm_start)
            row = {"clarabel": reference, "daqp": ours, "H": qp.H, "f": f, "b": b, "qp": qp}
            if tight is not None:
                tight.update(q=f, b=b)
                row["exact"] = np.asarray(tight.solve().x, dtype=float)
            rows.append(row)
            return replace(reference, active_set=ours.active_set)  # DAQP's warm starts follow its own answers

        qp.solve = solve
        return controller

    task.build_controller = building
    result = simulate(task.scenario, "mpc", tasks={"mpc": task})
    both = [r for r in rows if r["clarabel"].ok and r["daqp"].ok]
    objective = lambda r, du: 0.5 * du @ r["H"] @ du + r["f"] @ du  # noqa: E731
    first = [float(np.max(np.abs(r["daqp"].du[:2] - r["clarabel"].du[:2]))) for r in both]
    plan = [float(np.max(np.abs(r["daqp"].du - r["clarabel"].du))) for r in both]
    gap = [float(objective(r, r["daqp"].du) - objective(r, r["clarabel"].du)) for r in both]
    iterations = [r["daqp"].iterations for r in rows if r["daqp"].ok]
    # Where DAQP's working set is empty the optimum is -H^-1 f: a reference neither solver computes.
    free = [r for r in both if not np.any(r["daqp"].active_set)]
    from_closed_form = {solver: max((float(np.max(np.abs(r[solver].du[:2] - r["qp"].unconstrained(r["f"])[:2])))
                                     for r in free), default=None) for solver in ("clarabel", "daqp")}  # fmt: skip
    out = {
        "qps": len(rows),
        "daqp_failures": sorted({r["daqp"].daqp_failure for r in rows if not r["daqp"].ok}),
        "daqp_failed_qps": sum(not r["daqp"].ok for r in rows),
        "clarabel_unusable_qps": sum(not r["clarabel"].ok for r in rows),
        "max_first_move_diff_rad": max(first, default=None),
        "median_first_move_diff_rad": float(np.median(first)) if first else None,
        "max_plan_diff_rad": max(plan, default=None),
        "objective_daqp_minus_clarabel": {"min": min(gap, default=None), "max": max(gap, default=None)},
        "daqp_iterations": {"median": float(np.median(iterations)), "max": int(max(iterations))} if iterations else None,
        "qps_without_bound_active": len(free),
        "max_first_move_from_closed_form_rad": from_closed_form,
        "daqp_max_kkt_residual": max((kkt_residual(r["qp"], r["f"], r["b"], r["daqp"]) for r in both), default=None),
    }
    if exact:
        out["max_first_move_from_exact_rad"] = {
            solver: max(float(np.max(np.abs(r[solver].du[:2] - r["exact"][:2]))) for r in both)
            for solver in ("clarabel", "daqp")
        }
    return out, result


def kkt_residual(qp, f, b, solution) -> float:
    """The largest violation of the KKT conditions of A du <= b at a solution and its duals."""
    du, z = solution.du, solution.z
    slack = b - qp.A @ du
    return float(max(np.max(np.abs(qp.H @ du + f + qp.A.T @ z)), -np.min(slack), -np.min(z),
                     np.max(np.abs(z * slack))))  # fmt: skip


def closed_loop(scenario, clarabel_result) -> dict:
    """(ii): the case flown by DAQP against Clarabel's flight."""
    result = simulate(with_solver(scenario, "daqp"), "mpc")
    ours, theirs = control_metrics(result.trace), control_metrics(clarabel_result.trace)
    c_ours = np.array([c.command for c in result.commands])
    c_theirs = np.array([c.command for c in clarabel_result.commands])
    report = result.controller_report
    return {
        "commands": len(c_ours),
        "max_command_diff_rad": float(np.max(np.abs(c_ours - c_theirs))) if c_ours.shape == c_theirs.shape else None,
        "metrics": {key: {"clarabel": theirs[key], "daqp": ours[key]} for key in METRIC_TOLERANCES},
        "verdicts_equal": ours["meets"] == theirs["meets"],
        "daqp_fallbacks": report["daqp_fallbacks"],
        "fallbacks": report["fallbacks"],
        "limiter_acts": report["limiter_acts"],
    }


def verdict(case: dict) -> bool:
    same, loop = case["same_qps"], case["closed_loop"]
    first_ok = same["max_first_move_diff_rad"] is not None and same["max_first_move_diff_rad"] <= FIRST_MOVE_TOLERANCE_RAD
    metrics_ok = all(abs(m["daqp"] - m["clarabel"]) <= METRIC_TOLERANCES[k] for k, m in loop["metrics"].items())
    return first_ok and metrics_ok and loop["verdicts_equal"] and same["clarabel_unusable_qps"] == 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", choices=NOISES, action="append", help="noise case(s); default every one")
    parser.add_argument("--method", choices=METHOD_KEYS, action="append", help="method(s); default every one")
    parser.add_argument("--seeds", type=int, default=2, help="seeds 1..N of each noisy case (default 2)")
    parser.add_argument("--exact", action="store_true", help="also compare both with Clarabel at 1e-12 tolerances")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    base = load_scenario()
    cases = {}
    for noise in args.noise or NOISES:
        for seed in seeds_for(noise, tuple(range(1, args.seeds + 1))):
            for method in args.method or METHOD_KEYS:
                scenario = scenario_for(base, noise, seed, method)
                same, clarabel_result = same_qps(scenario, args.exact)
                case = {"same_qps": same, "closed_loop": closed_loop(scenario, clarabel_result)}
                case["agrees"] = verdict(case)
                cases[f"{noise}/{seed}/{method}"] = case
                if not args.json:
                    print_case(f"{noise}/{seed}/{method}", case, args.exact)
    if args.json:
        print(json.dumps({"first_move_tolerance_rad": FIRST_MOVE_TOLERANCE_RAD, "metric_tolerances": METRIC_TOLERANCES,
                          "cases": cases}, indent=2))  # fmt: skip
    else:
        agree = sum(c["agrees"] for c in cases.values())
        print(f"{agree} of {len(cases)} cases agree (first move <= {FIRST_MOVE_TOLERANCE_RAD:g} rad on every "
              f"QP; metrics within {METRIC_TOLERANCES}, same verdicts)")  # fmt: skip
    return 0 if all(c["agrees"] for c in cases.values()) else 1


def print_case(key: str, case: dict, exact: bool) -> None:
    same, loop = case["same_qps"], case["closed_loop"]
    m = loop["metrics"]
    line = (f"{key:22s} QPs {same['qps']:5d}  first move max {same['max_first_move_diff_rad']:.1e} "
            f"(median {same['median_first_move_diff_rad']:.1e}) plan {same['max_plan_diff_rad']:.1e} rad  "
            f"obj {same['objective_daqp_minus_clarabel']['min']:+.1e}..{same['objective_daqp_minus_clarabel']['max']:+.1e}  "
            f"it {same['daqp_iterations']['median']:.0f}/{same['daqp_iterations']['max']}  "
            f"DAQP failed {same['daqp_failed_qps']}")  # fmt: skip
    cf = same["max_first_move_from_closed_form_rad"]
    line += (f"\n{'':22s} {same['qps_without_bound_active']} QPs with no bound active, first move from -H^-1 f: "
             f"clarabel {cf['clarabel']:.1e}, daqp {cf['daqp']:.1e}; DAQP's KKT residual <= {same['daqp_max_kkt_residual']:.1e}")  # fmt: skip
    if exact:
        e = same["max_first_move_from_exact_rad"]
        line += f"  from exact: clarabel {e['clarabel']:.1e} daqp {e['daqp']:.1e}"
    print(line)
    print(f"{'':22s} closed loop: commands max diff {loop['max_command_diff_rad']:.1e} rad; "
          + "; ".join(f"{k} {v['clarabel']:.4f} / {v['daqp']:.4f}" for k, v in m.items())
          + f"; verdicts {'same' if loop['verdicts_equal'] else 'DIFFER'}; DAQP fallbacks {loop['daqp_fallbacks']}, "
          f"holds {loop['fallbacks']}, limiter {loop['limiter_acts']}  -> {'agrees' if case['agrees'] else 'DISAGREES'}",
          flush=True)  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
