"""Is DAQP's answer at least as close to the optimum as Clarabel's? Every QP of the study's flights.

    .venv/bin/python tools/solver_agreement.py                 # every study case, seeds 1-2 of the noisy ones
    .venv/bin/python tools/solver_agreement.py --noise high --method robust --seeds 1 --json

Per case (rt_target/apps/study/cases.py: noise x identification method, the MPC flying) the
case is flown twice in lockstep, with [mpc] solver = "clarabel" and "daqp", and every QP of
both flights is solved by both solvers: on Clarabel's flight DAQP solves beside it, warm-
started from its own optimum of the step before as it is when it flies; on DAQP's flight
Clarabel (no warm start) solves each QP after it. On every QP, by the formulas of
tools/qp_optimality.py:
- DAQP has an optimum (exit flag 1);
- each of DAQP's four KKT residuals (stationarity, primal and dual feasibility,
  complementarity) is at most Clarabel's, or within float64's floor at DAQP's answer;
- the exact optimum (DAQP's working set as equalities, its KKT system solved by numpy in
  float64) is certified (multipliers >= 0, every row held), and DAQP's first move and whole
  plan are no farther from it than Clarabel's, or within its rounding bound;
- where OSQP (eps 1e-10, polished; `pip install -e '.[bench]'`) is solved and polished,
  DAQP's first move and plan are no farther from OSQP's than Clarabel's, or within OSQP's
  accuracy there.
Closed loop: the Table 5.6 verdicts of DAQP's flight are those of Clarabel's. DAQP meets
the criterion (docs/mpc.md, "QP solver", stated before anything was measured) when all of
this holds in every case; the exit status is 0 then, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mpc_node.task import MpcTask  # noqa: E402
from plant_node.metrics import control_metrics  # noqa: E402
from qp_optimality import (  # noqa: E402
    RESIDUALS,
    OsqpReference,
    at_least_as_close,
    daqp_working_rows,
    exact_optimum,
    kkt_floors,
    kkt_residuals,
)
from rt_target.apps.study.cases import METHOD_KEYS, NOISES, scenario_for, seeds_for  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402

METRICS = ("tau_r_s", "p_max_dps", "beta_max_deg")
DISTANCES = ("first_move", "plan")


def with_solver(scenario, solver: str):
    return scenario.with_config("mpc", replace(scenario.config_of("mpc"), solver=solver))


def flight(scenario, flown: str) -> tuple[list[dict], object]:
    """One lockstep flight with `flown` solving, every QP recorded with both solvers' answers."""
    task = MpcTask(with_solver(scenario, "daqp"))  # DAQP's workspace exists either way
    qps = []
    build = task.build_controller

    def building(model):
        controller = build(model)
        qp = controller.qp

        def solve(f, b, warm_start=None):
            f, b = np.asarray(f, float), np.asarray(b, float)
            daqp_answer = qp.solve_daqp(f, b, warm_start)
            clarabel_answer = qp.solve_clarabel(f, b)
            qps.append({"qp": qp, "f": f, "b": b, "daqp": daqp_answer, "clarabel": clarabel_answer})
            if flown == "daqp":  # as MpcQp.solve: Clarabel's answer where DAQP has no optimum
                return daqp_answer if daqp_answer.daqp_failure is None else clarabel_answer
            return replace(clarabel_answer, active_set=daqp_answer.active_set)  # DAQP's warm starts follow its own answers

        qp.solve = solve
        return controller

    task.build_controller = building
    return qps, simulate(task.scenario, "mpc", tasks={"mpc": task})


