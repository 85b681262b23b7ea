"""Deterministic rate transitions between the clock task (the plant, every tick) and the
slower tasks, and between slower tasks: the only place that computes which tick a task
reads and when its outputs take effect. The lockstep engine and the real-time runtime
both use it.

- Step j of a task with period N ticks is released at tick j*N (`RateTransition`).
- It reads the clock task's sample of tick j*N: the measurement taken from the state
  before the clock task advances it (fast-to-slow: sample and hold at the release), or
  the frame of the rows of ticks (j*N - N, j*N] (`MeasurementFrame`).
- Its outputs take effect at tick (j+1)*N, one of its periods later (slow-to-fast: a unit
  delay, as Simulink's deterministic rate-transition block makes it). The clock task
  takes a command at exactly its effective tick and holds it until the next one; one that
  has not arrived by then is a miss, the previous one held and the late one never
  applied out of turn.
- A slower reader of another slow task's output (the MPC of the DMDc's model) takes the
  newest one effective at or before its release (`LatestInput`). One that arrives after a
  release with its trigger already went by is still taken, at the next such release, and
  counted late.

Example with N = 10: the MPC step released at tick 49990 reads y_49990, and its command
drives the plant over ticks 50000..50009.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rt_target.core.task import Release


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

    def release(self, step: int) -> Release:
        return Release(step, self.read_tick(step), self.effective_tick(step))

    def release_at(self, tick: int) -> Release:
        """The release of the step that reads `tick` (a release tick)."""
        return self.release(self.step_of(tick))

    def steps_in(self, n_ticks: int) -> int:
        """How many steps are released within ticks [0, n_ticks)."""
        return -(-n_ticks // self.period_ticks)


class MeasurementFrame:
    """The fast-to-slow frame: the rows of the last N ticks, handed over at each release.

    A slow task that needs more than the instantaneous sample (the DMDc's averaged inputs,
    for one) receives the rows of ticks (jN - N, jN] with its release jN; the frame of
    step 0 holds tick 0 alone.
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

    @staticmethod
    def window(tick: int, period_ticks: int) -> tuple[int, int]:
        """[first, last + 1) of the ticks the frame of release `tick` holds."""
        return max(0, tick - period_ticks + 1), tick + 1


class LatestInput:
    """Which step of a reader takes a slower task's output (a model), and whether it came late.

    An output is due at its effective tick: the reader's step released there takes it. If
    that step has no trigger it does not step, so the output waits for the next step that
    does. If the output arrives after a step with its trigger already went by at or past
    its effective tick (the writer or the transport was held up), the next such step
    takes it all the same, since a newer model is still worth having, and it is counted
    late: from its effective tick on, the reader is no longer the lockstep simulation's.
    """

    def __init__(self):
        self._pending: list = []  # arrived, not yet due (in arrival order)
        self._waiting = None  # the newest one due, not yet taken
        self._last_stepped_tick = -1  # read tick of the last step that ran

    def offer(self, message) -> None:
        """An output that arrived (it carries its `effective_tick`)."""
        self._pending.append(message)

    def due_by(self, tick: int) -> None:
        """Make every pending output effective at or before `tick` due; the newest wins."""
        due = [m for m in self._pending if m.effective_tick <= tick]
        if due:
            self._pending = [m for m in self._pending if m.effective_tick > tick]
            self._waiting = max(due, key=lambda m: m.effective_tick)

    def take(self, read_tick: int):
        """(output or None, late) for a step that has its trigger and steps the reader."""
        self.due_by(read_tick)
        message, self._waiting = self._waiting, None
        late = message is not None and self._last_stepped_tick >= message.effective_tick
        self._last_stepped_tick = read_tick
        return message, late

    @property
    def pending(self) -> tuple:
        return tuple(self._pending) + ((self._waiting,) if self._waiting is not None else ())


class DueInput:
    """The clock task's input from a slower task: the value due at exactly each tick."""

    def __init__(self):
        self._due: dict[int, object] = {}

    def offer(self, effective_tick: int, value) -> None:
        self._due[effective_tick] = value

    def take(self, tick: int):
        return self._due.pop(tick, None)

    def next_after(self, tick: int) -> int | None:
        """The first tick after `tick` a value is due at, None if none is."""
        return min((t for t in self._due if t > tick), default=None)

    @property
    def pending(self) -> tuple:
        return tuple(self._due.items())
