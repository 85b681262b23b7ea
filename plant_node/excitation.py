"""Open-loop surface commands of the training and validation phases (thesis sec. 5.1):
the sum of the scenario's sweeps and pulses (rt_target.core.flight's `Sweep` and `Pulse`)
per surface."""

from __future__ import annotations

import math

import numpy as np

from rt_target.core.flight import SURFACES


class OpenLoopCommands:
    """Sum of every sweep and pulse of a scenario, per surface."""

    def __init__(self, signals):
        self._by_surface = {s: [sig for sig in signals if sig.surface == s] for s in SURFACES}

    def at(self, t_s: float) -> tuple[float, float]:
        return (
            sum(sig.value_rad(t_s) for sig in self._by_surface["da"]),
            sum(sig.value_rad(t_s) for sig in self._by_surface["dr"]),
        )

    def table(self, first_tick: int, stop_tick: int, dt_s: float) -> np.ndarray:
        """`at(k * dt_s)` for the ticks k in [first_tick, stop_tick) as an (n, 2) array, bit
        for bit, for the compiled plant tick.

        Each signal is evaluated only over the ticks of its own window (a few ticks wider,
        where its own test decides), in `at`'s order: outside its window a signal adds
        0.0, which leaves the sum as it is (the sum starts from 0, and 0 + -0.0 is 0.0,
        so it never holds a -0.0 that adding 0.0 would turn). A 50 s open-loop phase then
        costs one evaluation per tick instead of one per signal and tick.
        """
        n = max(0, stop_tick - first_tick)
        out = np.zeros((n, 2))
        for column, surface in enumerate(SURFACES):
            for sig in self._by_surface[surface]:
                lo = max(first_tick, math.floor(sig.start_s / dt_s) - 2)
                hi = min(stop_tick, math.ceil((sig.start_s + sig.duration_s) / dt_s) + 2)
                if lo < hi:
                    out[lo - first_tick : hi - first_tick, column] += [sig.value_rad(k * dt_s) for k in range(lo, hi)]
        return out
