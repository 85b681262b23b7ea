"""A linear state-space model that carries its timebase, as python-control's do.

dt_s == 0 means continuous time (x_dot = A x + B u); dt_s > 0 means discrete time
(x[k+1] = A x[k] + B u[k]) with that sample period. Nothing guesses which one a pair
of matrices is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg


@dataclass(frozen=True)
class LinearModel:
    A: np.ndarray
    B: np.ndarray
    dt_s: float = 0.0

    def __post_init__(self):
        a = np.atleast_2d(np.asarray(self.A, dtype=float))
        b = np.asarray(self.B, dtype=float)
        if b.ndim == 1:
            b = b.reshape(-1, 1)
        if a.shape[0] != a.shape[1]:
            raise ValueError(f"A must be square, got shape {a.shape}")
        if b.shape[0] != a.shape[0]:
            raise ValueError(f"B has {b.shape[0]} rows but A has {a.shape[0]} states")
        if self.dt_s < 0:
            raise ValueError(f"dt_s = {self.dt_s}: use 0 for continuous time or a positive period")
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "B", b)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def is_discrete(self) -> bool:
        return self.dt_s > 0

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def discretize(self, dt_s: float) -> "LinearModel":
        """Zero-order-hold discretisation (thesis eq 5.2), via one matrix exponential."""
        if self.is_discrete:
            raise ValueError("model is already discrete; discretize() needs a continuous model")
        n, m = self.n_states, self.n_inputs
        augmented = np.zeros((n + m, n + m))
        augmented[:n, :n] = self.A
        augmented[:n, n:] = self.B
        phi = linalg.expm(augmented * dt_s)
        return LinearModel(phi[:n, :n], phi[:n, n:], dt_s)

    def to_continuous(self) -> "LinearModel":
        """Inverse of the ZOH discretisation, by the matrix logarithm (thesis sec. 5.1)."""
        if not self.is_discrete:
            raise ValueError("model is already continuous")
        n, m = self.n_states, self.n_inputs
        augmented = np.eye(n + m)
        augmented[:n, :n] = self.A
        augmented[:n, n:] = self.B
        log = linalg.logm(augmented) / self.dt_s
        if np.iscomplexobj(log):
            if np.max(np.abs(log.imag)) > 1e-8 * max(1.0, np.max(np.abs(log.real))):
                raise ValueError(
                    "the discrete model has no real matrix logarithm (an eigenvalue on the "
                    "negative real axis); it has no continuous-time ZOH equivalent"
                )
            log = log.real
        return LinearModel(log[:n, :n], log[:n, n:], 0.0)

    def continuous_eigenvalues(self) -> np.ndarray:
        """Eigenvalues in continuous time: log(lambda_d) / dt for a discrete model."""
        lam = self.eigenvalues()
        if not self.is_discrete:
            return lam
        return np.log(lam.astype(complex)) / self.dt_s

    def to_dict(self) -> dict:
        return {"A": self.A.tolist(), "B": self.B.tolist(), "dt_s": self.dt_s}

    @classmethod
    def from_dict(cls, data: dict) -> "LinearModel":
        return cls(np.array(data["A"]), np.array(data["B"]), float(data["dt_s"]))


def discrete_model_problem(model: LinearModel, n_states: int, n_inputs: int, dt_s: float) -> str | None:
    """Why `model` cannot be flown as the aircraft's discrete model, or None: the wrong
    shape or timebase, non-finite entries, or an eigenvalue of A_d on the negative real
    axis (no continuous system sampled every dt_s has one, so it does not describe one)."""
    if model.A.shape != (n_states, n_states) or model.B.shape != (n_states, n_inputs):
        return f"A is {model.A.shape} and B {model.B.shape}: need ({n_states}, {n_states}) and ({n_states}, {n_inputs})"
    if not abs(model.dt_s - dt_s) <= 1e-9 * dt_s:
        return f"dt_s = {model.dt_s}: the model must be sampled every {dt_s} s"
    if not (np.all(np.isfinite(model.A)) and np.all(np.isfinite(model.B))):
        return "non-finite entries in A_d or B_d"
    negative = [z for z in np.linalg.eigvals(model.A) if abs(z.imag) <= 1e-12 and z.real <= 0]
    if negative:
        return f"A_d has eigenvalue {negative[0].real:.4g} on the negative real axis"
    return None
