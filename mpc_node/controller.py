"""One MPC-with-integral step for one model: QP move, integral, limits, fallback.

Everything derived from a model (prediction matrices, H, the Clarabel solver, the
signed integral gains) is built once, in `ModelController(...)`, when the model
arrives; `step` then costs one gradient, one bound vector and one solve.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mpc_node.integral import BETA, P_RATE, IntegralAction
from mpc_node.limiter import limit_command
from mpc_node.prediction import prediction_matrices
from mpc_node.qp import MpcQp
from mpc_node.schedule import move_limits
from rt_target.core.linear_model import LinearModel


@dataclass(frozen=True)
class ControlMemory:
    """What the controller carries from one step to the next (rad)."""

    u_mpc: np.ndarray  # the MPC's own part of the last command: the u_{k-1} of its prediction
    u_int: np.ndarray  # the integral's part
    u_cmd: np.ndarray  # the last command sent (u_mpc + u_int, limited)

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
        return ControlMemory(u - self.u_int, self.u_int.copy(), u)


class StepOutcome(NamedTuple):
    command: np.ndarray  # (nu,) rad
    fallback: bool
    status: str  # Clarabel's status name, or NonFiniteInput / SolverError: ...
    limiter_acted: bool
    du: np.ndarray  # the QP's moves (NaN on fallback)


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
        self.qp = MpcQp(self.prediction, config.output_weights, config.rate_weights)
        self.u_max = np.radians(config.input_limits_deg)
        rate_max = np.radians(config.rate_limits_dps)
        self.move_max = move_limits(rate_max, task_period_s, config.ts_s, config.control_horizon)
        self.step_max = self.move_max[0]  # what the command may change per task period
        self.integral = IntegralAction.from_model(
            model.B, config.integral_gain_p, config.integral_gain_beta, task_period_s, self.u_max
        )
        self.n_inputs = n_inputs

    def start(self, applied_command) -> ControlMemory:
        return ControlMemory.starting_from(applied_command, self.u_max)

    def follow(self, memory: ControlMemory, applied_command) -> ControlMemory:
        return memory.following(applied_command, self.u_max)

    def reference(self, p_com: float, beta_com: float) -> np.ndarray:
        """The output reference: beta_com and p_com; r and phi (unweighted by default) 0."""
        r = np.zeros(self.prediction.n_outputs)
        r[BETA], r[P_RATE] = beta_com, p_com
        return r

    def bounds(self, memory: ControlMemory, u_int_new: np.ndarray) -> np.ndarray:
        """b of the QP for the MPC part u_mpc, so that u_mpc + u_int stays within limits.

        The integral is held over the plan, so the amplitude window of every planned
        u_mpc is shifted by -u_int_new; the first move's rate window is shifted by the
        integral's own change this period, so the combined command moves at most
        step_max. Both windows contain the previous command's decomposition, hence the QP is
        feasible whenever the previous command lies inside the amplitude limits.
        """
        du_hi = self.move_max.copy()
        du_lo = -self.move_max.copy()
        d_int = u_int_new - memory.u_int
        du_hi[0] -= d_int
        du_lo[0] -= d_int
        return self.qp.constraint_vector(memory.u_mpc, du_lo, du_hi, -self.u_max - u_int_new, self.u_max - u_int_new)

    def step(self, memory: ControlMemory, x, reference) -> tuple[ControlMemory, StepOutcome]:
        """x: the measured state [beta, p, r, phi] at the release (rad); reference (ny,)."""
        x = np.asarray(x, dtype=float)
        reference = np.asarray(reference, dtype=float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(reference))):
            return self._hold(memory, "NonFiniteInput")  # never let a NaN into the integral
        u_int_new = self.integral.step(memory.u_int, reference, x)
        f = self.qp.gradient(x, memory.u_mpc, reference)
        solution = self.qp.solve(f, self.bounds(memory, u_int_new))
        if solution.ok:
            wanted = memory.u_mpc + solution.du[: self.n_inputs] + u_int_new
            command, acted = limit_command(wanted, memory.u_cmd, self.u_max, self.step_max)
            nxt = ControlMemory(command - u_int_new, u_int_new, command)
            return nxt, StepOutcome(command, False, solution.status, acted, solution.du)
        return self._hold(memory, solution.status)

    def _hold(self, memory: ControlMemory, status: str) -> tuple[ControlMemory, StepOutcome]:
        """The safe fallback: hold the last command (within limits), freeze the integral."""
        command, acted = limit_command(memory.u_cmd, memory.u_cmd, self.u_max, self.step_max)
        nxt = ControlMemory(command - memory.u_int, memory.u_int, command)
        return nxt, StepOutcome(command, True, status, acted, np.full(self.qp.n_moves, np.nan))
