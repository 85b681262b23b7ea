"""One MPC-with-integral step for one model: QP move, integral, limits, fallback.

Everything derived from a model (prediction matrices, H, the solvers, the signed integral
gains, the bound vector's constant part) is built once, in `ModelController(...)`, when
the model arrives; `step` then costs one gradient, one bound vector and one solve. The
step's arithmetic on its two-element vectors (integral, bounds, limiter) runs on Python
floats: the same IEEE operations as numpy's elementwise ones in the same order, so the
same commands bit for bit, at a fraction of numpy's per-call cost (docs/mpc.md, "Cost per
step"). The matrix products stay numpy's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mpc_node.integral import BETA, P_RATE, IntegralAction
from mpc_node.limiter import limit_command, limit_values
from mpc_node.prediction import prediction_matrices
from mpc_node.qp import MpcQp
from mpc_node.schedule import move_limits
from rt_target.core.linear_model import LinearModel
from rt_target.core.phases import UNTIMED


@dataclass(frozen=True)
class ControlMemory:
    """What the controller carries from one step to the next (rad)."""

    u_mpc: np.ndarray  # the MPC's own part of the last command: the u_{k-1} of its prediction
    u_int: np.ndarray  # the integral's part
    u_cmd: np.ndarray  # the last command sent (u_mpc + u_int, limited)
    # DAQP's working set at the last step's optimum, where its next solve starts (None:
    # empty; Clarabel has no warm start). Carried here so that a step stays state in, state out.
    active_set: np.ndarray | None = None

    @classmethod
    def starting_from(cls, applied_command, amplitude_limit) -> "ControlMemory":
        """At the first active step: the command in effect, as the plant applies it
        (saturated), becomes the MPC's u_{k-1}; the integral starts at 0."""
        u = np.clip(np.asarray(applied_command, dtype=float), -amplitude_limit, amplitude_limit)
        return cls(u.copy(), np.zeros_like(u), u.copy())

    def following(self, applied_command, amplitude_limit) -> "ControlMemory":
        """This memory re-based on the command the plant actually flew, when it is not the
        last one sent (a command missed its tick, was rejected, or the plant reverted):
        the plan starts from what is in effect, the integral keeps its value (no bump)."""
        if applied_command[0] == self.u_cmd[0] and applied_command[1] == self.u_cmd[1]:
            return self
        u = np.clip(np.asarray(applied_command, dtype=float), -amplitude_limit, amplitude_limit)
        return ControlMemory(u - self.u_int, self.u_int.copy(), u, self.active_set)


class StepOutcome(NamedTuple):
    command: np.ndarray  # (nu,) rad
    fallback: bool
    status: str  # the solver's status name, or NonFiniteInput / SolverError: ...
    limiter_acted: bool
    du: np.ndarray  # the QP's moves (NaN on fallback)
    daqp_failure: str | None = None  # why DAQP's answer was not used, when Clarabel solved in its place


