"""The pilot's commands of the control phase: roll-rate steps and a sideslip command."""

from __future__ import annotations

import math


class References:
    """(p_com, beta_com) in rad/s and rad at a time; zero before the control phase."""

    def __init__(self, rolls, beta_com_deg: float, control_start_s: float):
        self._rolls = tuple(rolls)
        self._beta_com = math.radians(beta_com_deg)
        self._control_start_s = control_start_s

    def at(self, t_s: float) -> tuple[float, float]:
        if t_s < self._control_start_s:
            return 0.0, 0.0
        p_com_dps = sum(r.p_com_dps for r in self._rolls if r.start_s <= t_s < r.start_s + r.duration_s)
        return math.radians(p_com_dps), self._beta_com
