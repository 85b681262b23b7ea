"""Sensor alignment: causal per-channel filters that make the measured states and
deflections obey one linear model before DMDc samples them.

Why: the sensors of sec. 4.4 delay the measured states (p, r ~57 ms, beta ~48 ms,
phi ~38 ms) while the deflections are measured directly. DMDc relates x[k+1] to x[k] and
u[k]; with the channels shifted against each other it fits that shift, and the roll mode
is very sensitive to it (a 5 ms misalignment moves its eigenvalue by ~10 %). The sensor
transfer functions are datasheet knowledge (plant_node/sensors.py), not fitted here.

- "none": the measurements as they are.
- "group_delay": channel c is delayed by (L - tau_c), tau_c its sensor's low-frequency
  group delay and L the largest, so every channel lags the aircraft by L. First order in
  frequency; exact only for a pure delay.
- "sensor_matched": channel c is filtered by the sensor models of every *other* distinct
  sensor, so each channel, deflections included, has passed through the same total
  dynamics H = H_beta H_rate H_phi. A linear filter applied to every state and input of a
  linear system leaves its A and B unchanged (z = H x, v = H u obey z' = A z + B v), so
  this alignment is exact for the linear part, at any frequency. It also low-passes the
  measurement noise before the 10 Hz sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from dmdc_node.config import rate_text
from plant_node.sensors import SENSORS, SensorTransferFunction
from rt_target.core.signals import MEASUREMENT_CHANNELS

# The sensor of each measured channel; the deflections are measured directly (None).
CHANNEL_SENSORS: tuple[SensorTransferFunction | None, ...] = (
    SENSORS["beta"], SENSORS["p"], SENSORS["r"], SENSORS["phi"], None, None,
)  # fmt: skip


def group_delay_s(tf: SensorTransferFunction | None) -> float:
    """Low-frequency group delay of (b2 s^2 + b1 s + b0) / (a2 s^2 + a1 s + a0): a1/a0 - b1/b0.

    From the phase atan(b1 w / b0) - atan(a1 w / a0) near w = 0. The rate gyro gives
    57.4 ms, the beta sensor 48.5 ms, the phi sensor 38.1 ms; a direct measurement 0.
    """
    if tf is None:
        return 0.0
    b, a = tf.numerator, tf.denominator
    return a[1] / a[2] - b[1] / b[2]


@dataclass(frozen=True)
class ChannelFilter:
    """One causal discrete filter b(z)/a(z) on one channel."""

    b: np.ndarray
    a: np.ndarray

    def rest_state(self, value: float) -> np.ndarray:
        """Filter state at rest with a constant input `value` (the signal before t = 0)."""
        if len(self.b) == 1 and len(self.a) == 1:
            return np.zeros(0)
        return signal.lfilter_zi(self.b, self.a) * value

    def apply(self, state: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if state.size == 0:
            return state, x * (self.b[0] / self.a[0])
        y, next_state = signal.lfilter(self.b, self.a, x, zi=state)
        return next_state, y


def _tustin(tf: SensorTransferFunction, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    b, a, _ = signal.cont2discrete((tf.numerator, tf.denominator), dt_s, method="bilinear")
    return np.ravel(b), np.ravel(a)


def _cascade(tfs, dt_s: float) -> ChannelFilter:
    b, a = np.array([1.0]), np.array([1.0])
    for tf in tfs:
        bi, ai = _tustin(tf, dt_s)
        b, a = np.polymul(b, bi), np.polymul(a, ai)
    return ChannelFilter(b / a[0], a / a[0])


def _fractional_delay(delay_ticks: float) -> ChannelFilter:
    """Delay by a fractional number of ticks, linear interpolation between two taps."""
    whole = int(np.floor(delay_ticks))
    frac = delay_ticks - whole
    b = np.zeros(whole + 2)
    b[whole], b[whole + 1] = 1.0 - frac, frac
    return ChannelFilter(np.trim_zeros(b, "b"), np.array([1.0]))


@dataclass(frozen=True)
class Conditioner:
    """A bank of per-channel filters in MEASUREMENT_CHANNELS order, run frame by frame."""

    alignment: str
    filters: tuple[ChannelFilter, ...]
    lag_s: float
    """How far the conditioned channels lag the aircraft at low frequency."""
    tick_s: float = 0.001
    """The measurement rows' period (the filters are discretised at it)."""

    def rest_state(self, first_row: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(f.rest_state(float(v)) for f, v in zip(self.filters, first_row))

    def settle_ticks(self) -> int:
        """Ticks after a restart from rest (a gap in the data) until every channel's start
        transient has decayed to 0.1 %: an IIR filter's slowest pole, an FIR filter's length."""
        ticks = 0
        for f in self.filters:
            if len(f.a) > 1:
                slowest = float(np.max(np.abs(np.roots(f.a))))
                ticks = max(ticks, int(np.ceil(np.log(1e-3) / np.log(slowest))))
            else:
                ticks = max(ticks, len(f.b) - 1)
        return ticks

    def apply(self, state: tuple[np.ndarray, ...], rows: np.ndarray) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """Filter the (n, 6) rows of consecutive ticks; returns (next state, conditioned rows)."""
        out = np.empty_like(rows)
        next_state = []
        for c, (f, zi) in enumerate(zip(self.filters, state)):
            zc, out[:, c] = f.apply(zi, rows[:, c])
            next_state.append(zc)
        return tuple(next_state), out

    def describe(self) -> str:
        if self.alignment == "none":
            return "measured channels as they are (the sensors' ~38-57 ms delays left in)"
        if self.alignment == "group_delay":
            delays = ", ".join(
                f"{name} {1000 * (self.lag_s - group_delay_s(tf)):.1f} ms"
                for name, tf in zip(MEASUREMENT_CHANNELS, CHANNEL_SENSORS)
            )
            return (
                f"each channel delayed so that all lag the aircraft by the largest sensor group delay "
                f"({1000 * self.lag_s:.1f} ms): {delays}"
            )
        return (
            f"each channel filtered by the sensor models (sec. 4.4, Tustin at {rate_text(self.tick_s)}) of the other "
            "channels, so "
            f"every state and deflection has passed through the same dynamics H_beta H_rate H_phi "
            f"(low-frequency lag {1000 * self.lag_s:.1f} ms), which leaves A and B unchanged"
        )


def make_conditioner(alignment: str, dt_s: float) -> Conditioner:
    if alignment == "none":
        identity = ChannelFilter(np.array([1.0]), np.array([1.0]))
        return Conditioner(alignment, (identity,) * len(CHANNEL_SENSORS), 0.0, dt_s)
    if alignment == "group_delay":
        delays_s = [group_delay_s(tf) for tf in CHANNEL_SENSORS]
        lag_s = max(delays_s)
        filters = tuple(_fractional_delay((lag_s - d) / dt_s) for d in delays_s)
        return Conditioner(alignment, filters, lag_s, dt_s)
    if alignment == "sensor_matched":
        # p and r share one rate-gyro model: sensors are told apart by their dynamics, not names.
        dynamics = lambda tf: (tf.numerator, tf.denominator)  # noqa: E731
        distinct = list({dynamics(tf): tf for tf in CHANNEL_SENSORS if tf is not None}.values())
        filters = tuple(
            _cascade([tf for tf in distinct if own is None or dynamics(tf) != dynamics(own)], dt_s)
            for own in CHANNEL_SENSORS
        )
        return Conditioner(alignment, filters, sum(group_delay_s(tf) for tf in distinct), dt_s)
    raise ValueError(f"sensor alignment {alignment!r}: must be one of 'none', 'group_delay', 'sensor_matched'")
