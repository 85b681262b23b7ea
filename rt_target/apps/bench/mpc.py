"""MPC step time (QP included), the Clarabel QP against the unconstrained closed form,
and the memory of the prediction matrices, over a grid of horizons.

Every problem is built by mpc_node's own classes (MpcTask -> ModelController ->
prediction_matrices, MpcQp) on the true discrete model (eq 5.3), with the scenario's
Table 5.7 weights and limits and only the horizons changed. The task flies the true
linear aircraft (discretised at the task's 10 ms) through +-30 deg/s roll-rate steps,
so the QP meets its rate and amplitude bounds as in the control phase. Per step, on the
same data and back to back: the Clarabel solve alone, the closed form -H^-1 f
(gradient and Cholesky solve), and the whole `MpcTask.step` (integral, bounds, solve,
limiter, command).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mpc_node.task import MpcTask
from plant_node.linearize import trim_linearization, true_discrete_model
from rt_target.apps.bench.timing import call_stats_us, clock_ns, series_fits, spread, spread_of
from rt_target.config.scenario import load_scenario
from rt_target.core.signals import ModelUpdate, MpcSample

PREDICTION_HORIZONS = (10, 20, 40, 80, 160)
CONTROL_HORIZONS = (2, 5, 10, 20)
TABLE_5_7 = (40, 10)
ACTIVE_TOLERANCE = 1e-7  # rad: a bound whose slack is below this is active


def roll_command_rad_s(step: int) -> float:
    """+30, 0, -30, 0 deg/s, 1.5 s each (150 steps of 10 ms)."""
    return math.radians((30.0, 0.0, -30.0, 0.0)[(step // 150) % 4])


def grid_cells(prediction_horizons=PREDICTION_HORIZONS, control_horizons=CONTROL_HORIZONS) -> list[tuple[int, int]]:
    """(P, M) pairs of the grid; M > P is not a problem (moves are held inside P)."""
    return [(P, M) for P in prediction_horizons for M in control_horizons if M <= P]


def task_for(prediction_horizon: int, control_horizon: int, scenario=None, builds: int = 1):
    """(task, state with the true model taken, per-build ns) for the scenario's MPC with
    other horizons. A build is what a model update costs the task: prediction matrices,
    H, the constraint matrix, the Clarabel solver, the integral gains."""
    scenario = scenario or load_scenario()
    name = scenario.controller
    mpc = replace(scenario.config_of(name), prediction_horizon=prediction_horizon, control_horizon=control_horizon)
    task = MpcTask(scenario.with_config(name, mpc))
    model = ModelUpdate(0, 0, true_discrete_model(mpc.ts_s), {})
    build_ns = []
    for _ in range(max(1, builds)):
        t0 = clock_ns()
        state = task.take_model(task.initial_state(), model)
        build_ns.append(clock_ns() - t0)
    return task, state, build_ns


def memory_bytes(controller) -> dict:
    """Bytes of the prediction matrices and of the QP's H and constraint matrix, as stored."""
    pred, qp = controller.prediction, controller.qp
    sizes = {"Sx": pred.Sx.nbytes, "Su1": pred.Su1.nbytes, "Su": pred.Su.nbytes, "H": qp.H.nbytes, "A": qp.A.nbytes}
    sizes["total"] = sum(sizes.values())
    return sizes


def fly(prediction_horizon: int, control_horizon: int, n_steps: int, warmup_steps: int, scenario=None,
        builds: int = 3) -> dict:  # fmt: skip
    """One repeat on one (P, M): per-call times of solve, closed form and step, in us, and
    of the build a model update costs (the first build, with its first calls, not counted)."""
    task, state, build_ns = task_for(prediction_horizon, control_horizon, scenario, builds + 1)
    controller = state.controller
    qp = controller.qp
    tick = task.control_start_tick - task.period_ticks
    aircraft = trim_linearization().discretize(task.period_s)
    x, applied = np.zeros(4), (0.0, 0.0)
    step_ns, solve_ns, closed_ns = [], [], []
    at_rate_bound = any_bound_active = 0
    for j in range(warmup_steps + n_steps):
        p_com = roll_command_rad_s(j)
        sample = MpcSample(tick, 2, tuple(x), applied, p_com, 0.0)
        memory = state.memory or controller.start(applied)
        reference = controller.reference(p_com, 0.0)
        b = controller.bounds(memory, controller.integral.step(memory.u_int, reference, x))
        f = qp.gradient(x, memory.u_mpc, reference)
        t0 = clock_ns()
        solution = qp.solve(f, b)
        t1 = clock_ns()
        qp.unconstrained(qp.gradient(x, memory.u_mpc, reference))
        t2 = clock_ns()
        state, command = task.decide(state, sample)
        t3 = clock_ns()
        if j >= warmup_steps:
            solve_ns.append(t1 - t0)
            closed_ns.append(t2 - t1)
            step_ns.append(t3 - t2)
            first_move = np.abs(np.subtract(command.command, applied))
            at_rate_bound += bool(np.any(first_move >= controller.step_max * (1 - 1e-6)))
            if solution.ok:
                any_bound_active += bool(np.any(b - qp.A @ solution.du <= ACTIVE_TOLERANCE))
        x = aircraft.A @ x + aircraft.B @ np.array(applied)
        applied = command.command
        tick += task.period_ticks
    step, solve, closed = call_stats_us(step_ns), call_stats_us(solve_ns), call_stats_us(closed_ns)
    return {
        "build_us": call_stats_us(build_ns[1:]),
        "step_us": step,
        "solve_us": solve,
        "closed_form_us": closed,
        "ratio_solve_to_closed_form": solve["median"] / closed["median"],
        "ratio_step_to_closed_form": step["median"] / closed["median"],
        "steps": n_steps,
        "steps_at_rate_bound": at_rate_bound,
        "steps_with_bound_active": any_bound_active,
        "variables": qp.n_moves,
        "inequalities": qp.A.shape[0],
        "fallbacks": state.fallbacks,
        "memory_bytes": memory_bytes(controller),
    }


