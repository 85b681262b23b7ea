"""Byte layout of the messages the nodes exchange over zenoh.

Every message starts with the same 20-byte header, little-endian:
  u16 schema_version, u16 kind, i64 tick, i64 sender_time_ns (CLOCK_MONOTONIC)
followed by a payload whose layout the kind fixes (below). Fixed binary layouts keep
encoding and decoding to a few microseconds, which matters in the 1 kHz plant. A message
with another schema version, an unknown kind or a wrong length raises `WireError`; the
receiver drops and counts it and never applies it.
"""

from __future__ import annotations

import json
import struct
import time
from typing import NamedTuple

import numpy as np

from rt_target.linear_model import LinearModel
from rt_target.signals import DmdcFrame, ModelUpdate, MpcCommand, MpcSample

SCHEMA_VERSION = 1

HEADER = struct.Struct("<HHqq")
KIND_SAMPLE, KIND_COMMAND, KIND_FRAME, KIND_MODEL, KIND_RECORD, KIND_EVENT = 1, 2, 3, 4, 5, 6
KIND_NAMES = {KIND_SAMPLE: "sample", KIND_COMMAND: "command", KIND_FRAME: "frame", KIND_MODEL: "model",
              KIND_RECORD: "record", KIND_EVENT: "event"}  # fmt: skip

_SAMPLE = struct.Struct("<B8d")  # phase, y(4), applied command(2), p_com, beta_com
_COMMAND = struct.Struct("<qq2dB")  # step, effective tick, command(2), fallback; then status text
_FRAME = struct.Struct("<BI")  # phase, rows; then rows x 6 float64
_MODEL = struct.Struct("<qq")  # step, effective tick; then JSON


class WireError(ValueError):
    """A message that must not be applied: wrong schema version, unknown kind, bad length."""


class Header(NamedTuple):
    schema_version: int
    kind: int
    tick: int
    sender_time_ns: int


def _header(kind: int, tick: int) -> bytes:
    return HEADER.pack(SCHEMA_VERSION, kind, tick, time.monotonic_ns())


def encode_sample(s: MpcSample) -> bytes:
    return _header(KIND_SAMPLE, s.tick) + _SAMPLE.pack(s.phase, *s.y, *s.applied_command, s.p_com, s.beta_com)


def encode_command(c: MpcCommand) -> bytes:
    return (
        _header(KIND_COMMAND, c.effective_tick)
        + _COMMAND.pack(c.step, c.effective_tick, c.command[0], c.command[1], c.fallback)
        + c.solve_status.encode()
    )


def encode_frame(f: DmdcFrame) -> bytes:
    rows = np.ascontiguousarray(f.rows, dtype="<f8")
    return _header(KIND_FRAME, f.tick) + _FRAME.pack(f.phase, rows.shape[0]) + rows.tobytes()


def encode_model(u: ModelUpdate) -> bytes:
    body = json.dumps({"model": u.model.to_dict(), "report": u.report}).encode()
    return _header(KIND_MODEL, u.effective_tick) + _MODEL.pack(u.step, u.effective_tick) + body


def encode_record(tick: int, payload: bytes) -> bytes:
    """A recording batch (layout owned by rt_target.recording.records)."""
    return _header(KIND_RECORD, tick) + payload


def encode_event(tick: int, event: dict) -> bytes:
    """Something worth a line in the recording: a miss, a fallback, a model, a failure."""
    return _header(KIND_EVENT, tick) + json.dumps(event).encode()


def decode_header(data: bytes) -> Header:
    if len(data) < HEADER.size:
        raise WireError(f"message of {len(data)} bytes is shorter than the {HEADER.size}-byte header")
    header = Header(*HEADER.unpack_from(data))
    if header.schema_version != SCHEMA_VERSION:
        raise WireError(f"schema version {header.schema_version}, expected {SCHEMA_VERSION}")
    if header.kind not in KIND_NAMES:
        raise WireError(f"unknown message kind {header.kind}")
    return header


def decode(data: bytes, expected_kind: int):
    """(header, message) for a message of `expected_kind`; WireError otherwise."""
    header = decode_header(data)
    if header.kind != expected_kind:
        raise WireError(f"kind {KIND_NAMES[header.kind]} on a {KIND_NAMES[expected_kind]} topic")
    body = memoryview(data)[HEADER.size :]
    try:
        if header.kind == KIND_SAMPLE:
            v = _SAMPLE.unpack(body)
            return header, MpcSample(header.tick, v[0], v[1:5], v[5:7], v[7], v[8])
        if header.kind == KIND_COMMAND:
            step, effective, da, dr, fallback = _COMMAND.unpack_from(body)
            status = bytes(body[_COMMAND.size :]).decode()
            return header, MpcCommand(step, effective, (da, dr), bool(fallback), status)
        if header.kind == KIND_FRAME:
            phase, n = _FRAME.unpack_from(body)
            rows = np.frombuffer(body, dtype="<f8", offset=_FRAME.size).reshape(n, 6).copy()
            return header, DmdcFrame(header.tick, phase, rows)
        if header.kind == KIND_MODEL:
            step, effective = _MODEL.unpack_from(body)
            content = json.loads(bytes(body[_MODEL.size :]))
            return header, ModelUpdate(step, effective, LinearModel.from_dict(content["model"]), content["report"])
        if header.kind == KIND_EVENT:
            return header, json.loads(bytes(body))
        return header, bytes(body)
    except (struct.error, ValueError, KeyError) as exc:
        raise WireError(f"malformed {KIND_NAMES[header.kind]} message: {exc}") from None
