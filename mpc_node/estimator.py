"""A steady-state Kalman filter on the discovered model, in front of the MPC
(`[mpc] state_estimator = "kalman"`; a state estimator is on the thesis's future-work list).

Why: the MPC feeds its prediction with the measured states, so every sensor-noise sample
moves the plan. At high noise even the MPC on the *true* model exceeds the 2 deg sideslip
criterion (|beta| ~2.3 deg, docs/study.md): better identification alone cannot meet it.
Filtering with the model the MPC already trusts removes most of the noise without the lag
of a low-pass, since the prediction follows the commands at once.

Design, once per model (the DMDc publishes what it needs with the model):
- dynamics at the MPC task's period (10 ms, N = 10 per 0.1 s): A_f = A_d^(1/N), the
  principal root from the eigendecomposition, and B_f = (I + A_f + ... + A_f^(N-1))^-1 B_d,
  so that N steps of (A_f, B_f) with the input held are exactly the 0.1 s model. Every
  model the DMDc publishes has a principal real root: it refuses A_d with an eigenvalue on
  the negative real axis. (No matrix logarithm: scipy's takes ~5-25 ms, the root ~0.05 ms;
  the design runs inside a 10 ms MPC step whenever a model arrives);
- process noise Q: the covariance of the model's one-step residuals on its training
  snapshots (`residual_covariance` of the report: model error and the conditioned noise
  alike, so on the side of trusting the measurement), spread evenly over the 0.1 s:
  Q_period = Q_0.1s * period / 0.1 s;
- measurement noise R: the scenario's sensor noise sigmas (beta, p, r; phi is noise-free),
  each at least SIGMA_FLOOR so that R is invertible. With clean data the gain is ~1 and the
  estimate is the measurement;
- the steady-state gain from the discrete algebraic Riccati equation, solved by the
  structured doubling algorithm (quadratic convergence, ~15 iterations of 4x4 algebra,
  ~0.2 ms; scipy's QZ-based solver takes 1-8 ms here).
Per step: x- = A x+ + B u (u: the command in effect over the last period), x+ = x- + K (y - x-).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIGMA_FLOOR = 1e-6  # rad, rad/s: far below any sensor noise of Table 5.3


class EstimatorUnavailable(ValueError):
    """The filter cannot be designed for this model; the message says why."""


@dataclass(frozen=True)
class SteadyStateKalman:
    A: np.ndarray  # (n, n) at the task period
    B: np.ndarray  # (n, m)
    K: np.ndarray  # (n, n) steady-state gain, C = I

    @classmethod
    def design(cls, model, residual_cov, sigmas, period_s: float) -> "SteadyStateKalman":
        """`model`: the discrete DMDc model; `residual_cov`: its (n, n) one-step residual
        covariance; `sigmas`: sensor noise std of (beta, p, r), phi taken noise-free."""
        if residual_cov is None:
            raise EstimatorUnavailable("the model update carries no residual_covariance to take the process noise from")
        A_f, B_f = fast_model(model.A, model.B, round(model.dt_s / period_s))
        n = model.n_states
        Q = np.asarray(residual_cov, dtype=float) * (period_s / model.dt_s)
        Q = 0.5 * (Q + Q.T) + np.eye(n) * SIGMA_FLOOR**2
        std = np.full(n, SIGMA_FLOOR)
        std[: len(sigmas)] = np.maximum(np.asarray(sigmas, dtype=float), SIGMA_FLOOR)
        R = np.diag(std**2)
        P = filter_riccati(A_f, Q, R)
        K = P @ np.linalg.inv(P + R)
        return cls(A_f, B_f, K)

    def update(self, estimate: np.ndarray, command, y) -> np.ndarray:
        """The estimate at this step from the last one, the command held since, and y."""
        predicted = self.A @ estimate + self.B @ np.asarray(command, dtype=float)
        return predicted + self.K @ (np.asarray(y, dtype=float) - predicted)


def fast_model(A: np.ndarray, B: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(A_f, B_f) with A_f^steps = A and sum_i A_f^i B_f = B: the model at 1/steps of its period."""
    if not (isinstance(steps, (int, np.integer)) and steps >= 1):
        raise EstimatorUnavailable(f"{steps} task periods per model sample: must be a whole number >= 1")
    lam, V = np.linalg.eig(A)
    if np.any((np.abs(lam.imag) <= 1e-12) & (lam.real <= 0)):
        raise EstimatorUnavailable("A_d has an eigenvalue on the negative real axis: no real root, no faster model")
    if np.linalg.cond(V) > 1e10:
        raise EstimatorUnavailable("A_d is (nearly) defective: its eigenvectors do not give its root")
    A_f = (V @ np.diag(lam.astype(complex) ** (1.0 / steps)) @ np.linalg.inv(V)).real
    power, total = np.eye(A.shape[0]), np.zeros_like(A_f)
    for _ in range(steps):
        total += power
        power = power @ A_f
    return A_f, np.linalg.solve(total, B)


def filter_riccati(A: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-13, max_iter: int = 60) -> np.ndarray:
    """P = A P A' - A P (P + R)^-1 P A' + Q (prior covariance, C = I), by the structured
    doubling algorithm (Chu, Fan & Lin 2005) on the dual control equation."""
    n = A.shape[0]
    Ak, G, H = A.T.copy(), np.linalg.inv(R), Q.copy()
    for _ in range(max_iter):
        W = np.linalg.solve((np.eye(n) + G @ H).T, np.eye(n)).T  # (I + G H)^-1
        A_next = Ak @ W @ Ak
        G_next = G + Ak @ W @ G @ Ak.T
        H_next = H + Ak.T @ H @ W @ Ak
        if np.linalg.norm(H_next - H) <= tol * max(1.0, np.linalg.norm(H_next)):
            return 0.5 * (H_next + H_next.T)
        Ak, G, H = A_next, G_next, H_next
    raise EstimatorUnavailable("the Riccati equation did not converge: the model's modes are not detectable")