def judge(qps: list[dict], use_osqp: bool) -> dict:
    """Every QP of a flight against the criterion; the worst figures and the failures."""
    osqp_by_qp = {}
    worst = {"daqp": {k: 0.0 for k in RESIDUALS}, "clarabel": {k: 0.0 for k in RESIDUALS}}
    farthest = {ref: {s: {d: 0.0 for d in DISTANCES} for s in ("daqp", "clarabel")} for ref in ("exact", "osqp")}
    failures, counts = [], {"qps": len(qps), "daqp_no_optimum": 0, "not_certified": 0, "osqp_judged": 0,
                            "osqp_not_reference": 0, "no_bound_active": 0}  # fmt: skip
    closed_form = {"daqp": 0.0, "clarabel": 0.0}
    iterations = []
    for i, row in enumerate(qps):
        qp, f, b, ours, theirs = row["qp"], row["f"], row["b"], row["daqp"], row["clarabel"]
        H, A, nu = qp.H, qp.A, qp.prediction.n_inputs
        if not ours.ok:
            counts["daqp_no_optimum"] += 1
            failures.append(f"QP {i}: DAQP has no optimum ({ours.daqp_failure})")
            continue
        if not theirs.ok:
            failures.append(f"QP {i}: Clarabel has no answer ({theirs.status})")
            continue
        iterations.append(ours.iterations)
        r_ours = kkt_residuals(H, f, A, b, ours.du, ours.z)
        r_theirs = kkt_residuals(H, f, A, b, theirs.du, theirs.z)
        floors = kkt_floors(H, f, A, b, ours.du, ours.z)
        for k in RESIDUALS:
            worst["daqp"][k] = max(worst["daqp"][k], r_ours[k])
            worst["clarabel"][k] = max(worst["clarabel"][k], r_theirs[k])
            if not at_least_as_close(r_ours[k], r_theirs[k], floors[k]):
                failures.append(f"QP {i}: DAQP's {k} residual {r_ours[k]:.3g} > Clarabel's {r_theirs[k]:.3g} "
                                f"(floor {floors[k]:.3g})")  # fmt: skip
        rows = daqp_working_rows(ours.active_set)
        exact = exact_optimum(H, f, A, b, rows)
        references = {}
        if exact.certified:
            references["exact"] = (exact.du, exact.rounding_bound)
        else:
            counts["not_certified"] += 1
            failures.append(f"QP {i}: DAQP's working set is not the optimum's: {exact.why}")
        if use_osqp:
            if qp not in osqp_by_qp:
                osqp_by_qp[qp] = OsqpReference(H, A)
            du_osqp, _, accuracy = osqp_by_qp[qp].solve(f, b)
            if du_osqp is None:
                counts["osqp_not_reference"] += 1
            else:
                counts["osqp_judged"] += 1
                references["osqp"] = (du_osqp, accuracy)
        for ref, (du_ref, accuracy) in references.items():
            for d in DISTANCES:
                part = slice(0, nu) if d == "first_move" else slice(None)
                ours_d = float(np.max(np.abs(ours.du[part] - du_ref[part])))
                theirs_d = float(np.max(np.abs(theirs.du[part] - du_ref[part])))
                farthest[ref]["daqp"][d] = max(farthest[ref]["daqp"][d], ours_d)
                farthest[ref]["clarabel"][d] = max(farthest[ref]["clarabel"][d], theirs_d)
                if not at_least_as_close(ours_d, theirs_d, accuracy):
                    failures.append(f"QP {i}: DAQP's {d} {ours_d:.3g} rad from {ref} > Clarabel's {theirs_d:.3g} "
                                    f"(accuracy {accuracy:.3g})")  # fmt: skip
        if len(rows) == 0:  # no bound in the working set: the optimum is -H^-1 f, a reference neither solver computes
            counts["no_bound_active"] += 1
            free = qp.unconstrained(f)[:nu]
            for s, answer in (("daqp", ours), ("clarabel", theirs)):
                closed_form[s] = max(closed_form[s], float(np.max(np.abs(answer.du[:nu] - free))))
    return {
        "counts": counts,
        "max_residuals": worst,
        "max_distance_rad": farthest,
        "max_first_move_from_closed_form_rad": closed_form,
        "daqp_iterations": {"median": float(np.median(iterations)), "max": int(max(iterations))} if iterations else None,
        "failures": failures,
    }