class ModelController:
    def __init__(self, model: LinearModel, config, task_period_s: float, C=None):
        """`config`: an MpcConfig (Table 5.7 units: deg, deg/s); `task_period_s`: the re-plan period."""
        if not model.is_discrete:
            raise ValueError(f"model dt_s = {model.dt_s}: the MPC needs a discrete model (dt_s > 0)")
        if abs(model.dt_s - config.ts_s) > 1e-9 * config.ts_s:
            raise ValueError(
                f"model dt_s = {model.dt_s}: must equal the MPC sample time ts_s = {config.ts_s} s"
            )
        if not (np.all(np.isfinite(model.A)) and np.all(np.isfinite(model.B))):
            raise ValueError("the model has non-finite entries in A or B; it cannot predict")
        n_inputs = len(config.input_limits_deg)
        if model.n_inputs != n_inputs:
            raise ValueError(f"model has {model.n_inputs} inputs: the MPC is configured for {n_inputs} (da, dr)")
        self.model = model
        self.prediction = prediction_matrices(
            model.A, model.B, C, config.prediction_horizon, config.control_horizon
        )
        if self.prediction.n_outputs != len(config.output_weights):
            raise ValueError(
                f"the model has {self.prediction.n_outputs} outputs: output_weights has "
                f"{len(config.output_weights)} (beta, p, r, phi)"
            )
        self.qp = MpcQp(self.prediction, config.output_weights, config.rate_weights, config.solver)
        self.u_max = np.radians(config.input_limits_deg)
        rate_max = np.radians(config.rate_limits_dps)
        self.move_max = move_limits(rate_max, task_period_s, config.ts_s, config.control_horizon)
        self.step_max = self.move_max[0]  # what the command may change per task period
        self.integral = IntegralAction.from_model(
            model.B, config.integral_gain_p, config.integral_gain_beta, task_period_s, self.u_max
        )
        self.n_inputs = n_inputs
        # What `bounds` needs, as floats, and b's rows that do not change with the step: the
        # rate bounds of moves 1..M-1 (b's rows of -du <= -lo hold -(-move_max) = move_max).
        self._u_max = self.u_max.tolist()
        self._step_max = self.step_max.tolist()
        n = self.qp.n_moves
        self._b_rates = np.concatenate([self.move_max.ravel(), self.move_max.ravel()])
        self._b_size = 4 * n

    def start(self, applied_command) -> ControlMemory:
        return ControlMemory.starting_from(applied_command, self.u_max)

    def follow(self, memory: ControlMemory, applied_command) -> ControlMemory:
        return memory.following(applied_command, self.u_max)

    def reference(self, p_com: float, beta_com: float) -> np.ndarray:
        """The output reference: beta_com and p_com; r and phi (unweighted by default) 0."""
        r = np.zeros(self.prediction.n_outputs)
        r[BETA], r[P_RATE] = beta_com, p_com
        return r

    def bounds(self, memory: ControlMemory, u_int_new) -> np.ndarray:
        """b of the QP for the MPC part u_mpc, so that u_mpc + u_int stays within limits.

        The integral is held over the plan, so the amplitude window of every planned
        u_mpc is shifted by -u_int_new; the first move's rate window is shifted by the
        integral's own change this period, so the combined command moves at most
        step_max. Both windows contain the previous command's decomposition, hence the QP is
        feasible whenever the previous command lies inside the amplitude limits.

        Per input i, in `MpcQp.constraint_vector`'s rows and with its operations:
        du_hi[0] = move_max[0] - d_int, du_lo[0] = -move_max[0] - d_int (d_int the
        integral's change), every planned input within [-u_max - u_int_new, u_max - u_int_new].
        """
        n, nu = self.qp.n_moves, self.n_inputs
        b = np.empty(self._b_size)
        b[: 2 * n] = self._b_rates
        first = self.move_max[0]
        for i in range(nu):
            u_int, u_prev, u_max = float(u_int_new[i]), float(memory.u_mpc[i]), self._u_max[i]
            d_int = u_int - float(memory.u_int[i])
            m0 = float(first[i])
            b[i] = m0 - d_int  # du <= du_hi
            b[n + i] = -((-m0) - d_int)  # -du <= -du_lo
            b[2 * n + i : 3 * n : nu] = (u_max - u_int) - u_prev  # T du <= u_hi - u_prev
            b[3 * n + i : 4 * n : nu] = -(((-u_max) - u_int) - u_prev)  # -T du <= -(u_lo - u_prev)
        return b

    def step(self, memory: ControlMemory, x, reference, timer=UNTIMED) -> tuple[ControlMemory, StepOutcome]:
        """x: the measured state [beta, p, r, phi] at the release (rad); reference (ny,);
        `timer`: the task's phase timer, around the QP solve (rt_target.core.phases)."""
        if not (all(map(math.isfinite, x)) and all(map(math.isfinite, reference))):
            return self._hold(memory, "NonFiniteInput")  # never let a NaN into the integral
        x = np.asarray(x, dtype=float)
        reference = np.asarray(reference, dtype=float)
        u_int_new = self.integral.step_values(memory.u_int, reference, x)
        f = self.qp.gradient(x, memory.u_mpc, reference)
        b = self.bounds(memory, u_int_new)
        with timer("solve"):
            solution = self.qp.solve(f, b, memory.active_set)
        if solution.ok:
            du = solution.du
            wanted = [(float(memory.u_mpc[i]) + float(du[i])) + u_int_new[i] for i in range(self.n_inputs)]
            limited, acted = limit_values(wanted, memory.u_cmd.tolist(), self._u_max, self._step_max)
            command = np.array(limited)
            u_int = np.array(u_int_new)
            nxt = ControlMemory(command - u_int, u_int, command, solution.active_set)
            return nxt, StepOutcome(command, False, solution.status, acted, du, solution.daqp_failure)
        return self._hold(memory, solution.status, solution.daqp_failure)

    def _hold(self, memory: ControlMemory, status: str, daqp_failure: str | None = None):
        """The safe fallback: hold the last command (within limits), freeze the integral."""
        command, acted = limit_command(memory.u_cmd, memory.u_cmd, self.u_max, self.step_max)
        nxt = ControlMemory(command - memory.u_int, memory.u_int, command)
        return nxt, StepOutcome(command, True, status, acted, np.full(self.qp.n_moves, np.nan), daqp_failure)
