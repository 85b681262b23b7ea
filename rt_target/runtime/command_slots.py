"""A controller's commands for the clock task in shared memory: one slot per step, no messages.

The plant's I/O process receives each command over zenoh and writes it into the slot of
its MPC step; the plant reads the slot of an effective tick at that tick, a few loads. So
the plant's loop makes no transport call at all: draining a zenoh command in the loop
cost its tick 85 us at p50 (125 against 40 us for the other ticks, 30-minute soak of
2026-12-14), and the tick after each command was where its overruns gathered.

A slot holds the command's effective tick, its two deflections and when it was written.
The writer stores the deflections and the time, then the effective tick, which marks the
slot full (0, as the file starts, is no slot's tick: slot j's is (j + 1) * N > 0). x86-64
keeps stores in order, and loads too, so a reader that sees the tick sees the rest.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

SLOT = np.dtype([("effective_tick", "<i8"), ("command", "<f8", (2,)), ("written_ns", "<i8")])


class CommandSlots:
    """Slots for the commands of `n_steps` MPC steps, each `period_ticks` plant ticks apart."""

    def __init__(self, path: str | Path, n_steps: int, period_ticks: int, create: bool = False):
        """`create` True: the plant makes the file (zero-filled, reserved now); else map its file."""
        if create:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.posix_fallocate(fd, 0, max(1, n_steps) * SLOT.itemsize)
            finally:
                os.close(fd)
        # Plain arrays over the mapping: indexing an np.memmap runs Python code per access
        # (3.2 against 0.7 us a take, warm).
        self._map = np.memmap(path, dtype=np.uint8, mode="r+", shape=(max(1, n_steps) * SLOT.itemsize,))
        self.slots = np.ndarray((max(1, n_steps),), SLOT, buffer=self._map)
        self.n_steps, self.period_ticks = n_steps, period_ticks
        self._ticks, self._commands = self.slots["effective_tick"], self.slots["command"]
        self._written = self.slots["written_ns"]

    def slot_of(self, effective_tick: int) -> int:
        return effective_tick // self.period_ticks - 1

    # The writer's side (the plant's I/O process).
    def write(self, effective_tick: int, command, now_ns: int) -> bool:
        """Store a command due at `effective_tick`; False when no slot has that tick."""
        slot = self.slot_of(effective_tick)
        if effective_tick % self.period_ticks or not 0 <= slot < self.n_steps:
            return False
        self._commands[slot] = command
        self._written[slot] = now_ns
        self._ticks[slot] = effective_tick  # last: marks the slot full
        return True

    # The reader's side (the plant).
    def take(self, tick: int) -> tuple[float, float] | None:
        """The command due at `tick`, if it is there."""
        slot = self.slot_of(tick)
        if not 0 <= slot < self.n_steps or self._ticks[slot] != tick:
            return None
        command = self._commands[slot]
        return float(command[0]), float(command[1])

    def written_ns(self) -> np.ndarray:
        """When each slot was written (0: never)."""
        return np.array(self._written[: self.n_steps])


class CommandIntake:
    """The command the clock task applies at each of its source's effective ticks, from the slots.

    From `needed_from` on (the control phase), at each effective tick the command due then
    is taken; none there is a miss (the clock task holds the last one). A missing command
    that lands in its slot later, within LATE_WINDOW_TICKS, is counted late, and never
    applied out of turn.
    """

    LATE_WINDOW_TICKS = 1000

    def __init__(self, slots: CommandSlots, period_ticks: int, needed_from: int):
        self.slots, self.period_ticks, self.needed_from = slots, period_ticks, needed_from
        self.missing: list[int] = []
        self.late: list[int] = []
        self._unanswered: list[int] = []

    def at(self, tick: int) -> tuple[tuple[float, float] | None, list[int]]:
        """(the command due at `tick` or None, the ticks whose command was found to have come late)."""
        if tick % self.period_ticks:
            return None, []
        command = self.slots.take(tick)
        came_late = []
        if self._unanswered:
            came_late = [t for t in self._unanswered if self.slots.take(t) is not None]
            self.late += came_late
            self._unanswered = [t for t in self._unanswered
                                if t not in came_late and t > tick - self.LATE_WINDOW_TICKS]  # fmt: skip
        if command is None and tick >= self.needed_from:
            self.missing.append(tick)
            self._unanswered.append(tick)
        return command, came_late
