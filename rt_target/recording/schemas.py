"""The MCAP channels of a recording: topics, JSON schemas, and row-to-JSON encoders.

Every channel is JSON with a jsonschema, which Foxglove decodes and any reader can
check with nothing but the `mcap` and `json` libraries. Angles are in radians, times in
nanoseconds (CLOCK_MONOTONIC of the run, shared by every node) or seconds of
simulated time (`t_s` = tick x plant period).

Message times: `log_time` is the step's release on the wall clock (the run's
CLOCK_MONOTONIC t0 mapped to the epoch), so a replay keeps the original timing;
`publish_time` is when the step's work ended.

JSON is built with %-templates (floats by repr, which round-trips exactly): about
4 us a message, against 25 us for json.dumps, and the recorder writes two messages per
plant tick.
"""

from __future__ import annotations

import json

import numpy as np

PHASE_NAMES = ("training", "validation", "control")


def _object(properties: dict, required=None) -> dict:
    return {"type": "object", "properties": properties, "required": list(required or properties)}


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_BOOL = {"type": "boolean"}


def _numbers(*names) -> dict:
    return _object({n: _NUM for n in names})


SCHEMAS = {
    "rt_target.PlantTick": _object({
        "tick": _INT, "t_s": _NUM, "phase": {"type": "string", "enum": list(PHASE_NAMES)},
        "state": _numbers("beta", "p", "r", "phi"),
        "deflection": _numbers("da", "da_rate", "dr", "dr_rate"),
        "measurement": _numbers("beta", "p", "r", "phi", "da", "dr"),
        "command": _object({"da": _NUM, "dr": _NUM, "from_mpc": _BOOL}),
        "reference": _numbers("p_com", "beta_com"),
    }),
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

CHANNELS = {
    "/plant/tick": "rt_target.PlantTick",
    "/plant/timing": "rt_target.TaskTiming",
    "/mpc/timing": "rt_target.TaskTiming",
    "/dmdc/timing": "rt_target.TaskTiming",
    "/mpc/command": "rt_target.MpcCommand",
    "/dmdc/model": "rt_target.Model",
    "/events": "rt_target.Event",
}

_PLANT = (
    '{"tick":%d,"t_s":%.3f,"phase":"%s",'
    '"state":{"beta":%r,"p":%r,"r":%r,"phi":%r},'
    '"deflection":{"da":%r,"da_rate":%r,"dr":%r,"dr_rate":%r},'
    '"measurement":{"beta":%r,"p":%r,"r":%r,"phi":%r,"da":%r,"dr":%r},'
    '"command":{"da":%r,"dr":%r,"from_mpc":%s},'
    '"reference":{"p_com":%r,"beta_com":%r}}'
)
_TIMING = (
    '{"task":"%s","step":%d,"tick":%d,"release_ns":%d,"wake_ns":%d,"start_ns":%d,"end_ns":%d,'
    '"latency_us":%.3f,"tet_us":%.3f,"input_wait_us":%.3f,"missed":%s}'
)
_COMMAND = '{"step":%d,"read_tick":%d,"effective_tick":%d,"da":%r,"dr":%r,"fallback":%s}'
_TF = ("false", "true")


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(a)) for a in arrays)


def plant_tick_messages(rows: dict, dt_s: float) -> list[bytes]:
    """One /plant/tick message per tick of a plant record batch (columns, rt_target.runtime.records)."""
    if not _finite(rows["state"], rows["measurement"], rows["command"], rows["reference"]):
        return [_plant_tick_slow({k: v[i] for k, v in rows.items()}, dt_s) for i in range(len(rows["step"]))]
    out = []
    for tick, phase, applied, s, m, c, ref in zip(
        rows["step"].tolist(), rows["phase"].tolist(), rows["mpc_applied"].tolist(), rows["state"].tolist(),
        rows["measurement"].tolist(), rows["command"].tolist(), rows["reference"].tolist(),
    ):  # fmt: skip
        out.append((_PLANT % (
            tick, tick * dt_s, PHASE_NAMES[phase], s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7],
            *m, c[0], c[1], _TF[applied], ref[0], ref[1],
        )).encode())  # fmt: skip
    return out


def _plant_tick_slow(row, dt_s: float) -> bytes:
    """The same message through json.dumps, with non-finite numbers as null (valid JSON)."""

    def num(x):
        x = float(x)
        return x if np.isfinite(x) else None

    s, m, c, ref = row["state"], row["measurement"], row["command"], row["reference"]
    return json.dumps({
        "tick": int(row["step"]), "t_s": int(row["step"]) * dt_s, "phase": PHASE_NAMES[int(row["phase"])],
        "state": dict(zip(("beta", "p", "r", "phi"), map(num, s[:4]))),
        "deflection": dict(zip(("da", "da_rate", "dr", "dr_rate"), map(num, s[4:8]))),
        "measurement": dict(zip(("beta", "p", "r", "phi", "da", "dr"), map(num, m))),
        "command": {"da": num(c[0]), "dr": num(c[1]), "from_mpc": bool(row["mpc_applied"])},
        "reference": {"p_com": num(ref[0]), "beta_com": num(ref[1])},
    }).encode()  # fmt: skip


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


def command_messages(rows: dict, period_ticks: int) -> list[tuple[int, bytes]]:
    out = []
    for i, step, has, cmd, fallback in zip(
        range(len(rows["step"])), rows["step"].tolist(), rows["has_command"].tolist(),
        rows["command"].tolist(), rows["fallback"].tolist(),
    ):  # fmt: skip
        if has:
            read_tick = step * period_ticks
            out.append((i, (_COMMAND % (step, read_tick, read_tick + period_ticks, cmd[0], cmd[1], _TF[fallback])).encode()))
    return out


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
