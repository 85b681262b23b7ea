"""The Foxglove channels and layout: Foxglove's own types, decoded by a reader not ours,
with the poses the 3-D view integrates; a layout whose every path names a recorded field."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from plant_node.flight_path import FlightPath
from plant_node.task import PlantTask
from rt_target.config.scenario import load_scenario
from rt_target.recording import schemas
from rt_target.recording.foxglove import CHANNEL_NOTES, FoxgloveChannels
from rt_target.recording.foxglove_layout import layout
from rt_target.recording.reader import read_recording
from rt_target.recording.recorder import McapRecording

DOCS = Path(__file__).resolve().parent.parent / "docs"
TICK_S = 0.001


def _rows(first: int, n: int) -> dict:
    ticks = np.arange(first, first + n)
    state = np.zeros((n, 16))
    state[:, 0] = 0.02  # beta
    state[:, 2] = 0.1  # r: a turn to the right
    state[:, 3] = 0.5 * np.sin(ticks * TICK_S)  # phi
    return {"step": ticks, "state": state}


def _write(path: Path, rows_batches, events) -> None:
    batch = []
    fox = FoxgloveChannels(lambda *m: batch.append(m), PlantTask, TICK_S)
    recording = McapRecording(path, {"run_id": "t"}, {}, {"/events": "rt_target.Event"}, {}, fox.topics, CHANNEL_NOTES)
    epoch = lambda tick: 1_000_000_000_000 + tick * 1_000_000  # noqa: E731
    for rows in rows_batches:
        fox.clock_rows(rows, epoch)
    for event in events:
        fox.event(event, epoch(event["tick"]))
    for message in batch:
        recording.write(*message)
    recording.close()


def _decoded(path: Path) -> dict[str, list]:
    factory, out = DecoderFactory(), {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append(factory.decoder_for(channel.message_encoding, schema)(message.data))
    return out


def test_the_pose_the_log_and_the_scene_decode_with_the_mcap_projects_protobuf_reader(tmp_path):
    path = tmp_path / "fox.mcap"
    batches = [_rows(0, 37), _rows(37, 163), _rows(200, 1000)]  # batches that end mid-decimation
    _write(path, batches, [{"node": "plant", "kind": "gap", "tick": 5, "detail": 1.23456789},
                           {"node": "dmdc", "kind": "model_published", "tick": 900}])  # fmt: skip
    got = _decoded(path)
    tf = got["/foxglove/tf"]
    assert (tf[0].parent_frame_id, tf[0].child_frame_id) == ("map", "ned")
    poses = tf[1:]
    assert len(poses) == 120 and all(t.child_frame_id == "aircraft" for t in poses)  # every 10th of 1200 ticks
    # The same integration as the Rerun view's: every 10th tick, 10 ms apart.
    rows = _rows(0, 1200)
    kept = rows["step"] % 10 == 0
    path_ = FlightPath()
    dt = np.diff(np.concatenate([[0], rows["step"][kept]])) * TICK_S
    want = path_.update(dt, rows["state"][kept, 0], rows["state"][kept, 2], rows["state"][kept, 3])
    position = np.array([[t.translation.x, t.translation.y, t.translation.z] for t in poses])
    quaternion = np.array([[t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w] for t in poses])
    assert np.allclose(position, want["position"], rtol=0, atol=1e-9)
    assert np.allclose(quaternion, want["quaternion"], rtol=0, atol=1e-12)
    assert position[-1, 1] > 0  # turning right: east of the start
    assert [p.timestamp.seconds * 10**9 + p.timestamp.nanos for p in poses[:2]] == [10**12, 10**12 + 10 * 10**6]
    logs = got["/foxglove/log"]
    assert [(log.name, log.level) for log in logs] == [("plant", 3), ("dmdc", 2)]  # 3 WARNING, 2 INFO
    assert logs[0].message == "plant: gap (detail=1.235) at tick 5"
    scene = got["/foxglove/scene"]
    assert scene[0].entities[0].id == "airframe" and scene[0].entities[0].frame_locked
    assert [e.entities[0].id for e in scene[1:]] == ["velocity"] * 12  # 10 Hz
    tip = scene[1].entities[0].lines[0].points[1]
    assert np.isclose(np.arcsin(tip.y / np.linalg.norm([tip.x, tip.y, tip.z])), 0.02)  # the sideslip: beta = asin(v / V)


def test_our_reader_counts_the_foxglove_views_and_decodes_the_rest(tmp_path):
    path = tmp_path / "fox.mcap"
    _write(path, [_rows(0, 100)], [])
    recording, messages = read_recording(path)
    assert recording.views == {"/foxglove/tf": 11, "/foxglove/scene": 2}
    assert not messages


def test_a_clock_task_without_a_pose_gets_the_log_only():
    class NoPose:
        pass

    fox = FoxgloveChannels(lambda *m: None, NoPose, TICK_S)
    assert list(fox.topics) == ["/foxglove/log"]


def test_the_committed_layout_is_the_default_scenarios():
    assert json.loads((DOCS / "foxglove-layout.json").read_text()) == json.loads(layout(load_scenario(None)))


def _paths(node):
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("value", "topicToRender") and isinstance(value, str) and value.startswith("/"):
                yield value
            else:
                yield from _paths(value)
    elif isinstance(node, list):
        for item in node:
            yield from _paths(item)


@pytest.mark.parametrize("scenario", [None, "bank_to_bank"])
def test_every_path_of_the_layout_names_a_recorded_field(scenario):
    loaded = load_scenario(scenario)
    graph = loaded.graph
    clock = graph.clock.name
    tasks = list(graph.active_names)
    outputs = {t: dict(graph.task_class(t).outputs) for t in tasks if t != clock}
    topics = schemas.channels(clock, PlantTask.tick_schema[0], tasks, outputs)
    known = {**schemas.SCHEMAS, PlantTask.tick_schema[0]: PlantTask.tick_schema[1]}
    paths = list(_paths(json.loads(layout(loaded))))
    assert len(paths) > 20
    for path in paths:
        if path in CHANNEL_NOTES:
            continue
        topic, _, fields = path.partition(".")
        assert topic in topics, path
        schema = known[topics[topic]]
        for name in re.sub(r"\[:\]", "", fields).split("."):
            if name.startswith("@"):  # a Foxglove modifier (@degrees)
                continue
            assert name in schema.get("properties", {}), f"{path}: no field {name!r}"
            schema = schema["properties"][name]
