"""Adaptive DMDc (the thesis's future work): after the discovery the model keeps being
re-estimated from every new snapshot, exponentially weighted, and republished.

It is recursive least squares with a forgetting factor f, kept in information form:

    S_k = f S_k-1 + omega_k z_k^T,   T_k = f T_k-1 + x_k+1 z_k^T,   G_k = T_k S_k^-1

With z = omega this is exactly the estimate of the textbook RLS recursion (which keeps
P = S^-1 instead; tests/test_dmdc_adaptive.py checks they agree); with the instruments of
`instrumental.py` it is recursive instrumental variables, so the noise-robust regression
carries over unchanged. A rank-one update per snapshot (~10 us for 12 regressors); the
solve only when a model is published. The sums start as the batch's over the training
pairs, unweighted, so the first estimate is the model published at the discovery tick.
An old pair's weight falls by f per new one: memory 1 / (1 - f) pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmdc_node.dmdc import RELATIVE_RANK_TOLERANCE, DmdcDataError
from rt_target.core.linear_model import discrete_model_problem


@dataclass(frozen=True)
class RecursiveEstimate:
    S: np.ndarray  # (q, q) weighted sum of omega z^T
    T: np.ndarray  # (n, q) weighted sum of x_next z^T
    weight: float  # sum of the pair weights: the effective number of pairs
    pairs: int  # pairs added in all


def start(omega: np.ndarray, z: np.ndarray, x_next: np.ndarray) -> RecursiveEstimate:
    """The sums over a batch of pairs (one column each), unweighted."""
    omega, z, x_next = (np.asarray(a, dtype=float) for a in (omega, z, x_next))
    if not (omega.shape == z.shape and x_next.shape[1] == omega.shape[1]):
        raise ValueError(f"omega {omega.shape}, z {z.shape}, x_next {x_next.shape}: need one column per pair")
    return RecursiveEstimate(omega @ z.T, x_next @ z.T, float(omega.shape[1]), int(omega.shape[1]))


def add(est: RecursiveEstimate, omega_k, z_k, x_next_k, forgetting: float) -> RecursiveEstimate:
    """One new pair; every older pair's weight is multiplied by `forgetting`."""
    if not 0 < forgetting <= 1:
        raise ValueError(f"forgetting = {forgetting}: must be in (0, 1]")
    omega_k, z_k, x_next_k = (np.asarray(a, dtype=float) for a in (omega_k, z_k, x_next_k))
    return RecursiveEstimate(
        forgetting * est.S + np.outer(omega_k, z_k),
        forgetting * est.T + np.outer(x_next_k, z_k),
        forgetting * est.weight + 1.0,
        est.pairs + 1,
    )


def solve(est: RecursiveEstimate) -> np.ndarray:
    """G = T S^-1, with the regressors scaled to unit weighted RMS for the solve."""
    scale = np.sqrt(np.abs(np.diag(est.S)) / est.weight)
    if np.any(scale == 0):
        raise DmdcDataError(f"regressor {int(np.argmin(scale))} has not moved in the weighted data")
    S = est.S / np.outer(scale, scale)
    s = np.linalg.svd(S, compute_uv=False)
    if s[-1] <= RELATIVE_RANK_TOLERANCE * s[0]:
        raise DmdcDataError(f"the weighted data no longer determine G (condition {s[0] / s[-1]:.1e})")
    return np.linalg.solve(S.T, (est.T / scale[None, :]).T).T / scale[None, :]


def effective_memory(forgetting: float) -> int:
    """How many recent pairs carry the estimate: 1 / (1 - f), as a whole number."""
    return 10**9 if forgetting >= 1 else max(1, round(1.0 / (1.0 - forgetting)))


def model_problem(model) -> str | None:
    """Why a re-estimated model must not be published, or None (the MPC's own rule,
    rt_target.core.linear_model.discrete_model_problem, which the discovery obeys too)."""
    return discrete_model_problem(model, model.A.shape[0], model.B.shape[1], model.dt_s)
