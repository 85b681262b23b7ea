"""Open-loop surface commands of the training and validation phases (thesis sec. 5.1).

Training uses linear frequency sweeps (chirps), one surface at a time; validation uses
rectangular pulses. Each signal is a pure function of time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SURFACES = ("da", "dr")


@dataclass(frozen=True)
class Sweep:
    """A sin(2 pi (f0 tau + (f1 - f0) tau^2 / (2 T))) for tau = t - start in [0, T)."""

    surface: str
    start_s: float
    duration_s: float
    f0_hz: float
    f1_hz: float
    amplitude_deg: float

    def value_rad(self, t_s: float) -> float:
        tau = t_s - self.start_s
        if not 0.0 <= tau < self.duration_s:
            return 0.0
        k = (self.f1_hz - self.f0_hz) / self.duration_s
        phase = 2.0 * math.pi * (self.f0_hz * tau + 0.5 * k * tau * tau)
        return math.radians(self.amplitude_deg) * math.sin(phase)


@dataclass(frozen=True)
class Pulse:
    surface: str
    start_s: float
    duration_s: float
    amplitude_deg: float

    def value_rad(self, t_s: float) -> float:
        if self.start_s <= t_s < self.start_s + self.duration_s:
            return math.radians(self.amplitude_deg)
        return 0.0


class OpenLoopCommands:
    """Sum of every sweep and pulse of a scenario, per surface."""

    def __init__(self, signals):
        self._by_surface = {s: [sig for sig in signals if sig.surface == s] for s in SURFACES}

    def at(self, t_s: float) -> tuple[float, float]:
        return (
            sum(sig.value_rad(t_s) for sig in self._by_surface["da"]),
            sum(sig.value_rad(t_s) for sig in self._by_surface["dr"]),
        )
