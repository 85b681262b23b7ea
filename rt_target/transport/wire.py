"""Byte layout of the messages the nodes exchange over zenoh, and their authentication.

Every message is a 20-byte header, little-endian:
  u16 schema_version, u16 kind, i64 tick, i64 sender_time_ns (CLOCK_MONOTONIC)
then a payload whose layout the kind fixes (below), then a 16-byte tag: keyed BLAKE2b of
header and payload with the message key of the task that owns the key expression
(rt_target.transport.credentials). Fixed binary layouts keep encoding and decoding to a few
microseconds, which matters in the 1 kHz plant's I/O. A message with a tag that does not
verify, another schema version, an unknown kind, a wrong length or a payload that does
not parse raises `WireError`, and nothing else: the receiver drops and counts it and
never applies it.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import struct
import time
from typing import NamedTuple

import numpy as np

from rt_target.core.linear_model import LinearModel
from rt_target.core.signals import DmdcFrame, ModelUpdate, MpcCommand, MpcSample

SCHEMA_VERSION = 2  # 2: the tag

HEADER = struct.Struct("<HHqq")
TAG_BYTES = 16
KIND_SAMPLE, KIND_COMMAND, KIND_FRAME, KIND_MODEL, KIND_RECORD, KIND_EVENT = 1, 2, 3, 4, 5, 6
KIND_NAMES = {KIND_SAMPLE: "sample", KIND_COMMAND: "command", KIND_FRAME: "frame", KIND_MODEL: "model",
              KIND_RECORD: "record", KIND_EVENT: "event"}  # fmt: skip

_SAMPLE = struct.Struct("<B8d")  # phase, y(4), applied command(2), p_com, beta_com
_COMMAND = struct.Struct("<qq2dB")  # step, effective tick, command(2), fallback; then status text
_FRAME = struct.Struct("<BI")  # phase, rows; then rows x 6 float64
_MODEL = struct.Struct("<qq")  # step, effective tick; then JSON


class WireError(ValueError):
    """A message that must not be applied; the message says why."""


class Forged(WireError):
    """A message whose tag does not verify with its owner's key."""


class Header(NamedTuple):
    schema_version: int
    kind: int
    tick: int
    sender_time_ns: int


def tag(data: bytes, key: bytes) -> bytes:
    return hashlib.blake2b(data, key=key, digest_size=TAG_BYTES).digest()


def _seal(kind: int, tick: int, payload: bytes, key: bytes) -> bytes:
    data = HEADER.pack(SCHEMA_VERSION, kind, tick, time.monotonic_ns()) + payload
    return data + tag(data, key)


def encode_sample(s: MpcSample, key: bytes) -> bytes:
    return _seal(KIND_SAMPLE, s.tick, _SAMPLE.pack(s.phase, *s.y, *s.applied_command, s.p_com, s.beta_com), key)


def encode_command(c: MpcCommand, key: bytes) -> bytes:
    payload = _COMMAND.pack(c.step, c.effective_tick, c.command[0], c.command[1], c.fallback) + c.solve_status.encode()
    return _seal(KIND_COMMAND, c.effective_tick, payload, key)


def encode_frame(f: DmdcFrame, key: bytes) -> bytes:
    rows = np.ascontiguousarray(f.rows, dtype="<f8")
    return _seal(KIND_FRAME, f.tick, _FRAME.pack(f.phase, rows.shape[0]) + rows.tobytes(), key)


def encode_model(u: ModelUpdate, key: bytes) -> bytes:
    body = json.dumps({"model": u.model.to_dict(), "report": u.report}).encode()
    return _seal(KIND_MODEL, u.effective_tick, _MODEL.pack(u.step, u.effective_tick) + body, key)


def encode_record(tick: int, payload: bytes, key: bytes) -> bytes:
    """A recording batch (layout owned by rt_target.runtime.records)."""
    return _seal(KIND_RECORD, tick, payload, key)


