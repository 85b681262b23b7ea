"""What the safety checks cost: a message's tag, and the plant's supervision of commands.

- **Tag** (rt_target.transport.wire): every message is tagged by its sender with keyed BLAKE2b and
  verified by each receiver. Timed per call, for each kind of message the run sends:
  encoding with and without the tag (the tag's cost is the difference, taken in each
  repeat), and decoding with verification.
- **Supervision** (plant_node/supervision.py): at every MPC effective tick the real-time
  plant passes the command through `PlantTask.supervise` (finite, within the stops; who
  flies); per tick the compiled tick checks the state for a departure in C. The first is
  timed per call; the second as the compiled tick's cost against the same tick before the
  check existed cannot be had in one build, so its bound is the whole tick's cost (§ 3).
"""

from __future__ import annotations

import hashlib

import numpy as np

from rt_target.apps.bench.timing import call_stats_us, spread, spread_of, time_calls
from rt_target.transport.credentials import node_key
from rt_target.core.linear_model import LinearModel
from rt_target.core.signals import DmdcFrame, ModelUpdate, MpcCommand, MpcSample
from rt_target.transport.wire import KIND_COMMAND, KIND_FRAME, KIND_MODEL, KIND_SAMPLE, decode, encode_command, encode_frame
from rt_target.transport.wire import encode_model, encode_sample

KEY = node_key(b"\x01" * 32, "bench")


def messages() -> dict:
    """(encode(key), kind) of one message of each kind, as a run sends them."""
    sample = MpcSample(49_990, 2, (0.01, -0.2, 0.03, 0.4), (0.001, -0.002), 0.5236, 0.0)
    command = MpcCommand(4999, 50_000, (-0.1, 0.05), False, "Solved")
    frame = DmdcFrame(25_000, 0, np.linspace(0.0, 1.0, 600).reshape(100, 6))
    update = ModelUpdate(250, 25_100, LinearModel(np.eye(4) * 0.9, np.ones((4, 2)), 0.1), {"mode_error_pct": {"roll": 1.0}})
    return {
        "sample": (lambda key: encode_sample(sample, key), KIND_SAMPLE),
        "command": (lambda key: encode_command(command, key), KIND_COMMAND),
        "frame": (lambda key: encode_frame(frame, key), KIND_FRAME),
        "model": (lambda key: encode_model(update, key), KIND_MODEL),
    }


def tag_repeat(budget_s: float) -> dict:
    out = {}
    for name, (encode, kind) in messages().items():
        data = encode(KEY)
        body = data[:-16]
        out[name] = {
            "bytes": len(data),
            "tag": call_stats_us(time_calls(lambda: hashlib.blake2b(body, key=KEY, digest_size=16).digest(), budget_s)),
            "encode": call_stats_us(time_calls(lambda: encode(KEY), budget_s)),
            "decode": call_stats_us(time_calls(lambda: decode(data, kind, KEY), budget_s)),
        }
    return out


def supervision_repeat(budget_s: float) -> dict:
    from plant_node.task import PlantTask
    from rt_target.config.scenario import load_scenario

    scenario = load_scenario()
    task = PlantTask(scenario)
    state = task.supervisor.initial_state()
    tick = scenario.control_start_tick
    good = (0.05, -0.02)
    supervise = call_stats_us(time_calls(lambda: task.supervise(state, tick, good), budget_s))
    x = (0.01, 0.2, -0.01, 0.3) + (0.0,) * 12
    departure = call_stats_us(time_calls(lambda: task.supervisor.departure(x), budget_s))
    return {"supervise_per_mpc_tick": supervise, "departure_check_python": departure,
            "mpc_period_ticks": scenario.period_ticks(scenario.controller)}  # fmt: skip


def run(repeats: int, budget_s: float, progress=None) -> dict:
    tags, supervision = [], []
    for r in range(repeats):
        if progress:
            progress(f"message tags and the plant's checks: repeat {r + 1}/{repeats}")
        tags.append(tag_repeat(budget_s))
        supervision.append(supervision_repeat(budget_s))
    kinds = list(tags[0])
    return {
        "tag": {kind: {"bytes": tags[0][kind]["bytes"],
                       **{what: spread_of(tags, kind, what, "median") for what in ("tag", "encode", "decode")}}
                for kind in kinds},  # fmt: skip
        "supervision": {
            "supervise_per_mpc_tick_us": spread_of(supervision, "supervise_per_mpc_tick", "median"),
            "supervise_per_plant_tick_us": spread(
                [s["supervise_per_mpc_tick"]["median"] / s["mpc_period_ticks"] for s in supervision]),
            "departure_check_python_us": spread_of(supervision, "departure_check_python", "median"),
        },
    }
