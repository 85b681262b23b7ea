"""The real-time node's timer of a task's timed phases (rt_target.core.phases).

Per step and phase it keeps the first start, the last end and the total time inside
(CLOCK_MONOTONIC, ns): a task stepping on several frames in one release runs its phase
once per frame. A step that never entered the phase keeps 0s. Entering and leaving cost
about a microsecond together (two monotonic_ns reads and four array stores).
"""

from __future__ import annotations

import time

import numpy as np


class _Span:
    __slots__ = ("timer", "start", "end", "total", "entered")

    def __init__(self, timer: "PhaseTimer", n_steps: int):
        self.timer = timer
        self.start = np.zeros(n_steps, dtype=np.int64)
        self.end = np.zeros(n_steps, dtype=np.int64)
        self.total = np.zeros(n_steps, dtype=np.int64)
        self.entered = 0

    def __enter__(self):
        self.entered = time.monotonic_ns()
        return self

    def __exit__(self, *exc) -> bool:
        now = time.monotonic_ns()
        step = self.timer.step
        if step is not None:
            if self.start[step] == 0:
                self.start[step] = self.entered
            self.end[step] = now
            self.total[step] += now - self.entered
        return False


class PhaseTimer:
    """`timer(phase)` is the context manager of that phase; `step` the loop step it books
    into (None: book nothing, as during a rehearsal of the step before the release)."""

    def __init__(self, phases: tuple[str, ...], n_steps: int):
        self.phases = tuple(phases)
        self._spans = {phase: _Span(self, n_steps) for phase in self.phases}
        self.step: int | None = None

    def __call__(self, phase: str) -> _Span:
        return self._spans[phase]

    def columns(self, a: int, b: int) -> list[np.ndarray]:
        """Steps [a, b) of each phase's start, end and total, in records.task_columns order."""
        out = []
        for phase in self.phases:
            span = self._spans[phase]
            out += [span.start[a:b], span.end[a:b], span.total[a:b]]
        return out

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """For the node's .npz: phase_<name>_start_ns, _end_ns, _total_ns of its first n steps."""
        out = {}
        for phase, span in self._spans.items():
            out.update({f"phase_{phase}_start_ns": span.start[:n], f"phase_{phase}_end_ns": span.end[:n],
                        f"phase_{phase}_total_ns": span.total[:n]})  # fmt: skip
        return out
