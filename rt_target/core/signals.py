"""The signals the tasks exchange, identical in the lockstep engine and on the wire.

"sample"   `MpcSample`    the clock task's row at a reader's release (tick j*N)
"command"  `MpcCommand`   a controller's command, acting at tick (j+1)*N
"frame"    `DmdcFrame`    the clock task's rows of (j*N - N, j*N], at a reader's release
"model"    `ModelUpdate`  an identifier's model, taken at the first reader release >= its effective tick
(Semantics: rt_target/core/rate_transition.py; the byte layouts: rt_target/transport/wire.py.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rt_target.core.linear_model import LinearModel

MEASUREMENT_CHANNELS = ("beta", "p", "r", "phi", "da", "dr")


class MpcSample(NamedTuple):
    tick: int
    phase: int  # 0 training, 1 validation, 2 control
    y: tuple[float, float, float, float]  # measured [beta, p, r, phi], rad, rad/s
    applied_command: tuple[float, float]  # u in effect at `tick`, rad
    p_com: float  # rad/s
    beta_com: float  # rad


class MpcCommand(NamedTuple):
    step: int
    effective_tick: int
    command: tuple[float, float]  # [da_cmd, dr_cmd], rad
    fallback: bool = False  # True when the QP failed and the last command was held
    solve_status: str = "solved"


class DmdcFrame(NamedTuple):
    tick: int
    phase: int
    rows: np.ndarray  # (n, 6) measurements of ticks (tick - n, tick], MEASUREMENT_CHANNELS order


class ModelUpdate(NamedTuple):
    step: int
    effective_tick: int
    model: LinearModel  # discrete, dt_s = the DMDc sample period
    report: dict  # JSON-ready identification figures


# The type of each signal's messages: what a task's step returns for an output of it.
SIGNAL_TYPES = {"sample": MpcSample, "frame": DmdcFrame, "command": MpcCommand, "model": ModelUpdate}


def due_value(message):
    """What the clock task takes of a message due at its tick: a command's deflections."""
    return message.command
