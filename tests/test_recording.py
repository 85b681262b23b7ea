"""run.mcap of a real run: decodable with the mcap library and its own schemas, complete,
and readable after the recorder is killed."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from realrun import ended_well
from mcap.reader import make_reader

from rt_target.recording.reader import read_recording

pytestmark = pytest.mark.realtime
SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("recorded")
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(out)],
                          capture_output=True, text=True, timeout=180)  # fmt: skip
    assert ended_well(proc.returncode, out), proc.stderr
    return out, json.loads((out / "summary.json").read_text())


def conforms(value, schema) -> bool:
    """The subset of JSON Schema our schemas use: type, properties, required, enum, items."""
    kind = schema.get("type")
    checks = {
        "object": lambda v: isinstance(v, dict), "array": lambda v: isinstance(v, list),
        "string": lambda v: isinstance(v, str), "boolean": lambda v: isinstance(v, bool),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    }  # fmt: skip
    if kind and not checks[kind](value):
        return False
    if "enum" in schema and value not in schema["enum"]:
        return False
    if kind == "object":
        if any(key not in value for key in schema.get("required", [])):
            return False
        return all(conforms(value[k], s) for k, s in schema.get("properties", {}).items() if k in value)
    if kind == "array" and "items" in schema:
        return all(conforms(item, schema["items"]) for item in value)
    return True


def test_every_message_decodes_with_only_mcap_and_its_stored_schema(recorded_run):
    import jsonschema
    from mcap_protobuf.decoder import DecoderFactory

    out, _ = recorded_run
    counts, validators, decoded = {}, {}, {}
    protobuf = DecoderFactory()  # Foxglove's channels, decoded by the mcap project's protobuf support
    with open(out / "run.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "protobuf":
                assert channel.topic.startswith("/foxglove/") and schema.name.startswith("foxglove.")
                decoded.setdefault(channel.topic, []).append(protobuf.decoder_for("protobuf", schema)(message.data))
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            data = json.loads(message.data)
            assert conforms(data, json.loads(schema.data)), (channel.topic, data)
            if schema.id not in validators:  # jsonschema's own validator, the schema itself checked first
                stored = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(stored)
                validators[schema.id] = jsonschema.Draft202012Validator(stored)
            validators[schema.id].validate(data)
    assert counts["/plant/tick"] == 6000 and counts["/dmdc/model"] == 1
    # Foxglove's channels: a log line per event, the pose at 100 Hz, the airframe and velocity at 10 Hz.
    assert counts["/foxglove/log"] == counts["/events"]
    assert any("model_published" in log.message for log in decoded["/foxglove/log"])
    transforms = decoded["/foxglove/tf"]
    assert (transforms[0].parent_frame_id, transforms[0].child_frame_id) == ("map", "ned")
    assert len(transforms) == 1 + 600 and {t.child_frame_id for t in transforms[1:]} == {"aircraft"}
    q = np.array([[t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w] for t in transforms[1:]])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    north = [t.translation.x for t in transforms[1:]]
    assert north[-1] > 100 * 5  # flown at the trim airspeed, well over 100 m/s, for 6 s
    scenes = decoded["/foxglove/scene"]
    assert scenes[0].entities[0].id == "airframe" and len(scenes[0].entities[0].lines) == 4
    assert len(scenes) == 1 + 60 and {s.entities[0].id for s in scenes[1:]} == {"velocity"}


def test_rerun_shows_the_foxglove_channels_as_a_text_log_and_a_3d_transform(recorded_run, tmp_path):
    out, _ = recorded_run
    rerun = Path(sys.executable).with_name("rerun")
    rrd = tmp_path / "run.rrd"
    subprocess.run([str(rerun), "mcap", "convert", str(out / "run.mcap"), "-o", str(rrd)], check=True,
                   capture_output=True, timeout=300)  # fmt: skip
    printed = subprocess.run([str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=300).stdout
    chunks = [line for line in printed.splitlines() if line.startswith("Chunk(")]  # a line per chunk: entity, columns
    assert any("/foxglove/log" in c and "TextLog:text" in c for c in chunks), printed[:3000]
    assert any("/foxglove/tf" in c and "Transform3D:quaternion" in c and "Transform3D:translation" in c
               for c in chunks), printed[:3000]  # fmt: skip


def test_every_field_of_every_schema_says_what_it_is_and_units_where_it_has_one():
    from plant_node.task import PlantTask
    from rt_target.recording.schemas import SCHEMAS

    def leaves(schema, path=""):
        for name, sub in schema.get("properties", {}).items():
            if sub.get("type") == "object" and "properties" in sub:
                yield from leaves(sub, f"{path}{name}.")
            else:
                yield f"{path}{name}", sub

    for name, schema in {**SCHEMAS, PlantTask.tick_schema[0]: PlantTask.tick_schema[1]}.items():
        for path, sub in leaves(schema):
            assert sub.get("description"), f"{name}: {path} has no description"
            if path.endswith("_ns") or path.endswith("_us"):
                assert sub.get("unit") == path[-2:], f"{name}: {path}"
    plant = PlantTask.tick_schema[1]["properties"]
    assert plant["state"]["properties"]["p"]["unit"] == "rad/s" and plant["t_s"]["unit"] == "s"


def test_rerun_mcap_check_finds_no_issue(recorded_run):
    out, _ = recorded_run
    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.run([str(rerun), "mcap", "check", str(out / "run.mcap")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_counts_equal_the_steps_each_task_ran_without_gaps(recorded_run):
    out, summary = recorded_run
    rec, messages = read_recording(out / "run.mcap")
    assert not rec.truncated
    ticks = [m.data["tick"] for m in messages["/plant/tick"]]
    assert ticks == list(range(summary["tasks"]["plant"]["steps"]))
    assert [m.data["step"] for m in messages["/plant/timing"]] == ticks
    for task in ("mpc", "dmdc"):
        with np.load(out / f"{task}.npz") as arrays:
            ran = np.flatnonzero(arrays["timing_ran"]).tolist()
        assert [m.data["step"] for m in messages[f"/{task}/timing"]] == ran
        assert len(ran) == summary["tasks"][task]["steps"]
    kinds = [m.data["kind"] for m in messages["/events"]]
    assert [m.data["phase"] for m in messages["/events"] if m.data["kind"] == "phase"] == ["training", "validation", "control"]
    assert "gap" not in kinds and "model_published" in kinds
    assert summary["recording"]["gaps"] == 0


def test_a_recorder_killed_with_sigkill_leaves_a_readable_file_and_the_run_flies_on(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "run", "--out", str(out), "--duration", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out / "pids.json").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    pids = json.loads((out / "pids.json").read_text())
    mcap = out / "run.mcap"
    while time.monotonic() < deadline and not (mcap.exists() and mcap.stat().st_size > 400_000):
        time.sleep(0.2)  # until the plant has flown a few seconds
    killed_ns = time.monotonic_ns()
    os.kill(pids["recorder"], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    # Not a real-time task: the run flies on to its end, unrecorded from there, and says so.
    assert ended_well(proc.returncode, out) and "the recorder died (killed by SIGKILL)" in err
    rec, messages = read_recording(out / "run.mcap")
    assert rec.truncated
    ticks = [m.data["tick"] for m in messages["/plant/tick"]]
    assert ticks == list(range(len(ticks))) and len(ticks) > 1000  # what survived is complete up to a point
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"] is None and summary["tasks"]["plant"]["steps"] == 20_000
    assert [e["reason"] for e in summary["events"] if e.get("event") == "recorder_lost"] == ["died (killed by SIGKILL)"]
    # Of the ticks the plant had run when the recorder died, at most about one second is
    # missing from the file.
    with np.load(out / "plant.npz") as plant:
        ticks_at_kill = int(np.count_nonzero(plant["timing_end_ns"] < killed_ns))
    assert ticks_at_kill - 1000 <= len(ticks) <= ticks_at_kill + 50


def test_the_recording_and_the_summary_say_what_ran_and_where(recorded_run):
    import platform

    import rt_target.reports.provenance as provenance

    out, summary = recorded_run
    rec, _ = read_recording(out / "run.mcap")
    meta = rec.metadata["provenance"]
    assert meta["rt_target"] == provenance.version() and meta["kernel"] == platform.release()
    assert json.loads(meta["packages"])["numpy"] == np.__version__
    assert summary["provenance"]["python"] == platform.python_version()
    assert summary["provenance"]["packages"]["eclipse-zenoh"]
    with open(out / "run.mcap", "rb") as f:  # a foreign reader sees who wrote it
        assert make_reader(f).get_header().library == f"rt-target {provenance.version()}"
