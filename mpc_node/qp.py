"""The MPC's quadratic program on the input moves du, solved with Clarabel or DAQP.

    min  1/2 du' H du + f' du      H = Su' Q Su + R,  f = Su' Q (Sx x_k + Su1 u_{k-1} - r)
    s.t. du_lo <= du <= du_hi                      (rate bounds, per move)
         u_lo <= u_{k-1} + T du <= u_hi            (amplitude bounds on every planned input)

with T the cumulative-sum matrix (u_{k+j} = u_{k-1} + sum_{i<=j} du_{k+i}). Every bound
is handed over as b of A du <= b (A = [I; -I; T; -T], 4 M nu rows). H, A and the solvers
are built once per model; a step only replaces f and b and solves.

`[mpc] solver` picks who solves (docs/mpc.md has the measurements behind the choice):
- "clarabel", an interior-point solver, on A du <= b. It has no warm start, so every
  solve is a function of (H, A, f, b) alone. It is the reference, and DAQP's fallback.
- "daqp", a dual active-set solver, on the same constraints as M nu simple bounds and M nu
  two-sided rows of T. It starts from the working set the caller passes (the previous
  step's optimal one, which the controller carries in its memory), so a solve is a function
  of (H, A, f, b, working set): the step stays state in, state out. When DAQP returns
  anything but an optimum (its exit flag, which includes hitting its iteration limit), the
  same QP is solved by Clarabel and the solution says why.
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import daqp
import numpy as np
from scipy import linalg, sparse

from mpc_node.prediction import Prediction, cumulative_sum_matrix

SOLVERS = ("clarabel", "daqp")
# Statuses whose x is used. AlmostSolved meets Clarabel's reduced tolerances (1e-5 on
# feasibility): the final limiter still makes the command exact.
USABLE_STATUSES = ("Solved", "AlmostSolved")
MAX_ITERATIONS = 100  # an iteration cap, not a time limit: a clock would break determinism
# DAQP's cap, likewise. Its working set changes by one bound per iteration; no step of the
# study's flights took more than 20 (tools/solver_agreement.py, docs/mpc.md).
DAQP_MAX_ITERATIONS = 200
# DAQP adds a bound to its working set once it is violated by more than this (its default,
# 1e-6, would leave violations the final limiter then corrects and counts: it counts beyond
# 1e-9 rad, mpc_node/limiter.py).
DAQP_PRIMAL_TOLERANCE = 1e-10
DAQP_OPTIMAL = 1  # DAQP's exit flag of an optimum (2 is a soft optimum; this QP has no soft rows)
_ACTIVE, _ACTIVE_LOWER = 1, 3  # DAQP's sense flags of a constraint in the working set, at its upper / lower bound


@dataclass(frozen=True)
class QpSolution:
    du: np.ndarray  # (M nu,) moves, rad (NaN when unusable)
    status: str  # Clarabel's status name, e.g. "Solved", "PrimalInfeasible"; "Solved" for DAQP's optimum
    duals: object  # as the solver gives them: Clarabel's z (4 M nu, in A order), DAQP's lam (2 M nu, two-sided)
    iterations: int
    solver: str = "clarabel"  # who solved it
    active_set: np.ndarray | None = None  # DAQP's working set at its optimum (sense flags): the next warm start
    daqp_failure: str | None = None  # why DAQP's answer was not used, when Clarabel solved in its place

    @property
    def ok(self) -> bool:
        return self.status in USABLE_STATUSES and bool(np.isfinite(self.du).all())

    @property
    def z(self) -> np.ndarray:
        """The duals of the rows of `MpcQp.A` (>= 0), whichever solver solved."""
        if self.solver == "clarabel":
            return np.asarray(self.duals, dtype=float)
        lam, n = self.duals, len(self.du)  # lam > 0 at an upper bound, < 0 at a lower one
        return np.concatenate([np.maximum(lam[:n], 0), np.maximum(-lam[:n], 0),
                               np.maximum(lam[n:], 0), np.maximum(-lam[n:], 0)])  # fmt: skip


class MpcQp:
    """The condensed MPC QP of one prediction model and one set of weights."""

    def __init__(self, prediction: Prediction, output_weights, rate_weights, solver: str = "clarabel"):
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
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r}: must be one of " + ", ".join(f'"{s}"' for s in SOLVERS))
        self.prediction = prediction
        self.solver = solver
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
        self._solver = self._build_solver()  # Clarabel, always: the reference and the fallback
        n = self.n_moves
        # DAQP's two-sided rows from b: upper = b of the rows du <= hi and T du <= ..,
        # lower = -b of the rows -du <= -lo and -T du <= ..
        self._upper_rows = np.concatenate([np.arange(n), np.arange(2 * n, 3 * n)])
        self._lower_rows = np.concatenate([np.arange(n, 2 * n), np.arange(3 * n, 4 * n)])
        self._cold = np.zeros(2 * n, dtype=np.intc)  # an empty working set
        self._daqp, self._daqp_setup_failure = (self._build_daqp() if solver == "daqp" else (None, None))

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

    def _build_daqp(self):
        """(the DAQP workspace, None), or (None, why) when DAQP refuses this QP's H and T:
        every step of this model is then solved by Clarabel."""
        n = self.n_moves
        model = daqp.Model()
        model.settings = {"iter_limit": DAQP_MAX_ITERATIONS, "primal_tol": DAQP_PRIMAL_TOLERANCE}
        ones = np.ones(2 * n)  # placeholders: every solve passes f, the bounds and the working set
        flag, _ = model.setup(np.ascontiguousarray(self.H), np.zeros(n), np.ascontiguousarray(self.T), ones, -ones,
                              self._cold.copy())  # fmt: skip
        if flag < 0:
            return None, f"DAQP setup exit flag {flag}"
        return model, None

    def gradient(self, x, u_prev, reference) -> np.ndarray:
        """f of the cost for state x_k, last input u_{k-1} and output reference r (ny,)."""
        return (self.Fx @ np.asarray(x, dtype=float) + self.Fu @ np.asarray(u_prev, dtype=float)
                - self.Fr @ np.asarray(reference, dtype=float))  # fmt: skip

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

    def solve(self, f, b, warm_start=None) -> QpSolution:
        """Minimise 1/2 du'H du + f'du subject to A du <= b. `warm_start`: DAQP's working set
        to start from (a solution's `active_set`; None: empty), unused by Clarabel."""
        f = np.asarray(f, float)
        b = np.asarray(b, float)
        if self.solver == "clarabel":
            return self.solve_clarabel(f, b)
        solution = self.solve_daqp(f, b, warm_start)
        if solution.daqp_failure is not None:
            return self._with_failure(self.solve_clarabel(f, b), solution.daqp_failure)
        return solution

    def solve_clarabel(self, f, b) -> QpSolution:
        try:
            self._solver.update(q=f, b=b)
            result = self._solver.solve()
        except Exception as exc:  # the Rust core reports bad data as exceptions: never crash a step
            nan = np.full(self.n_moves, np.nan)
            return QpSolution(nan, f"SolverError: {exc}", np.full(self.A.shape[0], np.nan), 0)
        status = str(result.status)
        du = np.asarray(result.x, dtype=float)
        if status not in USABLE_STATUSES:
            du = np.full(self.n_moves, np.nan)
        return QpSolution(du, status, result.z, int(result.iterations))

    def solve_daqp(self, f, b, warm_start=None) -> QpSolution:
        """DAQP alone: a solution with `daqp_failure` set (and NaN moves) when it has no optimum."""
        if self._daqp is None:
            return self._daqp_failed(self._daqp_setup_failure or "DAQP not set up (solver = \"clarabel\")", 0)
        upper = b[self._upper_rows]
        lower = -b[self._lower_rows]
        sense = self._cold if warm_start is None else warm_start
        # Every solve goes through update with an explicit working set: then DAQP's answer
        # depends on these inputs alone, whatever it solved before (tests/test_mpc_solvers.py).
        flag = self._daqp.update(f=f, bupper=upper, blower=lower, sense=sense)
        if flag < 0:  # e.g. -1: a lower bound above its upper bound
            return self._daqp_failed(f"DAQP update exit flag {flag}", 0)
        du, _, exitflag, info = self._daqp.solve()
        if exitflag != DAQP_OPTIMAL:  # -4: the iteration limit; -1 infeasible; -2 cycling
            return self._daqp_failed(f"DAQP exit flag {exitflag}", info["iterations"])
        lam = info["lam"]
        active = np.where(lam > 0, _ACTIVE, np.where(lam < 0, _ACTIVE_LOWER, 0)).astype(np.intc)
        return QpSolution(du, "Solved", lam, int(info["iterations"]), "daqp", active)

    def _daqp_failed(self, why: str, iterations: int) -> QpSolution:
        nan = np.full(self.n_moves, np.nan)
        return QpSolution(nan, why, np.full(2 * self.n_moves, np.nan), iterations, "daqp", None, why)

    @staticmethod
    def _with_failure(solution: QpSolution, why: str) -> QpSolution:
        return QpSolution(solution.du, solution.status, solution.duals, solution.iterations, solution.solver, None, why)

    def unconstrained(self, f) -> np.ndarray:
        """-H^-1 f (eq 3.22), the optimum when no bound is active."""
        return -linalg.cho_solve(self._H_factor, np.asarray(f, float))
