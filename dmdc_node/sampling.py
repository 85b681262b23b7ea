"""Turning the conditioned measurement rows of one DMDc interval (the plant's, 1 kHz by
default) into one snapshot row.

Why: DMDc's model x[k+1] = A x[k] + B u[k] assumes u constant over [t_k, t_k+1], and the
MPC will apply it that way. The exact solution over the interval is
x[k+1] = e^{AT} x[k] + integral of e^{A(T-s)} B delta(t_k + s) ds, so the constant input
with the same effect is, to first order, the interval *mean* of the deflection, not its
value at t_k (with a 1.5 Hz sweep the deflection turns through up to 54 deg of phase in
one 0.1 s interval). Writing delta = c0 + c1 s' + ... in Legendre polynomials of
s' = 2s/T - 1, the solution is e^{AT} x[k] + Gamma_0 c0 + Gamma_1 c1 + ..., where Gamma_0
is exactly the ZOH B_d; fitting c1 as an extra regressor removes the first neglected term.

A snapshot row is [x_k (4), u_k (2), extra regressors (q)]; x_k is the conditioned state
at t_k, the rest come from the rows of ticks t_k .. t_k+1 inclusive (trapezoidal rule).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dmdc_node.config import INPUT_SAMPLINGS, NUISANCE_TERMS
from dmdc_node.regressors import LABELS, nuisance_values

STATES = slice(0, 4)
DEFLECTIONS = slice(4, 6)
STATE_NAMES = ("beta", "p", "r", "phi")
INPUT_NAMES = ("da", "dr")


def trapezoid_weights(rows_per_interval: int) -> tuple[np.ndarray, np.ndarray]:
    """Weights over the N + 1 rows of an interval giving (mean, first Legendre coefficient).

    The mean is the trapezoidal rule; the slope weights are the discrete counterpart of
    3/2 * integral(delta s' ds'), normalised so that a linear deflection c0 + c1 s' gives c1
    exactly (the continuous 3/2 factor would be off by the rule's O(1/N^2) error).
    """
    n = rows_per_interval
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    w /= n
    s = np.linspace(-1.0, 1.0, n + 1)
    return w, w * s / (w @ (s * s))


@dataclass(frozen=True)
class IntervalSampler:
    input_sampling: str
    nuisance_terms: tuple[str, ...]
    rows_per_interval: int
    _mean_w: np.ndarray = field(init=False, repr=False, compare=False)
    _slope_w: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.input_sampling not in INPUT_SAMPLINGS:
            raise ValueError(f"input_sampling = {self.input_sampling!r}: must be one of {', '.join(INPUT_SAMPLINGS)}")
        unknown = [t for t in self.nuisance_terms if t not in NUISANCE_TERMS]
        if unknown or len(set(self.nuisance_terms)) != len(self.nuisance_terms):
            raise ValueError(
                f"nuisance_terms = {list(self.nuisance_terms)}: each must be one of {', '.join(NUISANCE_TERMS)}, once"
            )
        mean_w, slope_w = trapezoid_weights(self.rows_per_interval)
        object.__setattr__(self, "_mean_w", mean_w)
        object.__setattr__(self, "_slope_w", slope_w)

    @property
    def extra_names(self) -> tuple[str, ...]:
        """Names of the regressors fitted beside [x; u] and dropped from the published model."""
        slopes = tuple(f"slope({u})" for u in INPUT_NAMES) if self.input_sampling == "mean_and_slope" else ()
        return slopes + tuple(LABELS[t] for t in self.nuisance_terms)

    @property
    def width(self) -> int:
        return len(STATE_NAMES) + len(INPUT_NAMES) + len(self.extra_names)

    def sample(self, rows: np.ndarray) -> np.ndarray:
        """The snapshot row of one interval from its N + 1 conditioned rows (ticks t_k..t_k+1)."""
        if rows.shape[0] != self.rows_per_interval + 1:
            raise ValueError(f"{rows.shape[0]} rows: an interval needs {self.rows_per_interval + 1} (both ends)")
        x_k = rows[0, STATES]
        if self.input_sampling == "instant":
            parts = [x_k, rows[0, DEFLECTIONS]]
            parts += [nuisance_values(t, rows[:1]) for t in self.nuisance_terms]
        else:
            deflections = rows[:, DEFLECTIONS]
            parts = [x_k, self._mean_w @ deflections]
            if self.input_sampling == "mean_and_slope":
                parts.append(self._slope_w @ deflections)
            parts += [np.atleast_1d(self._mean_w @ nuisance_values(t, rows)) for t in self.nuisance_terms]
        return np.concatenate(parts)

    def describe(self) -> str:
        mean = "u_k = mean of the aligned measured deflection over [t_k, t_k+1] (trapezoidal rule over its measurement rows)"
        u = {
            "instant": "u_k = the aligned measured deflection at t_k (instantaneous sample)",
            "mean": mean,
            "mean_and_slope": f"{mean}; its first Legendre moment over the interval is fitted as an extra "
            "regressor and dropped from B",
        }[self.input_sampling]
        text = f"x_k = the aligned measured state at t_k; {u}"
        if self.nuisance_terms:
            how = "at t_k" if self.input_sampling == "instant" else "as interval means"
            names = ", ".join(LABELS[t] for t in self.nuisance_terms)
            text += f"; nonlinear terms {names} fitted {how} and dropped from the model"
        return text
