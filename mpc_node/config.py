"""The MPC's [mpc] table (Table 5.7 units: deg, deg/s), validated with one-line errors."""

from __future__ import annotations

import math
from dataclasses import dataclass

# Who solves the QP: "clarabel" (interior point) or "daqp" (dual active set, warm-started,
# Clarabel solving any QP DAQP has no optimum for); mpc_node/qp.py, docs/mpc.md "QP solver".
from mpc_node.qp import SOLVERS

# What the MPC feeds its prediction with (mpc_node/estimator.py):
#   "none"    the measured states, as the thesis does;
#   "kalman"  a steady-state Kalman filter on the discovered model, process noise from the
#             identification residuals, sensor noise from the scenario's [noise] sigmas.
STATE_ESTIMATORS = ("none", "kalman")

# The condensed QP has 2M variables and 8M inequalities; a step at M = 20 takes ~0.7 ms here
# (p99 1 ms, BENCHMARKS.md) and grows about as M^1.5, so beyond M = 50 no step fits the
# MPC's 10 ms period. P costs memory (8 P M floats in Su) and the build for a new model, not
# the step: P = 1000 (100 s ahead at 0.1 s) holds Su in 0.8 MB at M = 50.
MAX_CONTROL_HORIZON = 50
MAX_PREDICTION_HORIZON = 1000


@dataclass(frozen=True)
class MpcConfig:
    ts_s: float
    prediction_horizon: int
    control_horizon: int
    output_weights: tuple[float, ...]
    rate_weights: tuple[float, ...]
    input_limits_deg: tuple[float, ...]
    rate_limits_dps: tuple[float, ...]
    integral_gain_p: float
    integral_gain_beta: float
    state_estimator: str = "none"  # or "kalman": the MPC filters its measurements with the model
    solver: str = "daqp"  # or "clarabel"


def parse_mpc(mp) -> MpcConfig:
    """The [mpc] table through a TableReader (rt_target.core.config_reader)."""
    mpc = MpcConfig(
        mp.number("ts_s", positive=True),
        int(mp.number("prediction_horizon", integer=True, positive=True, max_value=MAX_PREDICTION_HORIZON,
                      why="100 s ahead at 0.1 s; the prediction matrices grow with it")),
        int(mp.number("control_horizon", integer=True, positive=True, max_value=MAX_CONTROL_HORIZON,
                      why="the QP grows with 2M variables; beyond it no step fits the MPC's period")),
        mp.vector("output_weights", 4, non_negative=True),
        mp.vector("rate_weights", 2, positive=True),
        mp.vector("input_limits_deg", 2, positive=True),
        mp.vector("rate_limits_dps", 2, positive=True),
        mp.number("integral_gain_p", min_value=0.0),
        mp.number("integral_gain_beta", min_value=0.0),
        mp.choice("state_estimator", STATE_ESTIMATORS),
        mp.choice("solver", SOLVERS),
    )  # fmt: skip
    mp.done()
    if mpc.prediction_horizon < mpc.control_horizon:
        mp.fail("prediction_horizon", mpc.prediction_horizon,
                f"must be >= control_horizon ({mpc.control_horizon}): moves are held after M, inside P")  # fmt: skip
    if not any(w > 0 for w in mpc.output_weights):
        mp.fail("output_weights", list(mpc.output_weights), "at least one weight must be > 0")
    return mpc


def check_against(mp_where: str, source: str, mpc: MpcConfig, model_period_s: float | None,
                  stops_deg: dict | None) -> list[str]:  # fmt: skip
    """The [mpc] values that must agree with the rest of the graph: its model's sample time
    and the plant's actuator stops. Problems as one-line messages."""
    problems = []
    if model_period_s is not None and not math.isclose(mpc.ts_s, model_period_s, rel_tol=1e-9):
        problems.append(f"{source}: {mp_where}.ts_s = {mpc.ts_s!r}: must equal the sample period of its model's "
                        f"source, {model_period_s} s: the MPC predicts with the discovered model's own timebase")  # fmt: skip
    for i, (surface, stop) in enumerate((stops_deg or {}).items()):
        if mpc.input_limits_deg[i] > stop + 1e-9:
            problems.append(f"{source}: {mp_where}.input_limits_deg = {list(mpc.input_limits_deg)!r}: the {surface} "
                            f"limit must be <= the actuator's position limit {stop:g} deg: the plant refuses a "
                            "command beyond it")  # fmt: skip
    return problems
