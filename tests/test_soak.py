import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from realrun import ended_well

from rt_target.config.scenario import load_scenario
from rt_target.runtime.loop import episodes
from rt_target.apps.soak import parse_duration, soak_overlay


def test_durations_parse_with_units_and_bad_ones_are_named():
    assert parse_duration("30m") == 1800 and parse_duration("1h") == 3600 and parse_duration("90") == 90
    assert parse_duration("2.5s") == 2.5
    for bad in ("", "-3m", "5 weeks", "0"):
        with pytest.raises(ValueError, match="--duration"):
            parse_duration(bad)


def test_the_soak_scenario_repeats_the_control_phase_until_the_end(tmp_path):
    base = load_scenario()
    layer = tmp_path / "soak.toml"
    layer.write_text(soak_overlay(base, 135.0))
    soak = load_scenario([str(layer)])
    assert soak.phases.end_s == 135.0 and soak.phases.validation_end_s == base.phases.validation_end_s
    period = base.phases.end_s - base.phases.validation_end_s
    starts = [r.start_s for r in soak.rolls]
    assert starts[: len(base.rolls)] == [r.start_s for r in base.rolls]
    assert starts[len(base.rolls)] == base.rolls[0].start_s + period
    assert all(r.start_s + r.duration_s <= 135.0 for r in soak.rolls)
    with pytest.raises(ValueError, match="must reach the control phase"):
        soak_overlay(base, 30.0)


def test_misses_in_consecutive_steps_are_one_episode():
    assert episodes([]) == 0
    assert episodes([1000, 1001, 1002, 5000, 5001, 9000]) == 3


@pytest.mark.realtime
def test_a_short_soak_reports_and_gates_on_misses(tmp_path):
    out = tmp_path / "soak"
    proc = subprocess.run(
        [sys.executable, "-m", "rt_target.cli", "soak", "--duration", "51s", "--out", str(out),
         "--max-misses", "1000000", "--cyclictest", "0", "--no-record", "--beside"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert ended_well(proc.returncode, out), proc.stderr
    report = json.loads((out / "soak.json").read_text())
    assert set(report["tasks"]) == {"plant", "mpc", "dmdc"}
    plant = report["tasks"]["plant"]
    assert plant["steps"] == 51_000
    assert len(plant["miss_times_s"]) == plant["misses"]
    assert "# Soak report" in (out / "soak.md").read_text()
    gate = subprocess.run([sys.executable, "-m", "rt_target.cli", "soak", "--duration", "52s", "--max-misses", "-1"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert gate.returncode == 2 and "--max-misses -1" in gate.stderr
    beside = report["cyclictest"]["during"]
    if os.geteuid() != 0:  # the tasks themselves were not pinned: nothing to stand beside
        return
    seen = beside["cpus"][str(report["cores"]["plant"])]
    if shutil.which("cyclictest") is None:
        assert "not found" in seen["reason"]
        return
    assert seen["available"], seen
    assert seen["samples"] > 40_000  # it ran beside the plant for the whole loop
    for task in ("plant", "mpc", "dmdc"):
        told = beside["tasks"][task]
        assert told["miss_episodes"] == report["tasks"][task]["miss_episodes"]
        assert told["machine"] + told["ours"] == told["miss_episodes"] and len(told["ours_at_s"]) == told["ours"]
    assert "with cyclictest stalled on CPU" in (out / "soak.md").read_text()


def _report(**changes):
    task = {"steps": 1000, "misses": 0, "miss_episodes": 0, "late_wakeups": 0, "late_wakeup_episodes": 0,
            "tet_us_max": 50.0, "tet_us_p99": 20.0, "latency_us_max": 30.0, "latency_us_p99": 10.0, "miss_times_s": []}  # fmt: skip
    report = {"duration_s": 600.0, "run_dir": "RUN", "load": None, "what_ran": "one real-time run",
              "tasks": {"plant": task}, "cyclictest": None,
              "machine": {"loadavg_start": [9.1, 8.0, 7.5], "loadavg_end": [8.7, 8.4, 7.9], "cpus": 2,
                          "busy_fraction": 0.74, "other_fraction": 0.41, "steal_fraction": 0.06},
              "control": {"ok": True, "why": [], "flown_by": "mpc"}}  # fmt: skip
    report.update(changes)
    return report


def test_the_soak_report_gives_the_load_measured_not_an_idle_machine():
    from rt_target.apps.soak import soak_markdown

    text = soak_markdown(_report())
    line = next(l for l in text.splitlines() if l.startswith("- Load"))
    assert "idle" not in line and "none added" in line, line
    machine = next(l for l in text.splitlines() if l.startswith("- The machine"))
    assert "9.10" in machine and "8.70" in machine and "74 %" in machine and "41 %" in machine and "6 %" in machine, machine


def test_the_soak_report_says_whether_the_control_phase_was_flown_ok():
    from rt_target.apps.soak import soak_markdown

    assert "- Control phase: OK, flown by mpc throughout." in soak_markdown(_report())
    bad = soak_markdown(_report(control={"ok": False, "why": ["the aircraft departed at 70.000 s (tick 70000): |beta| > 20 deg"]}))
    assert "- Control phase: NOT OK: the aircraft departed at 70.000 s" in bad


def test_the_soak_help_and_the_readme_give_its_shortest_duration():
    from inprocess import cli

    start = load_scenario().phases.validation_end_s
    help_text = " ".join(cli("soak", "--help").stdout.split())
    assert f"longer than {start:g} s" in help_text, help_text
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    row = next(l for l in readme.splitlines() if l.startswith("| `rt-target soak"))
    assert f"longer than {start:g} s" in row, row
