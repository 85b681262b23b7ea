"""Small things a user meets: every command's --help says what it does with examples, the
run's --duration takes units as soak's does, a --cyclictest that cannot run says so, the
table names the recording, an unpinned node is not "CPU None", and a soak refused for a bad
argument leaves no folder behind."""

import json
from pathlib import Path

import pytest

from inprocess import cli
from rt_target.cli import build_parser, run_duration
from rt_target.core.errors import UsageError
from rt_target.reports.tables import run_files

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


def test_every_command_says_what_it_does_and_shows_examples():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, command in sub.choices.items():
        text = command.format_help()
        assert command.description and len(command.description) > 20, name
        assert "examples:" in text and f"rt-target {name}" in text.split("examples:")[1], name


@pytest.mark.parametrize("text, seconds", [("45", 45.0), ("90s", 90.0), ("2m", 120.0), ("1h", 3600.0), ("2.5", 2.5)])
def test_a_runs_duration_takes_seconds_or_units(text, seconds):
    assert run_duration(text) == seconds


def test_a_runs_duration_of_nonsense_is_one_line():
    with pytest.raises(UsageError, match="--duration 'ten': use a number of seconds or a suffix s, m or h"):
        run_duration("ten")


def test_the_files_line_names_the_recording_when_there_is_one():
    assert "run.mcap" in run_files({"recording": {"messages": 10}})
    assert "run.mcap" not in run_files({"recording": None})


def test_a_soak_refused_for_a_bad_scenario_leaves_no_folder(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[phases]\nend_s = -1\n")
    out = tmp_path / "soak"
    proc = cli("soak", "--duration", "2m", "--scenario", bad, "--out", out)
    assert proc.returncode == 2 and "end_s" in proc.stderr
    assert not out.exists()


@pytest.mark.realtime
def test_an_unpinned_run_says_cyclictest_did_not_run_and_never_cpu_none(tmp_path):
    out = tmp_path / "run"
    proc = cli("run", "--scenario", SHORT, "--duration", "1", "--no-realtime", "--cyclictest", "1", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "--cyclictest 1: not run: the clock task is not pinned" in proc.stderr
    assert "CPU None" not in proc.stdout + proc.stderr
    assert "cyclictest: not run" in proc.stdout and "run.mcap" in proc.stdout.split("files:")[1]
    assert json.loads((out / "summary.json").read_text())["cyclictest"]["not_run"].startswith("the clock task")
