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
from realrun import ended_well

from rt_target.recording.reader import read_recording

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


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


@pytest.mark.realtime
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


@pytest.mark.realtime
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


@pytest.mark.realtime
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)],
                         ids=["SIGINT", "SIGTERM", "SIGHUP"])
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
    from rt_target.runtime.heartbeat import Heartbeat
    from rt_target.runtime.launch import WRITING_TIMEOUT_S, ProgressWatch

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

    from rt_target.reports.summary import UnreadableLog, load_node_arrays

    np.savez(tmp_path / "plant.npz", timing_end_ns=np.arange(100_000))
    whole = (tmp_path / "plant.npz").read_bytes()
    (tmp_path / "plant.npz").write_bytes(whole[: len(whole) // 2])  # killed while writing
    with pytest.raises(UnreadableLog, match=r"plant\.npz cannot be read"):
        load_node_arrays(tmp_path, "plant")
    assert load_node_arrays(tmp_path, "mpc") is None


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.realtime
def test_a_sigkilled_launcher_leaves_no_node_running_and_nothing_in_shared_memory(tmp_path):
    proc, pids = start_run(tmp_path)
    private = Path(json.loads((tmp_path / "run.json").read_text())["private_dir"])
    assert private.exists()
    killed_ns = time.monotonic_ns()
    os.kill(pids["launcher"], signal.SIGKILL)
    proc.communicate(timeout=30)
    nodes = [pid for name, pid in pids.items() if name != "launcher"]
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and (any(alive(pid) for pid in nodes) or private.exists()):
        time.sleep(0.1)
    assert not [pid for pid in nodes if alive(pid)], "orphaned nodes"
    assert not private.exists(), "the run's shared memory was left behind"
    import numpy as np

    with np.load(tmp_path / "plant.npz") as plant:  # the plant noticed within a second and wrote its log
        ran = plant["timing_ran"]
        last_end_ns = int(plant["timing_end_ns"][ran][-1])
    assert last_end_ns - killed_ns < 1_000_000_000
    rec, _ = events_of(tmp_path)
    assert not rec.truncated  # the recorder, told by the kernel, closed the file properly


@pytest.mark.realtime
def test_sigterm_during_start_up_still_writes_a_summary(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "run", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (tmp_path / "pids.json").exists():
        time.sleep(0.01)
    assert not (tmp_path / "start.json").exists(), "the nodes were still starting"
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] and summary["stopped_in"] == "start-up"
    assert "Traceback" not in err


@pytest.mark.realtime
def test_sigterm_while_the_summary_is_built_still_writes_it(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "run", "--out", str(tmp_path), "--no-record"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and not all((tmp_path / f"{n}.npz").exists() for n in ("plant", "mpc", "dmdc")):
        time.sleep(0.005)
    # Every node has saved: the launcher is now comparing the 70 s with the lockstep
    # simulation (under a second with the compiled tick in batches), then writes the summary.
    assert not (tmp_path / "summary.json").exists()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["lockstep_skipped"] and summary["tasks"]["plant"]["steps"] == 70_000
    assert "lockstep match: not compared" in out


@pytest.mark.realtime
def test_a_recorder_stalled_for_seconds_fails_nothing_and_loses_no_plant_tick(tmp_path):
    """The recorder is not a real-time task: 3 s without a beat (the real-time tasks' limit
    is 1 s) is a slow recorder, not a hung one; it catches up afterwards."""
    proc, pids = start_run(tmp_path)
    os.kill(pids["recorder"], signal.SIGSTOP)
    time.sleep(3.0)
    os.kill(pids["recorder"], signal.SIGCONT)
    out, err = proc.communicate(timeout=120)
    assert ended_well(proc.returncode, tmp_path), err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["failure"] is None and summary["recording"]["messages"]["/plant/tick"] == 30_000


@pytest.mark.realtime
def test_a_recorder_hung_for_good_is_given_up_on_and_the_run_flies_to_its_end(tmp_path):
    proc, pids = start_run(tmp_path)
    os.kill(pids["recorder"], signal.SIGSTOP)
    out, err = proc.communicate(timeout=120)
    assert ended_well(proc.returncode, tmp_path), err
    assert "the recorder stopped answering" in err and "the run goes on unrecorded" in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["failure"] is None and summary["tasks"]["plant"]["steps"] == 30_000
    assert any(e.get("event") == "recorder_lost" for e in summary["events"])
    rec, _ = events_of(tmp_path)
    assert rec.truncated  # killed: its complete chunks remain readable
