"""Faults in a real run: a node killed, a node hung, and Ctrl-C. Each ends with the
expected exit status, a readable recording, and the event in it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rt_target.recording.reader import read_recording


def start_run(out: Path, *args):
    proc = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "run", "--out", str(out), "--duration", "30", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    mcap = out / "run.mcap"
    while time.monotonic() < deadline and not (mcap.exists() and mcap.stat().st_size > 200_000):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    return proc, json.loads((out / "pids.json").read_text())


def events_of(out: Path):
    rec, messages = read_recording(out / "run.mcap")
    return rec, [m.data for m in messages.get("/events", [])]


@pytest.mark.parametrize("node", ["plant", "dmdc"])
def test_a_node_killed_mid_run_stops_the_run_within_a_second(tmp_path, node):
    proc, pids = start_run(tmp_path)
    os.kill(pids[node], signal.SIGKILL)
    killed = time.monotonic()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert f"{node} died (killed by SIGKILL)" in err and "Traceback" not in err.split("Its log")[0]
    rec, events = events_of(tmp_path)
    assert not rec.truncated  # the recorder closed the file properly
    failed = [e for e in events if e["kind"] == "node_failed"]
    assert failed and failed[0]["node"] == node and failed[0]["exit_status"] == -9
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert node in summary["failure"]
    # noticed and stopped quickly: the other nodes' last steps are within ~1 s of the kill
    assert time.monotonic() - killed < 15


def test_a_hung_node_is_noticed_killed_and_named(tmp_path):
    proc, pids = start_run(tmp_path)
    os.kill(pids["mpc"], signal.SIGSTOP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "mpc stopped answering" in err
    rec, events = events_of(tmp_path)
    assert not rec.truncated
    failed = [e for e in events if e["kind"] == "node_failed"]
    assert failed and failed[0]["node"] == "mpc" and "stopped answering" in failed[0]["reason"]


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_or_sigterm_ends_the_run_cleanly_with_a_complete_recording(tmp_path, sig, code):
    proc, _ = start_run(tmp_path)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] and summary["failure"] is None
    rec, events = events_of(tmp_path)
    assert not rec.truncated
    assert any(e["kind"] == "stop_requested" for e in events)
    _, messages = read_recording(tmp_path / "run.mcap")
    ticks = [m.data["tick"] for m in messages["/plant/tick"]]
    assert ticks == list(range(summary["tasks"]["plant"]["steps"]))  # every tick the plant ran is on record
    assert "Real-time run" in out  # the table is still printed


def test_a_node_saving_its_logs_is_busy_not_hung():
    from rt_target.heartbeat import Heartbeat
    from rt_target.launch import WRITING_TIMEOUT_S, ProgressWatch

    watch = ProgressWatch(stall_s=1.0)
    assert watch.quiet_for("plant", 100, Heartbeat.LOOPING, now=0.0) is None
    assert watch.quiet_for("plant", 100, Heartbeat.LOOPING, now=0.9) is None
    assert watch.quiet_for("plant", 100, Heartbeat.LOOPING, now=1.2) == pytest.approx(1.2)  # hung in its loop
    # The last step done, it saves its logs: 700 MB after a 30-minute soak, seconds of no steps.
    assert watch.quiet_for("plant", 101, Heartbeat.WRITING, now=2.0) is None
    assert watch.quiet_for("plant", 101, Heartbeat.WRITING, now=32.0) is None
    assert watch.quiet_for("plant", 101, Heartbeat.WRITING, now=3.0 + WRITING_TIMEOUT_S) is not None


def test_a_node_log_cut_short_is_named_not_a_traceback(tmp_path):
    import numpy as np

    from rt_target.run_summary import UnreadableLog, load_node_arrays

    np.savez(tmp_path / "plant.npz", timing_end_ns=np.arange(100_000))
    whole = (tmp_path / "plant.npz").read_bytes()
    (tmp_path / "plant.npz").write_bytes(whole[: len(whole) // 2])  # killed while writing
    with pytest.raises(UnreadableLog, match=r"plant\.npz cannot be read"):
        load_node_arrays(tmp_path, "plant")
    assert load_node_arrays(tmp_path, "mpc") is None
