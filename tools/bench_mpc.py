"""Time one MPC step (QP included) on the Table 5.7 problem, beside the unconstrained closed form.

    .venv/bin/python tools/bench_mpc.py [--steps 4000] [--cpu 0] [--json]
    .venv/bin/python tools/bench_mpc.py --schemes     # closed-loop comparison of 100 Hz schemes

The timing is one repeat of the Table 5.7 cell of `rt-target bench`'s MPC grid
(rt_target/apps/bench/mpc.py, which says what is timed); `rt-target bench` runs the whole grid
of horizons with repeats. Figures are wall-clock per call on this machine; a noisy VM
inflates p99 (`rt-target bench` gives each figure's spread over its repeats).

--schemes flies the default scenario (clean, true model, lockstep) once per way of fitting
the 0.1 s model to the 100 Hz task, the evidence behind docs/mpc.md's choice.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mpc_node.controller import ControlMemory, ModelController, StepOutcome  # noqa: E402
from mpc_node.fixed_model import FixedModelSource  # noqa: E402
from mpc_node.limiter import limit_command  # noqa: E402
from mpc_node.task import MpcTask  # noqa: E402
from rt_target.apps.bench import mpc as bench_mpc  # noqa: E402
from plant_node.metrics import control_metrics  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402

WARMUP_STEPS = 200


def bench(n_steps: int) -> dict:
    """The Table 5.7 cell of `rt-target bench`'s MPC grid (rt_target/apps/bench/mpc.py), one repeat:
    on Clarabel, as the grid is."""
    default = load_scenario()
    scenario = default.with_config("mpc", replace(default.config_of("mpc"), solver="clarabel"))
    config = scenario.config_of("mpc")
    P, M = config.prediction_horizon, config.control_horizon
    r = bench_mpc.fly(P, M, n_steps, WARMUP_STEPS, scenario)
    return {
        "problem": f"P={P} M={M}, {r['variables']} variables, {r['inequalities']} inequalities (Table 5.7)",
        "steps": n_steps,
        "steps_at_rate_bound": r["steps_at_rate_bound"],
        "mpc_step": _renamed(r["step_us"]),
        "qp_solve": _renamed(r["solve_us"]),
        "unconstrained_closed_form": _renamed(r["closed_form_us"]),
        "ratio_step_to_closed_form_median": r["ratio_step_to_closed_form"],
        "ratio_solve_to_closed_form_median": r["ratio_solve_to_closed_form"],
    }


def _renamed(stats: dict) -> dict:
    return {f"{k}_us": v for k, v in stats.items()}


# ------------------------------------------------------------ 100 Hz schemes compared


class DelayCompensated(ModelController):
    """Re-plan every 10 ms, from the state predicted at the command's effective tick
    (one task period ahead, with the command in effect meanwhile; needs a real log of A)."""

    def __init__(self, model, config, task_period_s, C=None):
        super().__init__(model, config, task_period_s, C)
        fine = model.to_continuous().discretize(task_period_s)
        self._A_fine, self._B_fine = fine.A, fine.B

    def step(self, memory, x, reference):
        return super().step(memory, self._A_fine @ np.asarray(x, float) + self._B_fine @ memory.u_cmd, reference)


class RampedFirstMove(ModelController):
    """Re-plan every 10 ms; the first move is a 0.1 s move (bound rate * Ts) of which one
    tenth is applied per 10 ms (the 'ramp' reading of the 0.1 s plan)."""

    def __init__(self, model, config, task_period_s, C=None):
        super().__init__(model, config, task_period_s, C)
        self._fraction = task_period_s / config.ts_s
        self.move_max[0] = self.move_max[1]

    def step(self, memory, x, reference):
        x = np.asarray(x, float)
        u_int = self.integral.step(memory.u_int, reference, x)
        solution = self.qp.solve(self.qp.gradient(x, memory.u_mpc, reference), self.bounds(memory, u_int))
        wanted = memory.u_mpc + self._fraction * solution.du[: self.n_inputs] + u_int
        command, acted = limit_command(wanted, memory.u_cmd, self.u_max, self.step_max * self._fraction)
        outcome = StepOutcome(command, False, solution.status, acted, solution.du)
        return ControlMemory(command - u_int, u_int, command), outcome


class TenHzPlan(ModelController):
    """The textbook 10 Hz MPC: plan every Ts, first move bound rate * Ts, the move applied
    as a step (`ramp=False`, the thesis's reading) or spread over the 10 task periods.
    The integral still runs at 100 Hz. Keeps a step counter: for this comparison only."""

    def __init__(self, model, config, task_period_s, C=None, ramp=False):
        super().__init__(model, config, config.ts_s, C)
        self.integral = type(self.integral)(self.integral.loops, task_period_s, self.integral.limits)
        self._per_plan = round(config.ts_s / task_period_s)
        self._ramp, self._count, self._base, self._move = ramp, 0, None, None

    def step(self, memory, x, reference):
        x = np.asarray(x, float)
        u_int = self.integral.step(memory.u_int, reference, x)
        if self._count % self._per_plan == 0:
            solution = self.qp.solve(self.qp.gradient(x, memory.u_mpc, reference), self.bounds(memory, u_int))
            self._base, self._move = memory.u_mpc.copy(), solution.du[: self.n_inputs]
        self._count += 1
        share = (self._count - 1) % self._per_plan + 1 if self._ramp else self._per_plan
        wanted = self._base + self._move * share / self._per_plan + u_int
        step_max = self.step_max / self._per_plan if self._ramp else self.step_max
        command, acted = limit_command(wanted, memory.u_cmd, self.u_max, step_max)
        return ControlMemory(command - u_int, u_int, command), StepOutcome(command, False, "Solved", acted, self._move)


SCHEMES = {
    "re-plan 10 ms, first move <= rate*10ms (chosen)": ModelController,
    "  same + 10 ms delay compensation": DelayCompensated,
    "re-plan 10 ms, ramped 0.1 s first move": RampedFirstMove,
    "10 Hz plan, move ramped over 10 periods": lambda *a: TenHzPlan(*a, ramp=True),
    "10 Hz plan, move as a step (thesis)": TenHzPlan,
}


def compare_schemes() -> list[dict]:
    scenario = load_scenario()
    step_max = np.radians(scenario.config_of("mpc").rate_limits_dps) * scenario.period_ticks("mpc") * scenario.tick_s
    rows = []
    for name, controller_cls in SCHEMES.items():
        task = MpcTask(scenario)
        task.build_controller = lambda model, cls=controller_cls, t=task: cls(model, t.config, t.period_s)
        true_model = FixedModelSource(scenario, scenario.graph["dmdc"])
        result = simulate(scenario, "mpc", tasks={"dmdc": true_model, "mpc": task})
        m = control_metrics(result.trace)
        command = result.trace.command[scenario.control_start_tick - 1 :]
        worst = float(np.max(np.abs(np.diff(command, axis=0)) / step_max))
        rows.append({"scheme": name, "tau_r_s": m["tau_r_s"], "p_max_dps": m["p_max_dps"],
                     "beta_max_deg": m["beta_max_deg"], "ce_deg_s": m["ce_deg_s"], "cre_deg": m["cre_deg"],
                     "max_10ms_change_over_bound": worst, "wall_s": result.wall_s})  # fmt: skip
    return rows


def print_schemes(rows) -> None:
    print("Default scenario, clean, true model; CE in deg s, CRE in deg; last column: largest")
    print("10 ms command change / (rate limit * 10 ms), which must be <= 1.")
    print(f"{'scheme':50s}{'tau_r s':>8s}{'p_max':>7s}{'|beta|':>7s}{'CE da':>7s}{'CE dr':>7s}"
          f"{'CRE da':>8s}{'CRE dr':>8s}{'rate':>6s}")  # fmt: skip
    for r in rows:
        print(f"{r['scheme']:50s}{r['tau_r_s']:8.3f}{r['p_max_dps']:7.1f}{r['beta_max_deg']:7.2f}"
              f"{r['ce_deg_s']['da']:7.1f}{r['ce_deg_s']['dr']:7.1f}{r['cre_deg']['da']:8.1f}"
              f"{r['cre_deg']['dr']:8.1f}{r['max_10ms_change_over_bound']:6.2f}")  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000, help="timed steps after %d warm-up steps" % WARMUP_STEPS)
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU first")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--schemes", action="store_true", help="compare the 100 Hz schemes in closed loop instead")
    args = parser.parse_args(argv)
    if args.steps < 100:
        parser.error(f"--steps {args.steps}: need at least 100 for a p99")
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    if args.schemes:
        rows = compare_schemes()
        print(json.dumps(rows, indent=2)) if args.json else print_schemes(rows)
        return 0
    result = bench(args.steps)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"MPC step benchmark: {result['problem']}; {result['steps']} steps, "
          f"{result['steps_at_rate_bound']} with the first move at its rate bound")  # fmt: skip
    print(f"{'':28s}{'median us':>12s}{'p99 us':>12s}{'max us':>12s}")
    for key, label in (("mpc_step", "MpcTask.step (QP incl.)"), ("qp_solve", "Clarabel solve alone"),
                       ("unconstrained_closed_form", "unconstrained -H^-1 f")):  # fmt: skip
        s = result[key]
        print(f"{label:28s}{s['median_us']:12.1f}{s['p99_us']:12.1f}{s['max_us']:12.1f}")
    print(f"ratio of medians: step / closed form = {result['ratio_step_to_closed_form_median']:.1f}, "
          f"solve / closed form = {result['ratio_solve_to_closed_form_median']:.1f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
