"""What sets the roll-rate rise time: the default flight's first roll step flown again with
one thing changed at a time, for the classical law and the MPC.

    python tools/rise_time.py [--controller classic|mpc|both] [--prefilter-s 0.36]

Each row is a lockstep flight of the default scenario (clean data) with one change:
  as is                        the scenario unchanged
  no aileron rate limit        the plant's aileron rate limit x100 (and, for the MPC, its
                               own rate bound likewise)
  no surface limits            both surfaces' rate and position limits x100 (the MPC's too)
  linear aircraft              no beta^2, beta^3 terms, small-angle kinematics
  roll-command prefilter T     p_com through a first-order lag of time constant T (the
                               classical law only: a command shaped before the loop)
and prints tau_r of the first roll step and of all of them (plant_node/metrics.py: the time
from a command step until the true p covers 63.2 % of the change), and |p|max.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from plant_node.metrics import control_metrics, roll_step_times, time_constant_s  # noqa: E402
from plant_node.plant import Plant  # noqa: E402
from plant_node.task import PlantTask, plant_params_for  # noqa: E402
from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402

WIDE = 100.0  # a limit this many times the real one never binds


class PrefilteredReferences:
    """The plant's references with p_com through a first-order lag (time constant `tau_s`),
    tabulated per tick once: the tick asks `at(t_s)` in order."""

    def __init__(self, references, tick_s: float, end_s: float, tau_s: float):
        self.inner = references
        n = int(round(end_s / tick_s)) + 2
        raw = np.array([references.at(k * tick_s)[0] for k in range(n)])
        alpha = tick_s / (tau_s + tick_s)  # backward Euler of tau x' + x = u
        out = np.empty(n)
        value = 0.0
        for k in range(n):
            value += alpha * (raw[k] - value)
            out[k] = value
        self.filtered, self.tick_s = out, tick_s

    def at(self, t_s: float):
        k = min(int(round(t_s / self.tick_s)), self.filtered.size - 1)
        return float(self.filtered[k]), self.inner.at(t_s)[1]

    def table(self):
        raise AttributeError("a prefiltered command is not piecewise constant: the tick runs in Python")


def _widened(actuator, rate: bool, position: bool):
    return replace(actuator, rate_limit_rad_s=actuator.rate_limit_rad_s * (WIDE if rate else 1.0),
                   position_limit_rad=actuator.position_limit_rad * (WIDE if position else 1.0))  # fmt: skip


def fly(controller: str, *, aileron_rate=False, all_limits=False, linear=False, prefilter_s=None) -> dict:
    scenario = load_scenario().with_run_options(controller=controller)
    if controller == "mpc" and (aileron_rate or all_limits):
        mpc = scenario.config_of("mpc")
        rates = (mpc.rate_limits_dps[0] * WIDE, mpc.rate_limits_dps[1] * (WIDE if all_limits else 1.0))
        inputs = tuple(x * WIDE for x in mpc.input_limits_deg) if all_limits else mpc.input_limits_deg
        scenario = scenario.with_config("mpc", replace(mpc, rate_limits_dps=rates, input_limits_deg=inputs))
    plant_task = PlantTask(scenario, controller=controller if controller == "classic" else None)
    params = plant_params_for(scenario)
    params = replace(params, aileron=_widened(params.aileron, aileron_rate or all_limits, all_limits),
                     rudder=_widened(params.rudder, all_limits, all_limits),
                     aircraft=replace(params.aircraft, nonlinear=not linear))  # fmt: skip
    plant_task.plant = Plant(params)
    batch = True
    if prefilter_s:
        plant_task.references = PrefilteredReferences(plant_task.references, scenario.tick_s, scenario.phases.end_s,
                                                      prefilter_s)  # fmt: skip
        batch = False
    raw = PlantTask(scenario).references  # the command as the scenario gives it, before any prefilter
    result = simulate(scenario, controller, tasks={"plant": plant_task}, batch_clock=batch)
    trace = result.trace
    metrics = control_metrics(trace)
    # tau_r against the command's own steps (a prefiltered p_com in the trace has none)
    p_com = np.array([raw.at(t)[0] for t in trace.t_s])
    steps = roll_step_times(trace.t_s, p_com, trace.phase == 2)
    taus = [time_constant_s(trace.t_s, trace.x[:, 1], p_com, i) for i in steps]
    return {"tau_r_s": taus[0] if taus else None, "all_tau_r_s": [t for t in taus if t is not None],
            "p_max_dps": metrics["p_max_dps"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", choices=("classic", "mpc", "both"), default="both")
    parser.add_argument("--prefilter-s", type=float, default=0.36, metavar="T",
                        help="the roll-command prefilter's time constant (default 0.36 s)")
    args = parser.parse_args(argv)
    if not args.prefilter_s > 0:
        parser.error(f"--prefilter-s {args.prefilter_s}: must be > 0 s")
    controllers = ("classic", "mpc") if args.controller == "both" else (args.controller,)
    variants = [("as is", {}), ("no aileron rate limit", {"aileron_rate": True}),
                ("no surface limits", {"all_limits": True}), ("linear aircraft", {"linear": True}),
                (f"roll-command prefilter {args.prefilter_s:g} s", {"prefilter_s": args.prefilter_s})]  # fmt: skip
    print(f"{'controller':<10} {'change':<34}{'tau_r first':>12}{'tau_r all steps':>22}{'|p|max':>9}")
    for controller in controllers:
        for name, change in variants:
            if controller == "mpc" and "prefilter_s" in change:
                continue  # the MPC takes the command as its reference; a prefilter is a design of its own
            r = fly(controller, **change)
            steps = r["all_tau_r_s"] or []
            spread = f"{min(steps):.3f}-{max(steps):.3f}" if steps else "n/a"
            tau = "n/a" if r["tau_r_s"] is None else f"{r['tau_r_s']:.3f} s"
            print(f"{controller:<10} {name:<34}{tau:>12}{spread + ' s':>22}{r['p_max_dps']:>8.1f}", flush=True)
    print(f"(thesis: classical law {0.59:g} s, MPC {0.451:g} s; its control-law diagram is not printed)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
