"""Timed phases: spans of a step's work that the real-time node measures, the task naming
them and holding no clock.

A task that wants a part of its step in the execution profile (the MPC: its QP solve)
declares `timed_phases = ("solve",)` and wraps that part in `with self.phase_timer("solve"):`.
Its `phase_timer` is `UNTIMED` unless a real-time node gives it one (the lockstep engine,
a replay and the tests never do): a context manager that does nothing. The node's timer
(rt_target.runtime.phase_timer) stamps CLOCK_MONOTONIC on entry and exit into the node's
own per-step columns, which go into the recording beside the step's timing. Nothing it
measures flows back into the task: no value the step computes, nor its state, depends on
whether it is timed, so a timed run still equals its lockstep simulation bit for bit.
"""

from __future__ import annotations


class _Nothing:
    __slots__ = ()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        return False


_NOTHING = _Nothing()


class Untimed:
    """The phase timer of a task nobody times: `with timer(name):` costs two calls and does nothing."""

    __slots__ = ()

    def __call__(self, phase: str) -> _Nothing:
        return _NOTHING


UNTIMED = Untimed()


def timed_phases(task) -> tuple[str, ...]:
    """The phases a task (or task class) declares; () for one that declares none."""
    phases = tuple(getattr(task, "timed_phases", ()) or ())
    for phase in phases:
        if not (isinstance(phase, str) and phase.isidentifier()):
            raise ValueError(f"timed_phases: {phase!r} is no name (a phase is named like a Python identifier)")
    return phases
