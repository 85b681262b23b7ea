import struct

import numpy as np
import pytest

from rt_target import wire
from rt_target.linear_model import LinearModel
from rt_target.signals import DmdcFrame, ModelUpdate, MpcCommand, MpcSample


def test_every_message_round_trips():
    sample = MpcSample(49_990, 1, (0.01, -0.2, 0.03, 0.4), (0.001, -0.002), 0.5236, 0.0)
    command = MpcCommand(4999, 50_000, (-0.1, 0.05), True, "PrimalInfeasible")
    frame = DmdcFrame(25_000, 0, np.arange(600, dtype=float).reshape(100, 6))
    update = ModelUpdate(250, 25_100, LinearModel(np.eye(4) * 0.9, np.ones((4, 2)), 0.1), {"mode_error_pct": {"roll": 1.0}})
    assert wire.decode(wire.encode_sample(sample), wire.KIND_SAMPLE)[1] == sample
    assert wire.decode(wire.encode_command(command), wire.KIND_COMMAND)[1] == command
    got = wire.decode(wire.encode_frame(frame), wire.KIND_FRAME)[1]
    assert got.tick == frame.tick and np.array_equal(got.rows, frame.rows)
    header, got = wire.decode(wire.encode_model(update), wire.KIND_MODEL)
    assert header.tick == 25_100 and got.effective_tick == 25_100 and got.report == update.report
    np.testing.assert_array_equal(got.model.A, update.model.A)
    assert got.model.dt_s == 0.1


def test_header_carries_version_tick_and_sender_time():
    data = wire.encode_sample(MpcSample(7, 0, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0))
    header = wire.decode_header(data)
    assert header.schema_version == wire.SCHEMA_VERSION and header.tick == 7 and header.sender_time_ns > 0


def test_wrong_version_unknown_kind_short_and_wrong_topic_are_refused():
    good = wire.encode_command(MpcCommand(1, 10, (0.0, 0.0)))
    other_version = struct.pack("<H", wire.SCHEMA_VERSION + 1) + good[2:]
    with pytest.raises(wire.WireError, match="schema version"):
        wire.decode(other_version, wire.KIND_COMMAND)
    unknown = good[:2] + struct.pack("<H", 99) + good[4:]
    with pytest.raises(wire.WireError, match="unknown message kind 99"):
        wire.decode(unknown, wire.KIND_COMMAND)
    with pytest.raises(wire.WireError, match="shorter than"):
        wire.decode(good[:5], wire.KIND_COMMAND)
    with pytest.raises(wire.WireError, match="kind command on a sample topic"):
        wire.decode(good, wire.KIND_SAMPLE)
    with pytest.raises(wire.WireError, match="malformed sample"):
        wire.decode(wire.encode_sample(MpcSample(1, 0, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0))[:-3], wire.KIND_SAMPLE)
