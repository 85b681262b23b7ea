"""tools/c_task_floor.py: the C task of the plant's shape runs, is timed, and its misses told."""

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import c_task_floor  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")


@pytest.mark.realtime
def test_the_c_task_runs_its_ticks_and_every_miss_episode_is_told_one_way_or_the_other():
    report = c_task_floor.measure(cpu=0, priority=0, pages=64, seconds=2)
    assert report["seconds"] == pytest.approx(2.0)
    assert 0 < report["work_us"]["median"] <= report["work_us"]["p99"] <= report["work_us"]["max"]
    assert report["misses"] >= 0
    told = report.get("told")
    if told is not None:  # cyclictest installed (the project's setup installs it)
        assert told["machine"] + told["ours"] == told["miss_episodes"]
        assert len(told["ours_at_s"]) == told["ours"] and all(0 <= t <= 2 for t in told["ours_at_s"])


def test_a_cpu_the_machine_does_not_have_is_refused_by_name(capsys):
    with pytest.raises(SystemExit):
        c_task_floor.main(["--cpu", "4096", "--seconds", "1"])
    assert "--cpu 4096: this machine offers CPUs" in capsys.readouterr().err
