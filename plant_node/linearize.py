"""Linearisation of the aircraft at trim (thesis eq 4.30) by a central-difference Jacobian."""

from __future__ import annotations

import numpy as np

from plant_node.aircraft import AircraftDynamics, AircraftParams
from rt_target.core.linear_model import LinearModel


def jacobian(f, x0: np.ndarray, u0: np.ndarray, step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(df/dx, df/du) at (x0, u0) by central differences."""
    x0 = np.asarray(x0, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    n, m = x0.size, u0.size
    a = np.zeros((n, n))
    b = np.zeros((n, m))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = step
        a[:, j] = (f(x0 + dx, u0) - f(x0 - dx, u0)) / (2 * step)
    for j in range(m):
        du = np.zeros(m)
        du[j] = step
        b[:, j] = (f(x0, u0 + du) - f(x0, u0 - du)) / (2 * step)
    return a, b


def trim_linearization(params: AircraftParams | None = None) -> LinearModel:
    """Continuous model of the rigid aircraft at trim, states [beta, p, r, phi], inputs [da, dr].

    Actuator and sensor dynamics are left out, as in the thesis's eq 4.30.
    """
    dynamics = AircraftDynamics(params or AircraftParams())
    a, b = jacobian(dynamics.f, np.zeros(4), np.zeros(2))
    return LinearModel(a, b, 0.0)


def true_discrete_model(dt_s: float = 0.1, params: AircraftParams | None = None) -> LinearModel:
    """The thesis's reference for DMDc (eq 5.3): the trim linearisation, ZOH at dt_s."""
    return trim_linearization(params).discretize(dt_s)
