"""The MPC's quadratic program on the input moves du, solved with Clarabel.

    min  1/2 du' H du + f' du      H = Su' Q Su + R,  f = Su' Q (Sx x_k + Su1 u_{k-1} - r)
    s.t. du_lo <= du <= du_hi                      (rate bounds, per move)
         u_lo <= u_{k-1} + T du <= u_hi            (amplitude bounds on every planned input)

with T the cumulative-sum matrix (u_{k+j} = u_{k-1} + sum_{i<=j} du_{k+i}). H, the
constraint matrix and the Clarabel solver are built once per model; a step only
overwrites q and b (`solver.update(q=..., b=...)`) and solves. Clarabel has no warm
start, so every solve is a function of (H, A, q, b) alone: reusing the solver keeps
the step deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
from scipy import linalg, sparse

from mpc_node.prediction import Prediction, cumulative_sum_matrix

# Statuses whose x is used. AlmostSolved meets Clarabel's reduced tolerances (1e-5 on
# feasibility): the final limiter still makes the command exact.
USABLE_STATUSES = ("Solved", "AlmostSolved")
MAX_ITERATIONS = 100  # an iteration cap, not a time limit: a clock would break determinism


@dataclass(frozen=True)
class QpSolution:
    du: np.ndarray  # (M nu,) moves, rad (NaN when unusable)
    status: str  # Clarabel's status name, e.g. "Solved", "PrimalInfeasible"
    z: np.ndarray  # (4 M nu,) duals of the inequality rows, in `MpcQp.A` order
    iterations: int

    @property
    def ok(self) -> bool:
        return self.status in USABLE_STATUSES and bool(np.all(np.isfinite(self.du)))


class MpcQp:
    """The condensed MPC QP of one prediction model and one set of weights."""

    def __init__(self, prediction: Prediction, output_weights, rate_weights):
        P, M = prediction.prediction_horizon, prediction.control_horizon
        ny, nu = prediction.n_outputs, prediction.n_inputs
        output_weights = np.asarray(output_weights, dtype=float)
        rate_weights = np.asarray(rate_weights, dtype=float)
        if output_weights.shape != (ny,) or np.any(output_weights < 0):
            raise ValueError(f"output_weights = {output_weights.tolist()}: need {ny} weights >= 0, one per output")
        if rate_weights.shape != (nu,) or np.any(rate_weights <= 0):
            raise ValueError(
                f"rate_weights = {rate_weights.tolist()}: need {nu} weights > 0, one per input "
                "(> 0 keeps H positive definite)"
            )
        self.prediction = prediction
        self.n_moves = M * nu
        q_diag = np.tile(output_weights, P)
        r_diag = np.tile(rate_weights, M)
        SuT_Q = prediction.Su.T * q_diag  # Su' Q without forming the (P ny)^2 diagonal
        self.H = SuT_Q @ prediction.Su + np.diag(r_diag)
        self.H = 0.5 * (self.H + self.H.T)
        # f = Fx x_k + Fu u_{k-1} - Fr r, the reference r (ny,) held over the horizon.
        self.Fx = SuT_Q @ prediction.Sx
        self.Fu = SuT_Q @ prediction.Su1
        self.Fr = SuT_Q @ np.tile(np.eye(ny), (P, 1))
        self._H_factor = linalg.cho_factor(self.H)
        self.T = cumulative_sum_matrix(M, nu)
        eye = np.eye(self.n_moves)
        self.A = np.vstack([eye, -eye, self.T, -self.T])  # rows: du<=hi, -du<=-lo, Tdu<=.., -Tdu<=..
        self._solver = self._build_solver()

    def _build_solver(self):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False  # b is replaced every step; keep every row
        settings.max_iter = MAX_ITERATIONS
        settings.max_threads = 1
        P_upper = sparse.csc_matrix(np.triu(self.H))
        A = sparse.csc_matrix(self.A)
        b = np.ones(self.A.shape[0])  # placeholder, overwritten by every solve
        cones = [clarabel.NonnegativeConeT(self.A.shape[0])]
        return clarabel.DefaultSolver(P_upper, np.zeros(self.n_moves), A, b, cones, settings)

    def gradient(self, x, u_prev, reference) -> np.ndarray:
        """f of the cost for state x_k, last input u_{k-1} and output reference r (ny,)."""
        x, u_prev, reference = (np.asarray(v, dtype=float) for v in (x, u_prev, reference))
        return self.Fx @ x + self.Fu @ u_prev - self.Fr @ reference

    def constraint_vector(self, u_prev, du_lo, du_hi, u_lo, u_hi) -> np.ndarray:
        """b of A du <= b. du_lo/du_hi: (M, nu) per-move rate bounds; u_lo/u_hi: (nu,) or
        (M, nu) bounds on the planned inputs u_{k+j}; u_prev: u_{k-1}."""
        M, nu = self.prediction.control_horizon, self.prediction.n_inputs
        u_prev = np.asarray(u_prev, float)
        upper = (np.broadcast_to(u_hi, (M, nu)) - u_prev).ravel()
        lower = (np.broadcast_to(u_lo, (M, nu)) - u_prev).ravel()
        du_lo = np.broadcast_to(du_lo, (M, nu)).ravel()
        du_hi = np.broadcast_to(du_hi, (M, nu)).ravel()
        return np.concatenate([du_hi, -du_lo, upper, -lower])

    def solve(self, f, b) -> QpSolution:
        """Minimise 1/2 du'H du + f'du subject to A du <= b."""
        try:
            self._solver.update(q=np.asarray(f, float), b=np.asarray(b, float))
            result = self._solver.solve()
        except Exception as exc:  # the Rust core reports bad data as exceptions: never crash a step
            nan = np.full(self.n_moves, np.nan)
            return QpSolution(nan, f"SolverError: {exc}", np.full(self.A.shape[0], np.nan), 0)
        status = str(result.status)
        du = np.asarray(result.x, dtype=float)
        if status not in USABLE_STATUSES:
            du = np.full(self.n_moves, np.nan)
        return QpSolution(du, status, np.asarray(result.z, dtype=float), int(result.iterations))

    def unconstrained(self, f) -> np.ndarray:
        """-H^-1 f (eq 3.22), the optimum when no bound is active."""
        return -linalg.cho_solve(self._H_factor, np.asarray(f, float))