def encode_event(tick: int, event: dict, key: bytes) -> bytes:
    """Something worth a line in the recording: a miss, a fallback, a model, a failure."""
    return _seal(KIND_EVENT, tick, json.dumps(event).encode(), key)


def decode_header(data: bytes) -> Header:
    if len(data) < HEADER.size + TAG_BYTES:
        raise WireError(f"message of {len(data)} bytes is shorter than the {HEADER.size}-byte header and its tag")
    header = Header(*HEADER.unpack_from(data))
    if header.schema_version != SCHEMA_VERSION:
        raise WireError(f"schema version {header.schema_version}, expected {SCHEMA_VERSION}")
    if header.kind not in KIND_NAMES:
        raise WireError(f"unknown message kind {header.kind}")
    return header


def verify(data: bytes, key: bytes) -> bytes:
    """The message without its tag, once the tag verifies with `key`; Forged otherwise."""
    if len(data) < TAG_BYTES or not hmac.compare_digest(tag(data[:-TAG_BYTES], key), data[-TAG_BYTES:]):
        raise Forged("the message's tag does not verify with its owner's key (forged, or from another run)")
    return data[:-TAG_BYTES]


def decode(data: bytes, expected_kind: int, key: bytes):
    """(header, message) for an authentic message of `expected_kind`; WireError otherwise."""
    header = decode_header(data)
    body_and_header = verify(data, key)
    if header.kind != expected_kind:
        raise WireError(f"kind {KIND_NAMES[header.kind]} on a {KIND_NAMES[expected_kind]} topic")
    body = memoryview(body_and_header)[HEADER.size :]
    try:
        return header, _parse(header, body)
    except WireError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever a payload does, it becomes a counted drop
        raise WireError(f"malformed {KIND_NAMES[header.kind]} message: {type(exc).__name__}: {exc}") from None


def _parse(header: Header, body: memoryview):
    kind = header.kind
    if kind == KIND_SAMPLE:
        v = _SAMPLE.unpack(body)
        return MpcSample(header.tick, v[0], v[1:5], v[5:7], v[7], v[8])
    if kind == KIND_COMMAND:
        step, effective, da, dr, fallback = _COMMAND.unpack_from(body)
        status = bytes(body[_COMMAND.size :]).decode()
        return MpcCommand(step, effective, (da, dr), bool(fallback), status)
    if kind == KIND_FRAME:
        phase, n = _FRAME.unpack_from(body)
        if len(body) != _FRAME.size + 48 * n:
            raise WireError(f"frame of {n} rows in {len(body) - _FRAME.size} bytes, not {48 * n}")
        rows = np.frombuffer(body, dtype="<f8", offset=_FRAME.size).reshape(n, 6).copy()
        return DmdcFrame(header.tick, phase, rows)
    if kind == KIND_MODEL:
        step, effective = _MODEL.unpack_from(body)
        content = json.loads(bytes(body[_MODEL.size :]))
        if not isinstance(content, dict) or not isinstance(content.get("model"), dict):
            raise WireError("model message without a model object")
        report = content.get("report")
        return ModelUpdate(step, effective, LinearModel.from_dict(content["model"]), report if isinstance(report, dict) else {})
    if kind == KIND_EVENT:
        event = json.loads(bytes(body))
        if not isinstance(event, dict) or not isinstance(event.get("kind"), str):
            raise WireError(f"an event must be a JSON object with a text kind, got {type(event).__name__}")
        if not isinstance(event.get("tick", -1), int) or isinstance(event.get("tick", -1), bool):
            raise WireError(f"an event's tick must be an integer, got {event.get('tick')!r}")
        return event
    return bytes(body)


SIGNAL_KINDS = {"sample": KIND_SAMPLE, "frame": KIND_FRAME, "command": KIND_COMMAND, "model": KIND_MODEL}
_ENCODERS = {"sample": encode_sample, "frame": encode_frame, "command": encode_command, "model": encode_model}


def encode(signal: str, message, key: bytes) -> bytes:
    """A message of one of the tasks' signals (rt_target.core.task.SIGNALS)."""
    return _ENCODERS[signal](message, key)
