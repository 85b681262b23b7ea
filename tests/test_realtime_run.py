"""Real runs of the real node processes, on a short scenario."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from realrun import ended_well
from test_faults import events_of

pytestmark = pytest.mark.realtime
SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


def rt_run(out_dir, *args, timeout=120):
    proc = subprocess.run(
        [sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(out_dir), *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    summary_path = Path(out_dir) / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return proc, summary


def assert_matches_lockstep(summary):
    """With no transfer missed, the real-time plant equals the lockstep one; with a miss (a
    hypervisor stall can cause one: a command missing at its tick, or a model taken a step
    late), it equals it up to that tick, and diverges only after it."""
    first_miss = summary["first_transfer_miss_tick"]
    if first_miss is None:
        assert summary["lockstep_match"] <= 1e-9, summary["first_differing_tick"]
    else:
        assert summary["first_differing_tick"] is None or summary["first_differing_tick"] > first_miss


def first_step_able_to_take(run_dir, effective_tick, period_ticks=10):
    """The first MPC step at or after `effective_tick` that ran and had its sample."""
    with np.load(Path(run_dir) / "mpc.npz") as mpc:
        ran, missing = mpc["timing_ran"].astype(bool), set(mpc["missing_sample_ticks"].tolist())
    return next(j for j in range(effective_tick // period_ticks, len(ran)) if ran[j] and j * period_ticks not in missing)


def test_classic_run_is_bit_identical_to_lockstep(tmp_path):
    proc, summary = rt_run(tmp_path, "--controller", "classic", "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    assert summary["tasks"]["plant"]["steps"] == 2000
    assert summary["lockstep_match"] == 0.0 and summary["bit_identical"]
    for key in ("p50", "p99", "max"):
        assert summary["tasks"]["plant"]["tet_us"][key] > 0
        assert summary["tasks"]["plant"]["latency_us"][key] >= 0


def test_mpc_run_of_three_processes_equals_lockstep(tmp_path):
    proc, summary = rt_run(tmp_path)
    assert ended_well(proc.returncode, tmp_path), proc.stderr
    assert set(summary["tasks"]) == {"plant", "mpc", "dmdc"}
    for task, rate in (("plant", 1000), ("mpc", 100), ("dmdc", 10)):
        t = summary["tasks"][task]
        assert t["rate_hz"] == rate and t["steps"] + t["skipped"] == 6 * rate
        for key in ("p50", "p99", "max"):
            assert t["tet_us"][key] > 0 and t["latency_us"][key] >= 0
    # The tasks' releases fall half a period past whole ms of CLOCK_MONOTONIC, clear of the kernel's tick.
    assert next(e for e in summary["events"] if e["event"] == "start")["t0_ns"] % 1_000_000 == 500_000
    # The plant's I/O process sent every sample (and the frames with every tenth), a step per MPC period.
    assert summary["plant_io"]["steps"] + summary["plant_io"]["skipped"] == 600
    assert summary["transfers"]["plant_io"]["unplaced_commands"] == 0
    (step, effective), = summary["transfers"]["mpc"]["models_applied"]
    # Due at tick 3100: taken by step 310 unless that step was skipped or lost its sample, or
    # the model itself came late (then counted, and the lockstep match allows for it).
    late = summary["transfers"]["mpc"]["late_models"]
    assert effective == 3100 and (step == first_step_able_to_take(tmp_path, effective) and late == []
                                  or late == [[step, effective]] and summary["first_transfer_miss_tick"] <= 3100)  # fmt: skip
    assert summary["identification"]["mode_error_pct"]["roll"] < 5.0
    assert summary["metrics"]["p_max_dps"] > 25.0  # the MPC flew the roll
    assert_matches_lockstep(summary)


def test_an_mpc_rehearsing_each_step_before_its_release_flies_as_the_lockstep_does(tmp_path):
    rehearse = tmp_path / "rehearse.toml"
    rehearse.write_text('[mpc]\nsolver = "daqp"\n[tasks.mpc]\nrehearse_us = 1500\n')
    proc, summary = rt_run(tmp_path / "run", "--scenario", str(rehearse), "--no-record")
    assert ended_well(proc.returncode, tmp_path / "run"), proc.stderr
    mpc = summary["transfers"]["mpc"]
    assert mpc["rehearsals"] >= summary["tasks"]["mpc"]["steps"] - 2  # all but the first (a skip drops some)
    assert summary["metrics"]["p_max_dps"] > 25.0
    assert_matches_lockstep(summary)  # a rehearsal's result is dropped: the flight is the lockstep's


def test_a_model_held_up_past_its_effective_tick_is_taken_late_and_counted(tmp_path):
    """The DMDc stopped (SIGSTOP) from before its discovery at tick 3000 until past the
    model's effective tick 3100: the MPC takes the model at its first step after it came,
    counts it late with an event, and the lockstep match allows for it from tick 3100."""
    cmd = [sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (tmp_path / "start.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.01)
    t0_ns = json.loads((tmp_path / "start.json").read_text())["t0_ns"]
    dmdc = json.loads((tmp_path / "pids.json").read_text())["dmdc"]
    time.sleep(max(0.0, (t0_ns + 2_850_000_000 - time.monotonic_ns()) / 1e9))
    os.kill(dmdc, signal.SIGSTOP)
    stopped_at_s = (time.monotonic_ns() - t0_ns) / 1e9
    time.sleep(max(0.0, (t0_ns + 3_300_000_000 - time.monotonic_ns()) / 1e9))
    os.kill(dmdc, signal.SIGCONT)
    _, err = proc.communicate(timeout=120)
    assert ended_well(proc.returncode, tmp_path), err
    if stopped_at_s > 3.0:
        pytest.skip(f"this machine let the test stop the DMDc only {stopped_at_s:.3f} s after t0, past its discovery")
    summary = json.loads((tmp_path / "summary.json").read_text())
    (step, effective), = summary["transfers"]["mpc"]["models_applied"]
    assert effective == 3100 and step >= 330  # resumed at 3.3 s
    assert summary["transfers"]["mpc"]["late_models"] == [[step, effective]]
    _, events = events_of(tmp_path)
    late = [e for e in events if e["kind"] == "model_late"]
    assert [(e["step"], e["effective_tick"]) for e in late] == [(step, effective)]
    assert summary["first_transfer_miss_tick"] <= 3100
    assert_matches_lockstep(summary)


def test_two_runs_at_once_stay_apart(tmp_path):
    """Two runs started together, with different noise, each match their own lockstep
    simulation, and neither received a message it could not place."""
    runs = []
    for name, noise, transport in (("a", "clean", "unix"), ("b", "medium", "tcp")):
        out = tmp_path / name
        cmd = [sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(out),
               "--noise", noise, "--seed", "3", "--duration", "4.5", "--transport", transport]  # fmt: skip
        runs.append((out, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
    summaries = []
    for out, proc in runs:
        _, err = proc.communicate(timeout=180)
        assert ended_well(proc.returncode, out), err
        summaries.append(json.loads((out / "summary.json").read_text()))
    assert summaries[0]["run_id"] != summaries[1]["run_id"]
    for summary in summaries:
        for node in ("plant", "mpc", "dmdc"):
            assert summary["transfers"][node]["wire_errors"] == 0
        # Each run flew its own noise: its plant equals its own lockstep simulation.
        assert_matches_lockstep(summary)


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("setpriv"), reason="needs root and setpriv to drop privileges")
def test_without_real_time_privileges_it_says_what_was_not_applied_and_runs(tmp_path):
    """CAP_SYS_NICE and CAP_IPC_LOCK dropped, a 64 KiB memlock limit: as on a user's machine."""
    script = (f"ulimit -l 64; exec {sys.executable} -m rt_target.cli run --controller classic --duration 1 "
              f"--no-record --out {tmp_path}")  # fmt: skip
    proc = subprocess.run(["setpriv", "--bounding-set", "-sys_nice,-ipc_lock", "--inh-caps", "-sys_nice,-ipc_lock",
                           "bash", "-c", script], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "not applied" in line]
    assert any("SCHED_FIFO" in line for line in lines) and any("mlockall" in line for line in lines)
    assert all(line.endswith("running without it") for line in lines)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["tasks"]["plant"]["steps"] == 1000 and summary["bit_identical"]
