"""The MCAP channels of a recording: topics, JSON schemas, and row-to-JSON encoders.

Every channel is JSON with a jsonschema, which Foxglove decodes and any reader can
check with nothing but the `mcap` and `json` libraries. Angles are in radians, times in
nanoseconds (CLOCK_MONOTONIC of the run, shared by every node) or seconds of
simulated time (`t_s` = tick x the clock task's period). The clock task's ticks have
the schema its class declares (`tick_schema`, `tick_messages`).

Message times: `log_time` is the step's release on the wall clock (the run's
CLOCK_MONOTONIC t0 mapped to the epoch), so a replay keeps the original timing;
`publish_time` is when the step's work ended (for an output: when it was sent).

JSON is built with %-templates (floats by repr, which round-trips exactly): about
4 us a message, against 25 us for json.dumps, and the recorder writes two messages per
clock tick.
"""

from __future__ import annotations

import json

import numpy as np



def _object(properties: dict, required=None) -> dict:
    return {"type": "object", "properties": properties, "required": list(required or properties)}


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_BOOL = {"type": "boolean"}


def _numbers(*names) -> dict:
    return _object({n: _NUM for n in names})


SCHEMAS = {
    "rt_target.TaskTiming": _object({
        "task": {"type": "string"}, "step": _INT, "tick": _INT,
        "release_ns": _INT, "wake_ns": _INT, "start_ns": _INT, "end_ns": _INT,
        "latency_us": _NUM, "tet_us": _NUM, "input_wait_us": _NUM, "missed": _BOOL,
    }),
    "rt_target.MpcCommand": _object({
        "step": _INT, "read_tick": _INT, "effective_tick": _INT, "da": _NUM, "dr": _NUM,
        "fallback": _BOOL,
    }),
    "rt_target.Model": _object({
        "step": _INT, "effective_tick": _INT, "dt_s": _NUM,
        "A_d": {"type": "array", "items": {"type": "array", "items": _NUM}},
        "B_d": {"type": "array", "items": {"type": "array", "items": _NUM}},
        "report": {"type": "object"},
    }),
    "rt_target.Event": _object(
        {"node": {"type": "string"}, "kind": {"type": "string"}, "tick": _INT, "t_s": _NUM},
    ),
}  # fmt: skip

def channels(clock: str, clock_schema: str, tasks: list[str], outputs: dict[str, dict[str, str]]) -> dict[str, str]:
    """topic -> schema name of a run's recording: the clock task's ticks, every task's timing
    and outputs (`outputs`: task -> output name -> signal), the events."""
    out = {f"/{clock}/tick": clock_schema}
    out.update({f"/{task}/timing": "rt_target.TaskTiming" for task in tasks})
    for task, outs in outputs.items():
        for signal in outs.values():
            if signal in OUTPUT_SCHEMAS:
                out[f"/{task}/{signal}"] = OUTPUT_SCHEMAS[signal]
    out["/events"] = "rt_target.Event"
    return out


OUTPUT_SCHEMAS = {"command": "rt_target.MpcCommand", "model": "rt_target.Model"}

_TIMING = (
    '{"task":"%s","step":%d,"tick":%d,"release_ns":%d,"wake_ns":%d,"start_ns":%d,"end_ns":%d,'
    '"latency_us":%.3f,"tet_us":%.3f,"input_wait_us":%.3f,"missed":%s}'
)
_COMMAND = '{"step":%d,"read_tick":%d,"effective_tick":%d,"da":%r,"dr":%r,"fallback":%s}'
_TF = ("false", "true")


def timing_messages(task: str, rows: dict, period_ns: int, tick_of_step: int) -> list[tuple[int, bytes]]:
    """(row index, /<task>/timing message) for every step of the batch that ran."""
    n = len(rows["step"])
    ran = rows["ran"] if "ran" in rows else np.ones(n, dtype=bool)
    out = []
    for i, step, rel, wake, start, end, did in zip(
        range(n), rows["step"].tolist(), rows["release_ns"].tolist(), rows["wake_ns"].tolist(),
        rows["start_ns"].tolist(), rows["end_ns"].tolist(), ran.tolist(),
    ):  # fmt: skip
        if not did:
            continue
        out.append((i, (_TIMING % (
            task, step, step * tick_of_step, rel, wake, start, end, (wake - rel) / 1e3, (end - start) / 1e3,
            (start - wake) / 1e3, _TF[end > rel + period_ns],
        )).encode()))  # fmt: skip
    return out


def command_message(command, period_ticks: int) -> bytes:
    """A controller's command, with the tick it read (one period before it acts)."""
    return (_COMMAND % (command.step, command.effective_tick - period_ticks, command.effective_tick,
                        command.command[0], command.command[1], _TF[bool(command.fallback)])).encode()  # fmt: skip


def model_message(update) -> bytes:
    return json.dumps({
        "step": update.step, "effective_tick": update.effective_tick, "dt_s": update.model.dt_s,
        "A_d": update.model.A.tolist(), "B_d": update.model.B.tolist(), "report": update.report,
    }).encode()  # fmt: skip


def event_message(event: dict, dt_s: float, t_s: float | None = None) -> bytes:
    """An event at a plant tick, or (tick -1: a launcher event) at run time `t_s` from t0."""
    tick = int(event.get("tick", -1))
    when = tick * dt_s if tick >= 0 or t_s is None else t_s
    return json.dumps({"node": "launcher", "kind": "note", **event, "tick": tick, "t_s": when}).encode()