def closed_loop(clarabel_result, daqp_result) -> dict:
    ours, theirs = control_metrics(daqp_result.trace), control_metrics(clarabel_result.trace)
    c_ours = np.array([c.command for c in daqp_result.commands])
    c_theirs = np.array([c.command for c in clarabel_result.commands])
    return {
        "metrics": {key: {"clarabel": theirs[key], "daqp": ours[key]} for key in METRICS},
        "verdicts": {"clarabel": theirs["meets"], "daqp": ours["meets"]},
        "verdicts_equal": ours["meets"] == theirs["meets"],
        "max_command_diff_rad": float(np.max(np.abs(c_ours - c_theirs))) if c_ours.shape == c_theirs.shape else None,
    }


def run_case(scenario, use_osqp: bool) -> dict:
    qps_c, result_c = flight(scenario, "clarabel")
    qps_d, result_d = flight(scenario, "daqp")
    case = {"clarabel_flight": judge(qps_c, use_osqp), "daqp_flight": judge(qps_d, use_osqp),
            "closed_loop": closed_loop(result_c, result_d)}  # fmt: skip
    case["meets"] = (not case["clarabel_flight"]["failures"] and not case["daqp_flight"]["failures"]
                     and case["closed_loop"]["verdicts_equal"])  # fmt: skip
    return case


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", choices=NOISES, action="append", help="noise case(s); default every one")
    parser.add_argument("--method", choices=METHOD_KEYS, action="append", help="method(s); default every one")
    parser.add_argument("--seeds", type=int, default=2, help="seeds 1..N of each noisy case (default 2)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        import osqp  # noqa: F401

        use_osqp = True
    except ImportError:
        use_osqp = False
        print("OSQP is not installed (pip install -e '.[bench]'): its part of the criterion is not judged",
              file=sys.stderr)  # fmt: skip
    base = load_scenario()
    cases = {}
    if not args.json:
        print(HEADER)
    for noise in args.noise or NOISES:
        for seed in seeds_for(noise, tuple(range(1, args.seeds + 1))):
            for method in args.method or METHOD_KEYS:
                key = f"{noise}/{seed}/{method}"
                cases[key] = run_case(scenario_for(base, noise, seed, method), use_osqp)
                if not args.json:
                    print_case(key, cases[key], flush=True)
    meets = use_osqp and all(c["meets"] for c in cases.values())
    if args.json:
        print(json.dumps({"osqp": use_osqp, "meets": meets, "cases": cases}, indent=2))
    else:
        print_summary(cases, use_osqp)
    return 0 if meets else 1


HEADER = ("| case | flight | QPs | no bound | DAQP it med/max | stationarity D / C | primal D / C "
          "| complementarity D / C | first move from exact D / C | plan from exact D / C | first move from OSQP D / C "
          "| OSQP judged | from −H⁻¹f D / C | τ_r s C / D | \\|p\\|max °/s C / D | \\|β\\|max ° C / D | verdicts | meets |\n"
          "|" + "---|" * 18)  # fmt: skip


def print_case(key: str, case: dict, flush: bool = False) -> None:
    loop = case["closed_loop"]
    for name in ("clarabel_flight", "daqp_flight"):
        j = case[name]
        r, d, c = j["max_residuals"], j["max_distance_rad"], j["counts"]
        pair = lambda a, b: f"{a:.1e} / {b:.1e}"  # noqa: E731
        osqp = d["osqp"] if c["osqp_judged"] else None
        cells = [key if name == "clarabel_flight" else "", name.split("_")[0], str(c["qps"]), str(c["no_bound_active"]),
                 f"{j['daqp_iterations']['median']:.0f}/{j['daqp_iterations']['max']}",
                 pair(r["daqp"]["stationarity"], r["clarabel"]["stationarity"]),
                 pair(r["daqp"]["primal"], r["clarabel"]["primal"]),
                 pair(r["daqp"]["complementarity"], r["clarabel"]["complementarity"]),
                 pair(d["exact"]["daqp"]["first_move"], d["exact"]["clarabel"]["first_move"]),
                 pair(d["exact"]["daqp"]["plan"], d["exact"]["clarabel"]["plan"]),
                 pair(osqp["daqp"]["first_move"], osqp["clarabel"]["first_move"]) if osqp else "—",
                 f"{c['osqp_judged']}/{c['qps']}",
                 pair(j["max_first_move_from_closed_form_rad"]["daqp"], j["max_first_move_from_closed_form_rad"]["clarabel"])]  # fmt: skip
        if name == "clarabel_flight":
            m = loop["metrics"]
            cells += [f"{m[k]['clarabel']:.4f} / {m[k]['daqp']:.4f}" for k in METRICS]
            cells += ["same" if loop["verdicts_equal"] else "DIFFER", "yes" if case["meets"] else "**no**"]
        else:
            cells += [""] * 5
        print("| " + " | ".join(cells) + " |", flush=flush)
    for name in ("clarabel_flight", "daqp_flight"):
        for failure in case[name]["failures"][:5]:
            print(f"  {key} {name}: {failure}", flush=flush)


def print_summary(cases: dict, use_osqp: bool) -> None:
    """The verdict, and the worst figure of each solver over every QP of every case (docs/mpc.md's table)."""
    judged = [case[f] for case in cases.values() for f in ("clarabel_flight", "daqp_flight")]
    total = lambda key: sum(j["counts"][key] for j in judged)  # noqa: E731
    failing = [k for k, c in cases.items() if not c["meets"]]
    print(f"\n{len(cases) - len(failing)} of {len(cases)} cases meet the criterion over {total('qps')} QPs"
          + (f"; failing: {', '.join(failing)}" if failing else "") + "\n")  # fmt: skip
    print("| largest over every QP | DAQP | Clarabel |\n|---|---|---|")
    rows = (("stationarity ‖H Δu + f + Aᵀz‖∞", lambda j, s: j["max_residuals"][s]["stationarity"]),
            ("primal feasibility max(0, max(A Δu − b))", lambda j, s: j["max_residuals"][s]["primal"]),
            ("dual feasibility max(0, max(−z))", lambda j, s: j["max_residuals"][s]["dual"]),
            ("complementarity max \\|z_i (b − A Δu)_i\\|", lambda j, s: j["max_residuals"][s]["complementarity"]),
            ("first move from the exact optimum, rad", lambda j, s: j["max_distance_rad"]["exact"][s]["first_move"]),
            ("whole plan from the exact optimum, rad", lambda j, s: j["max_distance_rad"]["exact"][s]["plan"]))
    if use_osqp:
        rows += (("first move from OSQP's, rad", lambda j, s: j["max_distance_rad"]["osqp"][s]["first_move"]),
                 ("whole plan from OSQP's, rad", lambda j, s: j["max_distance_rad"]["osqp"][s]["plan"]))
    rows += (("first move from −H⁻¹f where no bound is active, rad", lambda j, s: j["max_first_move_from_closed_form_rad"][s]),)
    for label, pick in rows:
        print(f"| {label} | {max(pick(j, 'daqp') for j in judged):.1e} | {max(pick(j, 'clarabel') for j in judged):.1e} |")
    loops = [c["closed_loop"] for c in cases.values()]
    spread = {k: max(abs(l["metrics"][k]["daqp"] - l["metrics"][k]["clarabel"]) for l in loops) for k in METRICS}
    iterations = [j["daqp_iterations"] for j in judged if j["daqp_iterations"]]
    print(f"\nQPs: {total('qps')} ({total('no_bound_active')} with no bound active); DAQP without an optimum: "
          f"{total('daqp_no_optimum')}; DAQP's working set not the optimum's: {total('not_certified')}; "
          f"OSQP solved and polished (judged): {total('osqp_judged') if use_osqp else 'not installed'}, "
          f"not (counted): {total('osqp_not_reference') if use_osqp else '-'}; DAQP iterations median "
          f"{min(i['median'] for i in iterations):.0f}-{max(i['median'] for i in iterations):.0f}, "
          f"max {max(i['max'] for i in iterations)}")  # fmt: skip
    print(f"closed loop: Table 5.6 verdicts the same in {sum(l['verdicts_equal'] for l in loops)} of {len(loops)} "
          f"cases; DAQP - Clarabel at most tau_r {spread['tau_r_s']:.1e} s, |p|max {spread['p_max_dps']:.1e} deg/s, "
          f"|beta|max {spread['beta_max_deg']:.1e} deg; commands step by step within "
          f"{max(l['max_command_diff_rad'] for l in loops):.1e} rad")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
