"""An event as a line a person reads, for every viewer's log (Rerun's text log, Foxglove's
Log panel): who, what, its figures to 4 significant digits, tables as JSON, and whether
it is a warning."""

from __future__ import annotations

import json

_WARN_KINDS = {"qp_fallback", "gap", "node_failed", "task_failed", "killed", "dropped_message", "identification_refused",
               "stop_requested", "rejected_command", "reversion", "departure", "recorder_lost"}  # fmt: skip
_WARN_PREFIXES = ("missing_", "late_")  # an input that did not come, or came late
_NOT_DETAIL = ("node", "kind", "tick", "t_s", "event")


def warns(kind: str) -> bool:
    """An event a user should look at: a miss, a fallback, a loss, a failure."""
    return kind in _WARN_KINDS or kind.startswith(_WARN_PREFIXES) or kind.endswith("_late")


def event_kind(event: dict) -> str:
    return str(event.get("kind", event.get("event", "note")))


def event_line(event: dict) -> str:
    """'node: kind (key=value, ...) at tick N'."""
    node = event.get("node", "launcher")
    tick = int(event.get("tick", -1))
    detail = ", ".join(f"{k}={readable(v)}" for k, v in event.items() if k not in _NOT_DETAIL)
    return f"{node}: {event_kind(event)}" + (f" ({detail})" if detail else "") + (f" at tick {tick}" if tick >= 0 else "")


def readable(value) -> str:
    """An event's detail as a person reads it: 4 significant digits, tables as JSON."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(_rounded(value), default=str)
    return str(value)


def _rounded(o):
    if isinstance(o, float):
        return float(f"{o:.4g}")
    if isinstance(o, dict):
        return {k: _rounded(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_rounded(v) for v in o]
    return o
