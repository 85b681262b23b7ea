"""`rt-target replay`: into a Rerun file, and the real MPC re-run against a recording."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_tet import rt_target, short_recording

RERUN = str(Path(sys.executable).with_name("rerun"))


@pytest.fixture(scope="session")
def recording(tmp_path_factory) -> Path:
    return short_recording(tmp_path_factory)


@pytest.mark.realtime
def test_replay_as_fast_as_possible_writes_an_rrd_that_rerun_verifies(recording, tmp_path):
    rrd = tmp_path / "replay.rrd"
    code, out, err = rt_target("replay", recording / "run.mcap", "--speed", "max", "--save", rrd)
    assert code == 0, err
    assert "saved to" in out and rrd.stat().st_size > 10_000
    verify = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    stats = subprocess.run([RERUN, "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=60)
    for entity in ("/outputs/p", "/outputs/beta", "/actuators/da", "/actuators/dr", "/timing/plant/fraction",
                   "/timing/mpc/fraction", "/timing/dmdc/fraction", "/timing/plant/histogram/tet",
                   "/timing/mpc/histogram/response", "/timing/dmdc/histogram/period", "/phase", "/events"):  # fmt: skip
        assert f"{entity}:" in stats.stdout, entity


@pytest.mark.realtime
def test_replay_tells_each_miss_ours_or_the_machines_from_the_summary_beside_the_recording(recording, tmp_path):
    """The recording beside a summary.json that says whose its misses were (as a run with
    `--beside` writes it): here the first episode of each task ours, every other the machine's."""
    from test_live import _rows

    from rt_target.recording.messages import all_task_timing, load
    from rt_target.recording.attribution import miss_episode_firsts

    shutil.copy(recording / "run.mcap", tmp_path / "run.mcap")
    loaded = load(tmp_path / "run.mcap")
    firsts = {task: miss_episode_firsts(log).tolist() for task, log in all_task_timing(loaded).items()}
    told = {task: {"miss_episodes": len(f), "machine": max(0, len(f) - 1), "ours": min(1, len(f)),
                   "ours_first_steps": f[:1]} for task, f in firsts.items()}  # fmt: skip
    (tmp_path / "summary.json").write_text(json.dumps({"run_id": loaded.run.get("run_id"),
                                                       "cyclictest": {"during": {"cpus": {}, "tasks": told}}}))  # fmt: skip
    rrd = tmp_path / "replay.rrd"
    code, _, err = rt_target("replay", tmp_path / "run.mcap", "--speed", "max", "--save", rrd)
    assert code == 0 and "unattributed" not in err, err
    rows, static = _rows(rrd)
    for task, f in firsts.items():
        assert static[f"timing/{task}/misses_ours"]["SeriesPoints:names"] == ["deadline miss: ours"]
        assert f"timing/{task}/misses" not in static
        ours = [t for t, _ in rows.get(f"timing/{task}/misses_ours", [])]
        machine = [t for t, _ in rows.get(f"timing/{task}/misses_machine", [])]
        if not f:  # no miss in this task: nothing marked, either way
            assert not ours and not machine
            continue
        period_s = all_task_timing(loaded)[task].period_ns / 1e9
        assert ours[0] == pytest.approx(f[0] * period_s)  # the first episode, ours
        assert len(machine) >= len(f) - 1 and all(t > ours[-1] for t in machine)  # every later one, the machine's
    texts = [r["TextLog:text"][0] for _, r in rows["events"]]
    assert sum("misses_attributed" in text for text in texts) == len(firsts)


@pytest.mark.realtime
def test_replay_plays_every_recorded_row_once_in_log_time_order(recording):
    from rt_target.recording.messages import load
    from rt_target.recording.replay import Player

    loaded = load(recording / "run.mcap")
    player = Player(loaded)

    class Capture:
        def __init__(self):
            self.ticks, self.steps, self.events, self.models = [], {}, [], []

        def clock_rows(self, rows):
            self.ticks.extend(rows["step"].tolist())

        def timing(self, task, steps, *columns):
            self.steps.setdefault(task, []).extend(steps.tolist())

        def event(self, event, t_s=None):
            self.events.append(event)

        def model(self, effective_tick, A_d, dt_s):
            self.models.append(effective_tick)

    capture = Capture()
    player.attach(capture)
    for cutoff in np.linspace(player.first_ns, player.last_ns, 37):
        player.advance_to(cutoff)
    assert player.done
    assert capture.ticks == [m.data["tick"] for m in loaded.topics["/plant/tick"]]
    for task in ("plant", "mpc", "dmdc"):
        n = player.timing[task].ran.size
        assert capture.steps[task] == list(range(n)), task
    assert len(capture.events) == loaded.count("/events")
    assert capture.models == [m.data["effective_tick"] for m in loaded.topics["/dmdc/model"]]  # every model, once


