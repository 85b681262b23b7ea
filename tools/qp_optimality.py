"""How far a solver's answer to the MPC's QP is from the optimum: KKT residuals, the exact
optimum of a working set, and OSQP at tight tolerance (tools/solver_agreement.py, docs/mpc.md).

The QP (mpc_node/qp.py): minimise 1/2 du' H du + f' du subject to A du <= b, n moves and
m rows (A = [I; -I; T; -T], n = 20 and m = 80 at Table 5.7). An answer is the moves du and
the duals z >= 0, one per row of A (`QpSolution.z`: Clarabel's z as it gives them; DAQP's
multipliers lam of its two-sided rows split by sign, lam > 0 onto the upper row and lam < 0
onto the lower one, so a multiplier of the wrong sign lands on a row whose slack is the
bound's whole width and shows in the complementarity).

The KKT residuals, each 0 at the optimum:
    stationarity      r_s = || H du + f + A' z ||_inf
    primal feas.      r_p = max(0, max_i (A du - b)_i)
    dual feas.        r_d = max(0, max_i (-z_i))
    complementarity   r_c = max_i | z_i (b - A du)_i |

What float64 leaves of zero (the floor below which two answers cannot be ordered): a
backward-stable solve of the KKT system, of N = n + m unknowns, leaves residuals up to
about N eps times the magnitude of the terms summed (Higham, Accuracy and Stability of
Numerical Algorithms, sec. 3.5), so
    floor_s = N eps || |H||du| + |f| + |A|'|z| ||_inf
    floor_p = N eps || |A||du| + |b| ||_inf
    floor_c = floor_p ||z||_inf
    floor_d = 0                      (a sign is exact)

The optimum of a working set W (rows held as equalities): K_W (du, z_W) = (-f, b_W) with
K_W = [H A_W'; A_W 0], solved by numpy in float64. Its own rounding bound is
    e_W = ||K_W^-1||_2  N eps  || |K_W| |(du, z_W)| + |(f, b_W)| ||_2
(forward error = condition times backward error). It is the QP's optimum (H is positive
definite, so the optimum is unique) when z_W >= -e_W and every row holds,
A du - b <= ||A||_inf e_W + floor_p: then all four KKT conditions hold to rounding.

OSQP at eps_abs = eps_rel = 1e-10 with polishing is the third solver. Where it reports
`solved` with a successful polish, its accuracy is ||K_W'^-1||_2 times its residual in the
KKT system of its own active set W' (rows with y > 0), at least the rounding bound of that
system; elsewhere it is no reference (counted by the caller).
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

import numpy as np

EPS = float(np.finfo(float).eps)
RESIDUALS = ("stationarity", "primal", "dual", "complementarity")
OSQP_TOLERANCE = 1e-10


def kkt_residuals(H, f, A, b, du, z) -> dict:
    """The four KKT residuals of (du, z) (module docstring)."""
    slack = b - A @ du
    return {
        "stationarity": float(np.max(np.abs(H @ du + f + A.T @ z))),
        "primal": float(max(0.0, -np.min(slack))),
        "dual": float(max(0.0, -np.min(z))),
        "complementarity": float(np.max(np.abs(z * slack))),
    }


def kkt_floors(H, f, A, b, du, z) -> dict:
    """What float64 leaves of each residual at (du, z) (module docstring)."""
    unknowns = H.shape[0] + A.shape[0]
    absA = np.abs(A)
    primal = unknowns * EPS * float(np.max(absA @ np.abs(du) + np.abs(b)))
    return {
        "stationarity": unknowns * EPS * float(np.max(np.abs(H) @ np.abs(du) + np.abs(f) + absA.T @ np.abs(z))),
        "primal": primal,
        "dual": 0.0,
        "complementarity": primal * float(np.max(np.abs(z))),
    }


def at_least_as_close(ours: float, theirs: float, floor: float) -> bool:
    """Ours is no farther from zero than theirs, or within the floor where none can be told apart."""
    return ours <= max(theirs, floor)


def daqp_working_rows(active_set: np.ndarray) -> np.ndarray:
    """The rows of A in DAQP's working set, from its sense flags (mpc_node/qp.py): for constraint
    i of its 2n (n simple bounds on du, then n two-sided rows of T), the upper row when it is
    active at its upper bound, the lower row when at its lower."""
    n = len(active_set) // 2
    upper = np.flatnonzero(active_set == 1)  # DAQP's ACTIVE
    lower = np.flatnonzero(active_set == 3)  # ACTIVE | LOWER
    # A's rows: du <= hi (0..n), -du <= -lo (n..2n), T du <= .. (2n..3n), -T du <= .. (3n..4n)
    rows_upper = np.where(upper < n, upper, upper + n)
    rows_lower = np.where(lower < n, lower + n, lower + 2 * n)
    return np.sort(np.concatenate([rows_upper, rows_lower]))


def _kkt_system(H, f, A, b, rows):
    n = H.shape[0]
    A_W = A[rows]
    K = np.block([[H, A_W.T], [A_W, np.zeros((len(rows), len(rows)))]])
    return K, np.concatenate([-f, b[rows]])


def _inverse_norm(K) -> float:
    return 1.0 / float(np.linalg.svd(K, compute_uv=False)[-1])


def _rounding_bound(K, x, rhs, unknowns: int) -> float:
    return _inverse_norm(K) * unknowns * EPS * float(np.linalg.norm(np.abs(K) @ np.abs(x) + np.abs(rhs)))


@dataclass(frozen=True)
class ExactOptimum:
    du: np.ndarray
    z: np.ndarray  # (m,), zero off the working set
    rounding_bound: float  # e_W: how far float64 may have left (du, z_W) from the working set's exact solution
    certified: bool  # the working set's solution meets every KKT condition: it is the optimum
    why: str | None = None  # why not, when not


def exact_optimum(H, f, A, b, rows) -> ExactOptimum:
    """The working set's equality-constrained KKT system solved in float64, and whether its
    solution is the QP's optimum (multipliers >= 0, every row held, each to e_W)."""
    n, m = H.shape[0], A.shape[0]
    rows = np.asarray(rows, dtype=int)
    K, rhs = _kkt_system(H, f, A, b, rows)
    x = np.linalg.solve(K, rhs)
    du = x[:n]
    z = np.zeros(m)
    z[rows] = x[n:]
    bound = _rounding_bound(K, x, rhs, n + m)
    why = None
    if len(rows) and np.min(x[n:]) < -bound:
        why = f"a multiplier {np.min(x[n:]):.3g} < 0 (row {rows[np.argmin(x[n:])]})"
    else:
        excess = A @ du - b
        allowed = float(np.max(np.abs(A).sum(axis=1))) * bound + kkt_floors(H, f, A, b, du, z)["primal"]
        if np.max(excess) > allowed:
            why = f"row {int(np.argmax(excess))} violated by {np.max(excess):.3g}"
    return ExactOptimum(du, z, bound, why is None, why)


