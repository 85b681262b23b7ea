"""Second-order surface actuators with position and rate limits (thesis sec. 4.1, Table 4.1).

Each actuator is  delta_ddot = wn^2 (sat(cmd) - delta) - 2 zeta wn delta_dot, whose two
integrators saturate: the rate state at +-rate_limit, the position state at
+-position_limit (the structure of a "second order nonlinear actuator" block). The
integrator clamps are applied after every solver step, so neither limit is ever exceeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ActuatorParams:
    name: str
    position_limit_rad: float
    rate_limit_rad_s: float
    natural_frequency_rad_s: float
    damping: float

    def __post_init__(self):
        for key in ("position_limit_rad", "rate_limit_rad_s", "natural_frequency_rad_s", "damping"):
            value = getattr(self, key)
            if not value > 0:
                raise ValueError(f"actuator {self.name}: {key} = {value}, must be > 0")


AILERON = ActuatorParams("da", math.radians(25.0), math.radians(80.0), 75.0, 0.6)
RUDDER = ActuatorParams("dr", math.radians(30.0), math.radians(120.0), 72.0, 0.7)


class Actuator:
    """Derivative and limit clamp of one actuator; state is (position_rad, rate_rad_s)."""

    def __init__(self, params: ActuatorParams):
        self.params = params
        self._wn2 = params.natural_frequency_rad_s**2
        self._two_zeta_wn = 2.0 * params.damping * params.natural_frequency_rad_s
        self._pos = params.position_limit_rad
        self._rate = params.rate_limit_rad_s

    def saturate_command(self, command_rad: float) -> float:
        return min(max(command_rad, -self._pos), self._pos)

    def derivatives(self, position: float, rate: float, command_rad: float):
        """(position_dot, rate_dot); the command is assumed already saturated.

        The position moves at the clamped rate, so that even a solver's intermediate
        stage cannot move the surface faster than its rate limit.
        """
        moving = min(max(rate, -self._rate), self._rate)
        return moving, self._wn2 * (command_rad - position) - self._two_zeta_wn * rate

    def clamp(self, position: float, rate: float):
        """Saturating integrators: limit the rate, then stop at a position stop."""
        rate = min(max(rate, -self._rate), self._rate)
        if position >= self._pos:
            return self._pos, min(rate, 0.0)
        if position <= -self._pos:
            return -self._pos, max(rate, 0.0)
        return position, rate
