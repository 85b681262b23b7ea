import json
import random
import struct

import numpy as np
import pytest

from rt_target.transport import wire
from rt_target.transport.credentials import node_key
from rt_target.core.linear_model import LinearModel
from rt_target.core.signals import DmdcFrame, ModelUpdate, MpcCommand, MpcSample

KEY = node_key(b"s" * 32, "mpc")
OTHER = node_key(b"s" * 32, "plant_io")


def test_every_message_round_trips():
    sample = MpcSample(49_990, 1, (0.01, -0.2, 0.03, 0.4), (0.001, -0.002), 0.5236, 0.0)
    command = MpcCommand(4999, 50_000, (-0.1, 0.05), True, "PrimalInfeasible")
    frame = DmdcFrame(25_000, 0, np.arange(600, dtype=float).reshape(100, 6))
    update = ModelUpdate(250, 25_100, LinearModel(np.eye(4) * 0.9, np.ones((4, 2)), 0.1), {"mode_error_pct": {"roll": 1.0}})
    assert wire.decode(wire.encode_sample(sample, KEY), wire.KIND_SAMPLE, KEY)[1] == sample
    assert wire.decode(wire.encode_command(command, KEY), wire.KIND_COMMAND, KEY)[1] == command
    got = wire.decode(wire.encode_frame(frame, KEY), wire.KIND_FRAME, KEY)[1]
    assert got.tick == frame.tick and np.array_equal(got.rows, frame.rows)
    header, got = wire.decode(wire.encode_model(update, KEY), wire.KIND_MODEL, KEY)
    assert header.tick == 25_100 and got.effective_tick == 25_100 and got.report == update.report
    np.testing.assert_array_equal(got.model.A, update.model.A)
    assert got.model.dt_s == 0.1


def test_header_carries_version_tick_and_sender_time():
    data = wire.encode_sample(MpcSample(7, 0, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0), KEY)
    header = wire.decode_header(data)
    assert header.schema_version == wire.SCHEMA_VERSION and header.tick == 7 and header.sender_time_ns > 0


def test_wrong_version_unknown_kind_short_and_wrong_topic_are_refused():
    good = wire.encode_command(MpcCommand(1, 10, (0.0, 0.0)), KEY)
    other_version = struct.pack("<H", wire.SCHEMA_VERSION + 1) + good[2:]
    with pytest.raises(wire.WireError, match="schema version"):
        wire.decode(other_version, wire.KIND_COMMAND, KEY)
    unknown = good[:2] + struct.pack("<H", 99) + good[4:]
    with pytest.raises(wire.WireError, match="unknown message kind 99"):
        wire.decode(unknown, wire.KIND_COMMAND, KEY)
    with pytest.raises(wire.WireError, match="shorter than"):
        wire.decode(good[:5], wire.KIND_COMMAND, KEY)
    with pytest.raises(wire.WireError, match="kind command on a sample topic"):
        wire.decode(good, wire.KIND_SAMPLE, KEY)


def test_a_message_tagged_with_another_key_or_altered_is_forged():
    good = wire.encode_command(MpcCommand(1, 10, (0.0, 0.0)), KEY)
    with pytest.raises(wire.Forged):
        wire.decode(good, wire.KIND_COMMAND, OTHER)  # signed by someone else than the key's owner
    altered = bytearray(good)
    altered[30] ^= 1  # one bit of the command's effective tick
    with pytest.raises(wire.Forged):
        wire.decode(bytes(altered), wire.KIND_COMMAND, KEY)
    with pytest.raises(wire.Forged):
        wire.decode(good[:-1] + bytes([good[-1] ^ 1]), wire.KIND_COMMAND, KEY)


def _sealed(kind: int, payload: bytes) -> bytes:
    """A message with a valid tag and any payload: what a buggy or compromised owner could send."""
    data = wire.HEADER.pack(wire.SCHEMA_VERSION, kind, 5, 0) + payload
    return data + wire.tag(data, KEY)


@pytest.mark.parametrize("payload", [b"[]", b"[1,2]", b"{}", b'{"model": []}', b'{"model": {"A": [[1]], "B": [1], "dt_s": "x"}}',
                                     b'{"model": {"A": [[1, 2]], "B": [[1]], "dt_s": 0.1}}', b"\xff\xfe", b"null", b"1e999"])
def test_malformed_json_bodies_are_wire_errors_for_models_and_events(payload):
    for kind in (wire.KIND_MODEL, wire.KIND_EVENT):
        body = (struct.pack("<qq", 1, 2) + payload) if kind == wire.KIND_MODEL else payload
        with pytest.raises(wire.WireError):
            wire.decode(_sealed(kind, body), kind, KEY)


def test_no_payload_raises_anything_but_a_wire_error():
    """Random and mutated payloads of every kind, correctly tagged: each decodes or is a
    WireError (never a TypeError, a KeyError, a MemoryError...)."""
    rnd = random.Random(17)
    seeds = [
        wire.encode_sample(MpcSample(3, 0, (0.1,) * 4, (0.0, 0.0), 0.0, 0.0), KEY),
        wire.encode_command(MpcCommand(1, 10, (0.0, 0.0)), KEY),
        wire.encode_frame(DmdcFrame(100, 0, np.zeros((100, 6))), KEY),
        wire.encode_model(ModelUpdate(1, 2, LinearModel(np.eye(4), np.ones((4, 2)), 0.1), {}), KEY),
        wire.encode_event(4, {"kind": "x", "tick": 4}, KEY),
        wire.encode_record(4, b"\x01" * 40, KEY),
    ]
    outcomes = {"decoded": 0, "refused": 0}
    for _ in range(3000):
        seed = rnd.choice(seeds)
        kind = wire.decode_header(seed).kind
        body = bytearray(seed[wire.HEADER.size : -wire.TAG_BYTES])
        for _ in range(rnd.randint(1, 4)):
            choice = rnd.random()
            if choice < 0.4 and body:
                body[rnd.randrange(len(body))] = rnd.randrange(256)
            elif choice < 0.7:
                cut = rnd.randint(0, len(body))
                body = body[:cut]
            else:
                body += bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 16)))
        try:
            wire.decode(_sealed(kind, bytes(body)), kind, KEY)
            outcomes["decoded"] += 1
        except wire.WireError:
            outcomes["refused"] += 1
    assert outcomes["refused"] > 1000 and outcomes["decoded"] > 0


def test_a_huge_frame_row_count_is_refused_not_allocated():
    payload = struct.pack("<BI", 0, 2**31) + b"\0" * 48
    with pytest.raises(wire.WireError, match="frame of"):
        wire.decode(_sealed(wire.KIND_FRAME, payload), wire.KIND_FRAME, KEY)


def test_an_event_must_be_an_object_with_a_text_kind_and_an_integer_tick():
    for event in ([1, 2], {"kind": 3}, {"kind": "x", "tick": "soon"}, {"kind": "x", "tick": True}):
        with pytest.raises(wire.WireError):
            wire.decode(_sealed(wire.KIND_EVENT, json.dumps(event).encode()), wire.KIND_EVENT, KEY)
    assert wire.decode(_sealed(wire.KIND_EVENT, b'{"kind": "x", "tick": 3}'), wire.KIND_EVENT, KEY)[1]["tick"] == 3
