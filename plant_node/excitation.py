"""Open-loop surface commands of the training and validation phases (thesis sec. 5.1):
the sum of the scenario's sweeps and pulses (rt_target.core.flight) per surface."""

from __future__ import annotations

from rt_target.core.flight import SURFACES, Pulse, Sweep  # noqa: F401 (the signals it sums)


class OpenLoopCommands:
    """Sum of every sweep and pulse of a scenario, per surface."""

    def __init__(self, signals):
        self._by_surface = {s: [sig for sig in signals if sig.surface == s] for s in SURFACES}

    def at(self, t_s: float) -> tuple[float, float]:
        return (
            sum(sig.value_rad(t_s) for sig in self._by_surface["da"]),
            sum(sig.value_rad(t_s) for sig in self._by_surface["dr"]),
        )
