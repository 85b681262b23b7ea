"""The pilot's commands of the control phase: roll-rate steps and a sideslip command."""

from __future__ import annotations

import math
from bisect import bisect_right


class References:
    """(p_com, beta_com) in rad/s and rad at a time; zero before the control phase.

    The roll commands are folded once into a piecewise-constant table, so a lookup costs
    the plant's 1 kHz tick the same for the 4 rolls of the default scenario as for the 350
    of a 30-minute soak: scanning every roll at each tick cost the soak's plant 10-17 us a
    tick and a walk over 350 objects, the footprint that makes a tick slow from cold caches.
    """

    def __init__(self, rolls, beta_com_deg: float, control_start_s: float):
        self._rolls = tuple(rolls)
        self._beta_com = math.radians(beta_com_deg)
        self._control_start_s = control_start_s
        # Between two consecutive edges no roll starts or ends, so the set of active rolls,
        # and with it the sum, is the one at the segment's first edge: evaluating the very
        # formula there keeps every value bit for bit what a scan at any time inside gives.
        edges = {r.start_s for r in self._rolls} | {r.start_s + r.duration_s for r in self._rolls}
        self._edges = sorted(edges)
        self._p_com = [self._scan(t_s) for t_s in self._edges]

    def _scan(self, t_s: float) -> float:
        """p_com at `t_s` from every roll (the definition the table is built from)."""
        p_com_dps = sum(r.p_com_dps for r in self._rolls if r.start_s <= t_s < r.start_s + r.duration_s)
        return math.radians(p_com_dps)

    def table(self) -> tuple[float, float, tuple[float, ...], tuple[float, ...]]:
        """(control start [s], beta_com [rad], the edges, p_com [rad/s] from each edge on):
        everything `at` reads, for the compiled plant tick."""
        return self._control_start_s, self._beta_com, tuple(self._edges), tuple(self._p_com)

    def at(self, t_s: float) -> tuple[float, float]:
        if t_s < self._control_start_s:
            return 0.0, 0.0
        segment = bisect_right(self._edges, t_s) - 1
        return (self._p_com[segment] if segment >= 0 else 0.0), self._beta_com
