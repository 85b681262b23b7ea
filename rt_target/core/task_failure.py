"""A task's step that failed, told in one line by both schedulers: which task, which step
and tick, what went wrong, and where in the task's own code.

`stepped` is how a scheduler calls a task's `step`: an exception raised in it, or outputs
that are not what the task declared (a bare tuple where a command is a `MpcCommand`), end
in `TaskFailed`, whose message is that line. The traceback is a bug's story, the task's
author's to read: `TaskFailed.details` keeps it for a log.
"""

from __future__ import annotations

import inspect
import sysconfig
import traceback
from collections.abc import Mapping
from pathlib import Path

from rt_target.core.signals import SIGNAL_TYPES

# Python's own library and the installed packages: a failure inside them is told at the
# line of the task's code that called them.
_NOT_THE_TASKS = tuple(str(Path(sysconfig.get_paths()[k]).resolve()) for k in ("stdlib", "purelib", "platlib"))


class TaskFailed(Exception):
    """A task's step raised, or returned what it cannot (`what`), at `where` (file:line)."""

    def __init__(self, task: str, step: int, tick: int, what: str, where: str = "", details: str = ""):
        super().__init__(task, step, tick, what, where)
        self.task, self.step, self.tick, self.what, self.where, self.details = task, step, tick, what, where, details

    def __str__(self) -> str:
        when = f"at step {self.step} (tick {self.tick})" if self.step is not None else "in its report"
        return f"task {self.task} failed {when}: {self.what}" + (f", at {self.where}" if self.where else "")


def stepped(task, name: str, state, inputs: Mapping):
    """(state, outputs) of `task.step(state, inputs)`, or TaskFailed naming task `name`."""
    try:
        result = task.step(state, inputs)
    except Exception as exc:  # noqa: BLE001 - whatever a task's code raises, one line names it
        release = inputs["release"]
        raise TaskFailed(name, release.step, release.tick, f"{type(exc).__name__}: {exc}", _where_raised(exc),
                         "".join(traceback.format_exception(exc))) from None  # fmt: skip
    # The usual step, checked in a few comparisons (a reader at the clock's rate steps 70 000
    # times in a default flight): a pair whose outputs are each None or of their signal's type.
    if type(result) is tuple and len(result) == 2 and type(result[1]) is dict:
        kinds = _kinds(task)
        for out, value in result[1].items():
            if value is not None and type(value) is not kinds.get(out):
                break
        else:
            return result
    what = _wrong_result(task, result)
    if what:
        release = inputs["release"]
        raise TaskFailed(name, release.step, release.tick, what, _where_defined(task))
    return result


def _kinds(task) -> dict:
    """Output name -> the type of its messages (an output without one is checked the long way)."""
    kinds = getattr(task, "_output_types", None)
    if kinds is None or kinds[0] is not task.outputs:
        kinds = (task.outputs, {out: SIGNAL_TYPES.get(signal) for out, signal in task.outputs.items()})
        try:
            task._output_types = kinds
        except AttributeError:  # a task with __slots__: no cache, the same answer
            pass
    return kinds[1]


def reported(task, name: str, state):
    """`task.report(state)`, or TaskFailed naming task `name`."""
    try:
        return task.report(state)
    except Exception as exc:  # noqa: BLE001 - the task's own code
        raise TaskFailed(name, None, None, f"{type(exc).__name__}: {exc}", _where_raised(exc),
                         "".join(traceback.format_exception(exc))) from None  # fmt: skip


def clock_failed(name: str, tick: int, exc: Exception) -> TaskFailed:
    """The clock task's step (a tick) that raised."""
    return TaskFailed(name, tick, tick, f"{type(exc).__name__}: {exc}", _where_raised(exc),
                      "".join(traceback.format_exception(exc)))  # fmt: skip


def _wrong_result(task, result) -> str | None:
    """What is wrong with what a step returned, None if nothing is."""
    if not (isinstance(result, tuple) and len(result) == 2):
        return f"its step returned {_shown(result)}; a step returns (state, outputs)"
    outputs = result[1]
    if not isinstance(outputs, Mapping):
        return f"its step returned outputs {_shown(outputs)}; outputs are a dict of output name -> value"
    declared = task.outputs
    for out, value in outputs.items():
        if out == "events":
            continue
        if out not in declared:
            return (f"its step returned an output {out!r} it does not declare "
                    f"(its outputs: {', '.join(declared) or 'none'})")  # fmt: skip
        kind = SIGNAL_TYPES.get(declared[out])
        if value is not None and kind is not None and not isinstance(value, kind):
            return (f"its step returned {out} = {_shown(value)} (a {type(value).__name__}); {declared[out]} outputs are "
                    f"rt_target.core.signals.{kind.__name__} (or None)")  # fmt: skip
    return None


def _shown(value, most: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= most else text[: most - 3] + "..."


def _where_raised(exc: Exception) -> str:
    """file:line (in function) of the innermost frame of the traceback in the task's own
    code, not Python's library or an installed package's."""
    frames = traceback.extract_tb(exc.__traceback__)[1:]  # the first is the call here
    own = [f for f in frames if not str(Path(f.filename).resolve()).startswith(_NOT_THE_TASKS)]
    frame = (own or frames or [None])[-1]
    return "" if frame is None else f"{frame.filename}:{frame.lineno} (in {frame.name})"


def _where_defined(task) -> str:
    """file:line of the task's step, for what it returned."""
    try:
        step = type(task).step
        return f"{inspect.getsourcefile(step)}:{inspect.getsourcelines(step)[1]} (its step)"
    except (TypeError, OSError):
        return ""
