"""Heun's method (explicit trapezoidal rule), the thesis's fixed-step solver."""

from __future__ import annotations


def heun_step(derivatives, x: tuple, h: float, project=None) -> tuple:
    """x(t+h) from x(t) for x_dot = derivatives(x): a forward-Euler predictor, then the
    average of the slopes at both ends. `project` (optional) maps a state back onto its
    admissible set, e.g. saturating integrators, after the predictor and the corrector."""
    k1 = derivatives(x)
    predictor = [xi + h * ki for xi, ki in zip(x, k1)]
    if project is not None:
        predictor = project(predictor)
    k2 = derivatives(predictor)
    half_h = 0.5 * h
    corrected = [xi + half_h * (a + b) for xi, a, b in zip(x, k1, k2)]
    return tuple(project(corrected) if project is not None else corrected)
