"""Replaying recorded 1 kHz measurement rows through a DMDc task, frame by frame, exactly
as the engine hands them over (a MockNode in dora's sense: no transport)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from rt_target.core.rate_transition import MeasurementFrame
from rt_target.core.signals import DmdcFrame, ModelUpdate


def frames(rows: np.ndarray, period_ticks: int, phases: np.ndarray | None = None) -> Iterator[DmdcFrame]:
    """The DmdcFrames of rows[k] = measurement of tick k, one per release tick i*period_ticks."""
    rows = np.asarray(rows, dtype=float)
    framer = MeasurementFrame(period_ticks, rows.shape[1])
    for k, row in enumerate(rows):
        frame = framer.push(k, row)
        if frame is not None:
            yield DmdcFrame(k, int(phases[k]) if phases is not None else 0, frame)


def replay(task, rows: np.ndarray, phases: np.ndarray | None = None):
    """Run `task` over every frame of `rows`; returns (final state, list of ModelUpdates)."""
    state = task.initial_state()
    updates: list[ModelUpdate] = []
    for frame in frames(rows, task.period_ticks, phases):
        state, update = task.take_frame(state, frame)
        if update is not None:
            updates.append(update)
    return state, updates