def _disturbed(result) -> bool:
    """The re-run itself skipped a step or lacked a sample during the compared steps (the
    machine stalled it): its state then differs, through no fault of the recording."""
    first = result["first_step"] or 0
    lacked = set(result["rerun_missing_sample_ticks"]) - set(result["samples_withheld"])
    return any(s >= first for s in result["rerun_skipped_steps"]) or any(t >= first * 10 for t in lacked)


@pytest.mark.realtime
def test_rerun_of_the_mpc_against_a_clean_recording_equals_it_bit_for_bit(recording, tmp_path):
    for attempt in range(2):  # a second try only when the machine stalled the re-run itself
        code, out, err = rt_target("replay", recording / "run.mcap", "--rerun-node", "mpc", "--out", tmp_path,
                                   "--json")  # fmt: skip
        result = json.loads(out) if out.startswith("{") else {}
        if code == 0 or not result or not _disturbed(result):
            break
    assert code == 0, err + out
    assert result["equal"]
    assert result["compared"] == result["recorded_commands"] == result["rerun_commands"] >= 150
    assert result["bit_identical"] == result["compared"] and result["different"] == 0
    assert [m["dmdc_step"] for m in result["models_sent"]] == [30]
    saved = json.loads((tmp_path / "comparison.json").read_text())
    assert saved["equal"] and (tmp_path / "mpc.npz").exists()


def test_comparison_is_bit_for_bit():
    from rt_target.recording.replay import Comparison

    recorded = {399: (0.1, -0.2, False), 400: (0.3, 0.4, False)}
    assert Comparison(recorded, dict(recorded)).result()["equal"]
    one_ulp = dict(recorded)
    one_ulp[400] = (np.nextafter(0.3, 1.0), 0.4, False)
    result = Comparison(recorded, one_ulp).result()
    assert not result["equal"] and result["different"] == 1 and result["first_different_step"] == 400
    missing = {399: recorded[399]}
    result = Comparison(recorded, missing).result()
    assert not result["equal"] and result["only_recorded_steps"] == [400]
    assert not Comparison({}, {}).result()["equal"]  # nothing compared is no proof


@pytest.mark.realtime
def test_replay_mistakes_get_one_line_and_exit_2(recording, tmp_path):
    code, _, err = rt_target("replay", recording / "run.mcap", "--rerun-node", "mpc", "--speed", "4")
    assert code == 2 and "Traceback" not in err
    assert err.strip().startswith("rt-target replay: error: --speed 4 with --rerun-node") and len(err.splitlines()) == 1
    bogus = tmp_path / "x.mcap"
    bogus.write_bytes(b"\x00" * 100)
    code, _, err = rt_target("replay", bogus, "--speed", "max", "--save", tmp_path / "x.rrd")
    assert code == 2 and err.strip().splitlines() == [
        f"rt-target replay: error: {bogus}: not an MCAP file (it does not start with the MCAP magic bytes)"
    ]
    code, _, err = rt_target("replay", recording / "run.mcap", "--speed", "fast", "--save", tmp_path / "x.rrd")
    assert code == 2 and "'fast': a factor > 0" in err


def _comparison_text(recorded, rerun, **facts):
    from types import SimpleNamespace

    from rt_target.recording.replay import Comparison, comparison_table

    base = {"node": "mpc", "trigger": "sample", "samples_sent": 100, "samples_withheld": [], "recorded_skipped_steps": [],
            "recorded_missing_samples": [], "rerun_skipped_steps": [], "rerun_missing_samples": 0,
            "rerun_missing_sample_ticks": [], "rerun_tet_us": None, "rerun_misses": None, "out_dir": "OUT",
            "period_ticks": 10, "tick_s": 0.001, "recording_end_tick": 70_000, "control_start_tick": 50_000}  # fmt: skip
    result = Comparison(recorded, rerun, {**base, **facts}).result()
    loaded = SimpleNamespace(run={}, path="run.mcap", clock_topic="/plant/tick")
    return result, comparison_table(result, loaded)


def test_a_long_list_of_skipped_steps_says_it_goes_on_and_names_the_one_before_the_difference():
    recorded = {s: (0.1, 0.2, False) for s in range(5000, 5100)}
    rerun = dict(recorded)
    rerun[5090] = (0.3, 0.2, False)
    skipped = list(range(100, 130)) + [5089, 6000]  # the re-run's own skips; 5089 explains the difference at 5090
    result, text = _comparison_text(recorded, rerun, rerun_skipped_steps=skipped)
    line = next(l for l in text.splitlines() if "skipped steps" in l)
    assert "…" in line and f"{len(skipped)} in all" in line and "5089" in line, line
    assert result["rerun_skipped_steps"] == skipped  # comparison.json keeps all of them


def test_nothing_compared_on_a_recording_that_ends_before_the_control_phase_says_why():
    _, text = _comparison_text({}, {}, recording_end_tick=12_300)
    verdict = next(l for l in text.splitlines() if "result:" in l)
    assert "NOTHING COMPARED" in verdict and "ends at 12.3 s" in verdict and "control phase" in verdict, verdict
    assert "50 s" in verdict and "exit status 1" in verdict, verdict
