"""The flight a scenario flies: its phases, the open-loop excitation, the pilot's commands
of the control phase, the measurement noise case, and the rules the plant supervises its
controller by. Data every task of the flight reads; parsed by rt_target.config.scenario.

Training uses linear frequency sweeps (chirps), one surface at a time; validation uses
rectangular pulses; each signal is a pure function of time (thesis sec. 5.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SURFACES = ("da", "dr")  # the aileron and the rudder
PHASE_NAMES = ("training", "validation", "control")  # the phase codes 0, 1, 2 of a tick
NOISE_CASES = ("clean", "medium", "high")
REVERSION_MODES = ("classic", "hold")


@dataclass(frozen=True)
class Phases:
    training_end_s: float
    validation_end_s: float
    end_s: float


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


@dataclass(frozen=True)
class RollCommand:
    start_s: float
    duration_s: float
    p_com_dps: float


@dataclass(frozen=True)
class AircraftChange:
    """The aircraft changes at `at_s` and flies on so ([change]): a new airspeed (the dynamic
    pressure, and with it every aerodynamic derivative, changes; the angle of attack stays
    the trim's, with no longitudinal re-trim) and/or a fraction of the aileron's
    effectiveness left (a damaged surface: its derivatives scaled). A step change, an
    idealisation: the scenario asks what each controller does with an aircraft it was not
    identified on."""

    at_s: float
    airspeed_m_s: float | None = None  # None: unchanged
    aileron_effectiveness: float = 1.0  # 1: unchanged

    def describe(self) -> str:
        # The angle of attack stays the trim's: the plant is lateral-directional only.
        parts = ([f"airspeed {self.airspeed_m_s:g} m/s (alpha held, no longitudinal re-trim)"]
                 if self.airspeed_m_s is not None else [])  # fmt: skip
        if self.aileron_effectiveness != 1.0:
            parts.append(f"aileron effectiveness {self.aileron_effectiveness:.0%}")
        return f"at {self.at_s:g} s: " + ", ".join(parts)


@dataclass(frozen=True)
class NoiseConfig:
    case: str
    seed: int
    sigma: tuple[float, float, float] | None


@dataclass(frozen=True)
class SupervisionConfig:
    """How the plant supervises its controller's commands (plant_node/supervision.py)."""

    reversion: str = "classic"
    reversion_after: int = 5  # consecutive missing or rejected commands (50 ms at 100 Hz)
    reengage_after: int = 10  # consecutive valid commands to hand back (0: never)
    departure_beta_deg: float = 20.0
    departure_p_dps: float = 180.0
    tolerated_missing_pct: float = 1.0  # of the control phase's commands, before control counts as not ok
