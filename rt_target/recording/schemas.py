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

from rt_target.core.json_schema import field, obj



_object, _f = obj, field
_MATRIX = {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}
SCHEMAS = {
    "rt_target.TaskTiming": _object({
        "task": _f("string", "the task this step belongs to"),
        "step": _f("integer", "the step's index, from 0 at the run's start"),
        "tick": _f("integer", "the clock task's tick the step was released at"),
        "release_ns": _f("integer", "when the step was due to start (CLOCK_MONOTONIC of the launcher's host)", "ns"),
        "wake_ns": _f("integer", "when its thread woke", "ns"),
        "start_ns": _f("integer", "when its work started (after waiting for its input)", "ns"),
        "end_ns": _f("integer", "when its work ended", "ns"),
        "latency_us": _f("number", "release latency: wake - release", "us"),
        "tet_us": _f("number", "task execution time: end - start", "us"),
        "response_us": _f("number", "response time: end - release (a miss when over the period)", "us"),
        "input_wait_us": _f("number", "waiting for the trigger input: start - wake", "us"),
        "missed": _f("boolean", "the step ended after its next release (a deadline miss)"),
        "cpu_ns": _f("integer", "its thread's CPU time from wake-up to the end of its work (wake to end less "
                                "this: the time it was off the CPU, preempted or blocked)", "ns"),
        "involuntary_switches": _f("integer", "how often something outranked its thread since the end of the "
                                              "step before (preemptions)"),
        "phases": {"type": "object", "description": "the spans of the task's timed phases in this step (the MPC's "
                   "QP solve: \"solve\"), measured by its node; a phase the step never entered is absent",
                   "additionalProperties": _object({
                       "start_ns": _f("integer", "the phase's first entry in the step", "ns"),
                       "end_ns": _f("integer", "its last exit", "ns"),
                       "total_ns": _f("integer", "the time inside it, summed over its entries", "ns"),
                   }, description="one phase's span")},
    }, required=("task", "step", "tick", "release_ns", "wake_ns", "start_ns", "end_ns", "latency_us", "tet_us",
                 "response_us", "input_wait_us", "missed", "cpu_ns", "involuntary_switches"),
       description="One step of a task on its fixed-rate loop"),
    "rt_target.MpcCommand": _object({
        "step": _f("integer", "the controller's step that computed it"),
        "read_tick": _f("integer", "the clock task's tick whose sample it read"),
        "effective_tick": _f("integer", "the tick from which it is flown"),
        "da": _f("number", "aileron command", "rad"),
        "dr": _f("number", "rudder command", "rad"),
        "fallback": _f("boolean", "computed by the fallback law (the QP failed)"),
    }, description="A surface command from the controller"),
    "rt_target.Model": _object({
        "step": _f("integer", "the identifier's step that published it"),
        "effective_tick": _f("integer", "the tick from which the controller uses it"),
        "dt_s": _f("number", "the model's sample period", "s"),
        "A_d": {**_MATRIX, "description": "discrete state matrix, states beta p r phi"},
        "B_d": {**_MATRIX, "description": "discrete input matrix, inputs da dr"},
        "eigenvalues": _object({
            "re": {**_f("array", "real parts of A_d's eigenvalues mapped to the continuous plane (ln z / dt_s)",
                        "1/s"), "items": {"type": "number"}},
            "im": {**_f("array", "their imaginary parts", "1/s"), "items": {"type": "number"}},
        }, description="the model's eigenvalues, continuous"),
        "report": {"type": "object", "description": "the identifier's figures of this model (mode errors, fit)"},
    }, description="A linear model the identifier published"),
    "rt_target.Event": _object({
        "node": _f("string", "who reported it: a task, the recorder or the launcher"),
        "kind": _f("string", "what happened (docs/recording.md lists them)"),
        "tick": _f("integer", "the clock task's tick it happened at; -1 for none"),
        "t_s": _f("number", "when: the tick's simulated time, or the run time of a launcher event", "s"),
        "step": _f("integer", "the step of the task it concerns"),
        "source_step": _f("integer", "the step of the task that produced the input concerned"),
        "effective_tick": _f("integer", "the tick an output acts from"),
        "due_tick": _f("integer", "the tick an input was due at"),
        "phase": _f("string", "the flight phase entered: training, validation or control"),
        "why": _f("string", "the reason, in words"),
        "reason": _f("string", "the reason, in words (launcher events)"),
        "detail": _f("string", "more, in words"),
        "exit_status": _f("integer", "a node's exit status (negative: killed by that signal)"),
        "host": _f("string", "the host of the node concerned, in a run across hosts"),
        "t0_ns": _f("integer", "the run's start on the launcher's CLOCK_MONOTONIC", "ns"),
        "task": _f("string", "the task whose record batches a gap concerns"),
        "from_step": _f("integer", "the first step a gap lost"),
        "to_step": _f("integer", "the step after the last one a gap lost"),
        "mode_error_pct": {"type": "object", "description": "a model's eigenvalue error per mode [%]"},
    }, required=("node", "kind", "tick", "t_s"), description="Something that happened in the run"),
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
    '"latency_us":%.3f,"tet_us":%.3f,"response_us":%.3f,"input_wait_us":%.3f,"missed":%s,'
    '"cpu_ns":%d,"involuntary_switches":%d%s}'
)
_PHASE = '"%s":{"start_ns":%d,"end_ns":%d,"total_ns":%d}'
_COMMAND = '{"step":%d,"read_tick":%d,"effective_tick":%d,"da":%r,"dr":%r,"fallback":%s}'
_TF = ("false", "true")


