"""Robustness margins by simulation (thesis sec. 5.2.1.1, Table 5.6): a gain or a delay at
one actuator input, raised until the closed loop goes unstable, the edge found by bisection.

This module is the generic part: what "unstable" means for a simulated response, and the
search. `margin_runs.py` applies it to the aircraft.

**Unstable.** The aircraft's loops have position- and rate-limited actuators, so beyond
its margin a loop seldom diverges: it falls into a sustained oscillation (a limit cycle
with the surfaces at their limits) or rings without decaying. So the verdict looks at the
quiet tail after the excitation. Per watched signal (its *activity*: RMS about its mean
over the tail's second half / its scale), the oscillation's decay rate is the logarithmic
decrement: the fitted slope of the log of its half swings (half the difference between
consecutive extrema, so that an offset does not matter) over the tail's second half
(lightly smoothed over 50 ms, extrema at least 0.2 s apart, i.e. up to ~15 rad/s). The
second half only, because a limit cycle is often entered from above (the first swings
after the last command overshoot it) and would read as decaying over the whole tail; an
oscillation too slow to peak three times there is fitted over the whole tail, and fewer
than three peaks in all means nothing oscillates. A run is unstable when
- it diverged (non-finite, or beyond `diverged_scale` times a scale at any tick), or
- a signal is still active, above `active_factor` times the unperturbed run's activity
  and above `active_floor`, **and** not dying out: its swings decay slower than
  `min_decay_per_s` (1/s; 0.01 is a 4 % fall over the 4.5 s fitted, a damping ratio of
  0.003 at the aircraft's ~3 rad/s) or grow. The threshold sits above the scatter of the
  fitted decay of a limit cycle (+-0.005/s over a few cycles) and below the decay of any
  loop one would call stable.
The unperturbed run, the reference, is judged the same way against `nominal_floor`
alone (with noise its stationary jitter can exceed `active_floor`): its margins are
defined only if it does not oscillate at 10 % of its own manoeuvre.
A stable perturbed loop settles like the unperturbed one; an unstable one stays at
10-100x its activity (docs/study.md). The constants are round numbers chosen on that
separation, not fitted to any margin. The decay threshold makes a loop with its poles
just inside the stable half-plane count as unstable, so a margin found is a little on
the safe side: on the test loops of tests/test_margins.py 15.1 dB against the analytic
15.56 dB (a root locus that crosses slowly), and 0.312 s against 0.314 s.

**Search.** The loops are not monotonic in the gain (the nonlinear loop has limit cycles
that one gain enters and a slightly larger one misses: the classical law at 2.4x aileron
gain, not at 2.6x), so plain bisection over a wide bracket
could land on any edge. The value is instead raised in steps from the unperturbed loop
until the first unstable step, and only that step is bisected: the margin is the first
loss of stability, to the resolution.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, signal


@dataclass(frozen=True)
class Verdict:
    unstable: bool
    reason: str
    activity: float  # of the deciding (or the most active) signal, normalised
    decay_per_s: float  # its envelope's fitted decay rate (> 0: dying out)
    per_signal: dict | None = None  # name -> (activity, decay_per_s)


@dataclass(frozen=True)
class StabilityCriterion:
    scales: dict  # signal name -> scale, in the signal's units
    tail_start_s: float  # where the quiet tail begins (absolute time)
    smooth_s: float = 0.05  # moving mean before the peaks are taken (sensor-noise jitter)
    peak_spacing_s: float = 0.2  # at least this between peaks of |signal|
    active_factor: float = 3.0
    active_floor: float = 0.02
    min_decay_per_s: float = 0.01
    nominal_floor: float = 0.1
    diverged_scale: float = 15.0

    def tail(self, t_s: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mask = np.asarray(t_s) >= self.tail_start_s
        t, v = np.asarray(t_s, dtype=float)[mask], np.asarray(values, dtype=float)[mask]
        if t.size < 3 or t[-1] - t[0] < 10 * self.peak_spacing_s:
            raise ValueError(
                f"the tail from {self.tail_start_s} s to {float(np.max(t_s)):.2f} s is too short: need at least "
                f"{10 * self.peak_spacing_s:g} s to tell decay from a sustained oscillation"
            )
        return t, v - v.mean()

    def activity_and_decay(self, t_s, values, scale: float) -> tuple[float, float]:
        """(RMS about the mean over the tail's second half / scale, decay rate 1/s)."""
        t, v = self.tail(t_s, values)
        late = v[t >= 0.5 * (t[0] + t[-1])]
        activity = float(np.sqrt(np.mean((late - late.mean()) ** 2))) / scale
        dt = (t[-1] - t[0]) / (t.size - 1)
        smooth = ndimage.uniform_filter1d(v, max(1, round(self.smooth_s / dt)))
        spacing = max(1, round(self.peak_spacing_s / dt))
        extrema = np.sort(np.concatenate([signal.find_peaks(smooth, distance=spacing)[0],
                                          signal.find_peaks(-smooth, distance=spacing)[0]]))  # fmt: skip
        swings = np.abs(np.diff(smooth[extrema])) / 2
        at = 0.5 * (t[extrema[1:]] + t[extrema[:-1]])
        late = at >= 0.5 * (t[0] + t[-1])
        if late.sum() >= 3:
            swings, at = swings[late], at[late]
        if swings.size < 3:
            return activity, math.inf  # nothing oscillates
        slope = np.polyfit(at - t[0], np.log(np.maximum(swings, 1e-300)), 1)[0]
        return activity, -float(slope)

    def diverged(self, signals: dict) -> str | None:
        for name, scale in self.scales.items():
            values = np.asarray(signals[name])
            if not np.all(np.isfinite(values)):
                return f"{name} is not finite"
            if np.max(np.abs(values)) > self.diverged_scale * scale:
                return f"|{name}| beyond {self.diverged_scale:g} x {scale:g}"
        return None

    def verdict(self, t_s, signals: dict, nominal: "Verdict | None" = None) -> Verdict:
        """`nominal`: the unperturbed run's verdict (None: this is it)."""
        reason = self.diverged(signals)
        if reason:
            return Verdict(True, f"diverged: {reason}", math.inf, -math.inf)
        per_signal = {n: self.activity_and_decay(t_s, signals[n], s) for n, s in self.scales.items()}
        for name, (activity, decay) in per_signal.items():
            reference = (nominal.per_signal or {}).get(name, (0.0, 0.0))[0] if nominal else 0.0
            floor = max(self.active_floor, self.active_factor * reference) if nominal else self.nominal_floor
            if activity > floor and decay < self.min_decay_per_s:
                return Verdict(True, f"sustained oscillation of {name}: activity {activity:.3g} > {floor:.3g}, "
                                     f"envelope decay {decay:.3g}/s < {self.min_decay_per_s:g}/s", activity, decay, per_signal)  # fmt: skip
        name = max(per_signal, key=lambda n: per_signal[n][0])
        return Verdict(False, "settles", *per_signal[name], per_signal)


@dataclass
class Margin:
    """The edge of stability along one variable (gain in dB, or delay in ticks)."""

    stable: float  # the largest value found stable: the margin, to the resolution
    unstable: float | None  # the smallest found unstable (None: stable up to the limit)
    resolution: float
    limit: float
    runs: int
    verdicts: list = field(default_factory=list)  # (value, Verdict) in the order tried

    @property
    def beyond_limit(self) -> bool:
        return self.unstable is None


def first_loss_of_stability(
    is_unstable: Callable[[float], Verdict],
    steps: Sequence[float],
    resolution: float,
    start: float = 0.0,
    integer: bool = False,
) -> Margin:
    """Try `steps` in order (moving away from `start`, the unperturbed value) until the first
    unstable one, then bisect between it and the last stable value to `resolution`.
    `integer`: the variable is a whole number (delay ticks)."""
    tried: list = []
    stable = start
    for value in steps:
        verdict = is_unstable(value)
        tried.append((value, verdict))
        if verdict.unstable:
            lo, hi = stable, value
            while abs(hi - lo) > resolution:
                mid = (lo + hi) / 2
                if integer:
                    mid = math.floor(mid) if hi > lo else math.ceil(mid)
                    if mid in (lo, hi):
                        break
                verdict = is_unstable(mid)
                tried.append((mid, verdict))
                lo, hi = (lo, mid) if verdict.unstable else (mid, hi)
            return Margin(lo, hi, resolution, steps[-1], len(tried), tried)
        stable = value
    return Margin(stable, None, resolution, steps[-1], len(tried), tried)


def gain_db(factor: float) -> float:
    return -math.inf if factor <= 0 else 20.0 * math.log10(factor)


def gain_factor(db: float) -> float:
    return 0.0 if db == -math.inf else 10.0 ** (db / 20.0)
