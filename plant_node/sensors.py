"""Sensor dynamics of thesis sec. 4.4 (eqs 4.9-4.12) as second-order state-space filters.

Each sensor maps the true signal to the measured one through
(b2 s^2 + b1 s + b0) / (a2 s^2 + a1 s + a0). Deflections are measured directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class SensorTransferFunction:
    name: str
    numerator: tuple[float, float, float]
    denominator: tuple[float, float, float]

    @property
    def dc_gain(self) -> float:
        return self.numerator[2] / self.denominator[2]

    def state_space(self):
        """(A 2x2, B 2x1, C 1x2, D 1x1) in controllable canonical form."""
        return signal.tf2ss(self.numerator, self.denominator)


RATE_GYRO = ((0.00019, -0.0173, 1.0), (0.000704, 0.0401, 1.0))
SENSORS = {
    "beta": SensorTransferFunction("beta", (0.116, -14.437, 905.92), (1.0, 29.573, 908.77)),
    "p": SensorTransferFunction("p", *RATE_GYRO),
    "r": SensorTransferFunction("r", *RATE_GYRO),
    "phi": SensorTransferFunction("phi", (0.3417, -82.317, 7161.8), (1.0, 190.85, 7162.3)),
}


class SensorFilter:
    """Scalar-arithmetic state-space form of one sensor; state is (x1, x2)."""

    def __init__(self, tf: SensorTransferFunction):
        self.tf = tf
        a, b, c, d = tf.state_space()
        self._a = tuple(map(float, a.ravel()))
        self._b = tuple(map(float, b.ravel()))
        self._c = tuple(map(float, c.ravel()))
        self._d = float(d.ravel()[0])

    def derivatives(self, x1: float, x2: float, true_value: float):
        a11, a12, a21, a22 = self._a
        b1, b2 = self._b
        return a11 * x1 + a12 * x2 + b1 * true_value, a21 * x1 + a22 * x2 + b2 * true_value

    def output(self, x1: float, x2: float, true_value: float) -> float:
        c1, c2 = self._c
        return c1 * x1 + c2 * x2 + self._d * true_value

    def steady_state(self, true_value: float) -> np.ndarray:
        """Filter state at rest with a constant input (used to start at a non-zero trim)."""
        a = np.array(self._a).reshape(2, 2)
        b = np.array(self._b)
        return -np.linalg.solve(a, b * true_value)