class OsqpReference:
    """OSQP on one QP's H and A at eps_abs = eps_rel = 1e-10 with polishing (the `bench` extra)."""

    def __init__(self, H, A):
        import osqp
        from scipy import sparse

        self.H, self.A = H, A
        self._solver = osqp.OSQP()
        rows = A.shape[0]
        self._solver.setup(P=sparse.csc_matrix(np.triu(H)), q=np.zeros(H.shape[0]), A=sparse.csc_matrix(A),
                           l=np.full(rows, -np.inf), u=np.ones(rows), eps_abs=OSQP_TOLERANCE,
                           eps_rel=OSQP_TOLERANCE, polishing=True, max_iter=200_000, verbose=False)  # fmt: skip

    def solve(self, f, b):
        """(du, y, accuracy) where OSQP is solved and polished, else (None, None, status)."""
        self._solver.update(q=f, u=b)
        with _c_stdout_silenced():  # OSQP's C code says "Polishing not needed" on stdout whatever `verbose` is
            result = self._solver.solve(raise_error=False)
        if result.info.status != "solved" or result.info.status_polish != 1:
            return None, None, f"{result.info.status}, polish {result.info.status_polish}"
        du, y = np.asarray(result.x, float), np.asarray(result.y, float)
        n, m = self.H.shape[0], self.A.shape[0]
        rows = np.flatnonzero(y > 0)
        K, rhs = _kkt_system(self.H, f, self.A, b, rows)
        x = np.concatenate([du, y[rows]])
        residual = float(np.linalg.norm(K @ x - rhs))
        rounding = _rounding_bound(K, x, rhs, n + m)
        return du, y, max(_inverse_norm(K) * residual, rounding)


@contextlib.contextmanager
def _c_stdout_silenced():
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
