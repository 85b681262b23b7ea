"""Deterministic rate transitions between the 1 kHz plant and a slower task.

The semantics, which the lockstep simulator and the real-time runtime share:

- Task step j of a task with period N plant ticks is released at plant tick j*N.
- It reads the plant sample of tick j*N: the measurement y_{jN}, taken from the state
  x_{jN} before the plant advances it (fast-to-slow: sample and hold at the release).
- Its output takes effect at plant tick (j+1)*N, one task period later (slow-to-fast:
  a unit delay, as Simulink's deterministic rate-transition block makes it). Between
  effective ticks the plant holds the last output.
- An output that has not arrived by its effective tick is a miss: the plant holds the
  previous one and never applies the late one out of turn.

Example with N = 10: the MPC step released at tick 49990 reads y_49990, and its
command drives the plant over ticks 50000..50009.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RateTransition:
    period_ticks: int

    def __post_init__(self):
        if not (isinstance(self.period_ticks, int) and self.period_ticks >= 1):
            raise ValueError(f"period_ticks = {self.period_ticks!r}: must be an integer >= 1")

    def is_release(self, tick: int) -> bool:
        return tick % self.period_ticks == 0

    def step_of(self, tick: int) -> int:
        """The task step whose release is at or before `tick`."""
        return tick // self.period_ticks

    def read_tick(self, step: int) -> int:
        return step * self.period_ticks

    def effective_tick(self, step: int) -> int:
        return (step + 1) * self.period_ticks


class MeasurementFrame:
    """The fast-to-slow frame: the rows of the last N plant ticks, handed over at each release.

    A slow task that needs more than the instantaneous sample (the DMDc's averaged
    inputs, for one) receives the rows of ticks (jN - N, jN] with its release jN; the
    frame of step 0 holds tick 0 alone.
    """

    def __init__(self, period_ticks: int, width: int):
        self.period_ticks = period_ticks
        self._rows = np.zeros((period_ticks, width))
        self._count = 0

    def push(self, tick: int, row) -> np.ndarray | None:
        """Add the row of `tick`; return the frame when `tick` is a release, else None."""
        if self._count == self.period_ticks:
            raise RuntimeError(f"tick {tick}: a release was skipped; frames must be taken every release")
        self._rows[self._count] = row
        self._count += 1
        if tick % self.period_ticks:
            return None
        frame = self._rows[: self._count].copy()
        self._count = 0
        return frame
