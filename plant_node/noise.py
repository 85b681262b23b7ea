"""Seeded Gaussian measurement noise on beta, p, r (thesis sec. 5.1.2, Table 5.3).

The noise of plant tick k is a pure function of (seed, k): it is drawn in fixed-size
blocks, each from its own seed sequence, so the real-time plant and the lockstep
simulator get identical noise without sharing a generator or an order of calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NOISY_CHANNELS = ("beta", "p", "r")  # phi is taken as noise-free, as in the thesis

# Standard deviations of Table 5.3, rad and rad/s. The thesis prints high-noise r as
# 0.071; every other channel roughly doubles from medium to high, so 0.0071 is taken
# as the intended value (configurable in the scenario's [noise] table).
NOISE_CASES: dict[str, tuple[float, float, float]] = {
    "clean": (0.0, 0.0, 0.0),
    "medium": (0.0025, 0.01, 0.0032),
    "high": (0.0056, 0.02, 0.0071),
}

BLOCK_TICKS = 1024  # small, so drawing a block costs a 1 kHz step little


@dataclass(frozen=True)
class NoiseSpec:
    case: str = "clean"
    seed: int = 0
    sigma: tuple[float, float, float] | None = None
    """Overrides the case's standard deviations (beta, p, r) when given."""

    @property
    def sigmas(self) -> tuple[float, float, float]:
        if self.sigma is not None:
            return self.sigma
        return NOISE_CASES[self.case]


class MeasurementNoise:
    def __init__(self, spec: NoiseSpec):
        self.spec = spec
        self._sigma = np.asarray(spec.sigmas, dtype=float)
        self._enabled = bool(np.any(self._sigma > 0))
        self._block_index = -1
        self._block: list[tuple[float, float, float]] = []

    def at_tick(self, tick: int) -> tuple[float, float, float]:
        """(n_beta, n_p, n_r) added to the measured values at plant tick `tick`."""
        if not self._enabled:
            return 0.0, 0.0, 0.0
        block_index, offset = divmod(tick, BLOCK_TICKS)
        if block_index != self._block_index:
            self._block = [tuple(row) for row in self._draws(block_index).tolist()]
            self._block_index = block_index
        return self._block[offset]

    def table(self, n_ticks: int, first_tick: int = 0) -> np.ndarray | None:
        """The noise of ticks [first_tick, n_ticks) as an (n_ticks - first_tick, 3) array, the
        very values `at_tick` returns (None when the noise is off): for the compiled plant tick."""
        if not self._enabled:
            return None
        first_block, stop_block = first_tick // BLOCK_TICKS, -(-n_ticks // BLOCK_TICKS)
        blocks = [self._draws(b) for b in range(first_block, stop_block)] or [np.zeros((0, 3))]
        offset = first_block * BLOCK_TICKS
        return np.concatenate(blocks)[first_tick - offset : n_ticks - offset]

    def _draws(self, block_index: int) -> np.ndarray:
        rng = np.random.default_rng([self.spec.seed, block_index])
        return rng.standard_normal((BLOCK_TICKS, 3)) * self._sigma