def _cell_summary(P: int, M: int, repeats: list[dict]) -> dict:
    first = repeats[0]
    summary = {"P": P, "M": M, "variables": first["variables"], "inequalities": first["inequalities"],
               "steps_per_repeat": first["steps"], "memory_bytes": first["memory_bytes"],
               "steps_at_rate_bound_pct": 100.0 * first["steps_at_rate_bound"] / first["steps"],
               "steps_with_bound_active_pct": 100.0 * first["steps_with_bound_active"] / first["steps"],
               "fallbacks": sum(r["fallbacks"] for r in repeats)}  # fmt: skip
    for key in ("step_us", "solve_us", "closed_form_us", "build_us"):
        summary[key] = {stat: spread_of(repeats, key, stat) for stat in ("median", "p99")}
    for key in ("ratio_solve_to_closed_form", "ratio_step_to_closed_form"):
        summary[key] = spread_of(repeats, key)
    return summary


def growth_exponents(cells: list[dict], key: str = "step_us") -> dict:
    """Exponent of the median `key` against P for each fixed M and against M for each
    fixed P (over the whole series and its three largest sizes), and both at once
    (log t = a + b log P + c log M over every cell)."""
    value = {(c["P"], c["M"]): c[key]["median"]["median"] for c in cells}
    Ps = sorted({p for p, _ in value})
    Ms = sorted({m for _, m in value})
    vs_P = {M: series_fits(*zip(*[(P, value[P, M]) for P in Ps if (P, M) in value])) for M in Ms}
    vs_M = {P: series_fits(*zip(*[(M, value[P, M]) for M in Ms if (P, M) in value])) for P in Ps}
    keys = sorted(value)
    design = np.column_stack([np.ones(len(keys)), np.log([k[0] for k in keys]), np.log([k[1] for k in keys])])
    coef, *_ = np.linalg.lstsq(design, np.log([value[k] for k in keys]), rcond=None)
    return {
        "vs_P": {str(M): fits for M, fits in vs_P.items() if fits["full"] is not None},
        "vs_M": {str(P): fits for P, fits in vs_M.items() if fits["full"] is not None},
        "joint": {"exponent_P": float(coef[1]), "exponent_M": float(coef[2]),
                  "P_range": [min(Ps), max(Ps)], "M_range": [min(Ms), max(Ms)], "cells": len(keys)},
    }  # fmt: skip


def run(repeats: int, n_steps: int, warmup_steps: int, cells=None, progress=None) -> dict:
    """The grid: every cell `repeats` times, repeats interleaved across cells so that a
    noisy spell of the machine spreads over the grid instead of landing on one cell."""
    cells = cells or grid_cells()
    default = load_scenario()
    name = default.controller
    # The grid times Clarabel's step and solve (the reference; its solve beside the closed
    # form), whatever the default solver; the default, DAQP, flies the Table 5.7 cell below.
    scenario = default.with_config(name, replace(default.config_of(name), solver="clarabel"))
    results: dict[tuple[int, int], list[dict]] = {cell: [] for cell in cells}
    for r in range(repeats):
        for i, (P, M) in enumerate(cells):
            if progress:
                progress(f"mpc repeat {r + 1}/{repeats}: P={P} M={M} ({i + 1}/{len(cells)})")
            results[P, M].append(fly(P, M, n_steps, warmup_steps, scenario))
    summaries = [_cell_summary(P, M, reps) for (P, M), reps in results.items()]
    out = {
        "problem": "true discrete model (eq 5.3), Table 5.7 weights and limits, +-30 deg/s roll steps",
        "prediction_horizons": sorted({c[0] for c in cells}),
        "control_horizons": sorted({c[1] for c in cells}),
        "cells": summaries,
        "exponents": {key: growth_exponents(summaries, key)
                      for key in ("step_us", "solve_us", "closed_form_us", "build_us")},  # fmt: skip
        "memory_exponents": _memory_exponents(summaries),
        "ratio_solve_to_closed_form_over_grid": ratio_summary(summaries),
    }
    table = next((c for c in summaries if (c["P"], c["M"]) == TABLE_5_7), None)
    if table is not None:
        out["table_5_7"] = table
    # The same cell with the default solver, DAQP ([mpc] solver), for the headline.
    daqp = scenario.with_config(name, replace(scenario.config_of(name), solver="daqp"))
    if progress:
        progress(f"mpc: P={TABLE_5_7[0]} M={TABLE_5_7[1]} with solver = daqp")
    out["table_5_7_daqp"] = _cell_summary(*TABLE_5_7, [fly(*TABLE_5_7, n_steps, warmup_steps, daqp)
                                                       for _ in range(repeats)])  # fmt: skip
    return out


def _memory_exponents(cells: list[dict]) -> dict:
    wrapped = [{**c, "memory": {"median": {"median": c["memory_bytes"]["total"]}}} for c in cells]
    return growth_exponents(wrapped, "memory")


def ratio_summary(cells: list[dict]) -> dict:
    """The QP / closed-form ratio over the whole grid: median, min and max of the cells'."""
    return spread([c["ratio_solve_to_closed_form"]["median"] for c in cells])