def timing_messages(task: str, rows: dict, period_ns: int, tick_of_step: int,
                    phases: tuple[str, ...] = ()) -> list[tuple[int, bytes]]:  # fmt: skip
    """(row index, /<task>/timing message) for every step of the batch that ran; `phases`:
    the task's timed phases, whose columns the rows hold (records.task_columns)."""
    n = len(rows["step"])
    ran = rows["ran"] if "ran" in rows else np.ones(n, dtype=bool)
    zeros = np.zeros(n, dtype=np.int64)
    spans = [(phase, *(rows[f"phase_{phase}_{what}"].tolist() for what in ("start_ns", "end_ns", "total_ns")))
             for phase in phases]  # fmt: skip
    out = []
    for i, step, rel, wake, start, end, did, cpu, switches in zip(
        range(n), rows["step"].tolist(), rows["release_ns"].tolist(), rows["wake_ns"].tolist(),
        rows["start_ns"].tolist(), rows["end_ns"].tolist(), ran.tolist(),
        rows.get("cpu_ns", zeros).tolist(), rows.get("involuntary_switches", zeros).tolist(),
    ):  # fmt: skip
        if not did:
            continue
        timed = [_PHASE % (phase, s[i], e[i], t[i]) for phase, s, e, t in spans if s[i]]
        out.append((i, (_TIMING % (
            task, step, step * tick_of_step, rel, wake, start, end, (wake - rel) / 1e3, (end - start) / 1e3,
            (end - rel) / 1e3, (start - wake) / 1e3, _TF[end > rel + period_ns], cpu, switches,
            ',"phases":{' + ",".join(timed) + "}" if timed else "",
        )).encode()))  # fmt: skip
    return out


def command_message(command, period_ticks: int) -> bytes:
    """A controller's command, with the tick it read (one period before it acts)."""
    return (_COMMAND % (command.step, command.effective_tick - period_ticks, command.effective_tick,
                        command.command[0], command.command[1], _TF[bool(command.fallback)])).encode()  # fmt: skip


def model_message(update) -> bytes:
    eig = np.asarray(update.model.continuous_eigenvalues(), dtype=complex)
    return json.dumps({
        "step": update.step, "effective_tick": update.effective_tick, "dt_s": update.model.dt_s,
        "A_d": update.model.A.tolist(), "B_d": update.model.B.tolist(),
        "eigenvalues": {"re": eig.real.tolist(), "im": eig.imag.tolist()}, "report": update.report,
    }).encode()  # fmt: skip


def event_message(event: dict, dt_s: float, t_s: float | None = None) -> bytes:
    """An event at a plant tick, or (tick -1: a launcher event) at run time `t_s` from t0."""
    tick = int(event.get("tick", -1))
    when = tick * dt_s if tick >= 0 or t_s is None else t_s
    return json.dumps({"node": "launcher", "kind": "note", **event, "tick": tick, "t_s": when}).encode()
