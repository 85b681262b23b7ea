"""The MPC's prediction model (thesis eqs 3.15-3.16) for any sizes and horizons.

y_hat = Sx x_k + Su1 u_{k-1} + Su du, with y_hat = [y_{k+1}; ...; y_{k+P}] and
du = [du_k; ...; du_{k+M-1}]; after the control horizon M the input is held, so the
move du_{k+j} acts on every output y_{k+1+i} with i >= j, including i >= M (Listing A.1
leaves Su's rows beyond M at zero, which drops those moves from the far predictions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prediction:
    """The prediction matrices of one model and horizon pair."""

    Sx: np.ndarray  # (P ny, n)
    Su1: np.ndarray  # (P ny, nu)
    Su: np.ndarray  # (P ny, M nu)
    prediction_horizon: int
    control_horizon: int

    @property
    def n_outputs(self) -> int:
        return self.Sx.shape[0] // self.prediction_horizon

    @property
    def n_inputs(self) -> int:
        return self.Su1.shape[1]

    def outputs(self, x, u_prev, du) -> np.ndarray:
        """The stacked predicted outputs (P ny,) for state x_k, input u_{k-1} and moves du."""
        return self.Sx @ np.asarray(x, float) + self.Su1 @ np.asarray(u_prev, float) + self.Su @ np.asarray(du, float)


def _check_horizons(prediction_horizon: int, control_horizon: int) -> None:
    for name, value in (("prediction_horizon", prediction_horizon), ("control_horizon", control_horizon)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} = {value!r}: must be an integer >= 1")
    if control_horizon > prediction_horizon:
        raise ValueError(
            f"control_horizon = {control_horizon} > prediction_horizon = {prediction_horizon}: "
            "moves are held after M, so M must lie inside P"
        )


def prediction_matrices(A, B, C=None, prediction_horizon: int = 40, control_horizon: int = 10) -> Prediction:
    """Sx, Su1 and Su of the discrete model x+ = A x + B u, y = C x (C defaults to I).

    Block row i (output y_{k+1+i}): Sx_i = C A^(i+1); Su1_i = sum_{h<=i} C A^h B; the block
    of move j in Su is sum_{h<=i-j} C A^h B for i >= j, else zero.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A has shape {A.shape}: must be square")
    if B.shape[0] != n:
        raise ValueError(f"B has {B.shape[0]} rows: must have one per state ({n})")
    C = np.eye(n) if C is None else np.atleast_2d(np.asarray(C, dtype=float))
    if C.shape[1] != n:
        raise ValueError(f"C has {C.shape[1]} columns: must have one per state ({n})")
    _check_horizons(prediction_horizon, control_horizon)
    P, M = int(prediction_horizon), int(control_horizon)
    ny, nu = C.shape[0], B.shape[1]

    Sx = np.zeros((P * ny, n))
    Su1 = np.zeros((P * ny, nu))
    step_sums = np.zeros((P, ny, nu))  # step_sums[i] = sum_{h<=i} C A^h B: the step response
    CA_h = C.copy()  # C A^h
    running = np.zeros((ny, nu))
    for i in range(P):
        running = running + CA_h @ B
        step_sums[i] = running
        CA_h = CA_h @ A
        Sx[i * ny : (i + 1) * ny] = CA_h
        Su1[i * ny : (i + 1) * ny] = running
    Su = np.zeros((P * ny, M * nu))
    for j in range(M):
        for i in range(j, P):
            Su[i * ny : (i + 1) * ny, j * nu : (j + 1) * nu] = step_sums[i - j]
    return Prediction(Sx, Su1, Su, P, M)


def cumulative_sum_matrix(control_horizon: int, n_inputs: int) -> np.ndarray:
    """T with T du = [u_k - u_{k-1}; ...; u_{k+M-1} - u_{k-1}]: u_{k+j} = u_{k-1} + sum_{i<=j} du_{k+i}.

    The thesis's eqs 3.5/3.8 bound du_{k+j} + u_{k-1} instead, which is u_{k+j} only for j = 0.
    """
    return np.kron(np.tril(np.ones((control_horizon, control_horizon))), np.eye(n_inputs))
