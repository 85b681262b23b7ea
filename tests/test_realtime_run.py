"""Real runs of the real node processes, on a short scenario."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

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
    """With no command missed, the real-time plant equals the lockstep one; with misses,
    it equals it at least up to the first tick a missed command would have acted."""
    plant = summary["transfers"]["plant"]
    if plant.get("missing_commands", 0) == 0 and plant.get("late_commands", 0) == 0:
        assert summary["lockstep_match"] <= 1e-9, summary["first_differing_tick"]
    else:
        first_miss = min(summary.get("missing_command_ticks", [summary["first_differing_tick"]]))
        assert summary["first_differing_tick"] >= first_miss


def test_classic_run_is_bit_identical_to_lockstep(tmp_path):
    proc, summary = rt_run(tmp_path, "--controller", "classic", "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    assert summary["tasks"]["plant"]["steps"] == 2000
    assert summary["lockstep_match"] == 0.0 and summary["bit_identical"]
    for key in ("p50", "p99", "max"):
        assert summary["tasks"]["plant"]["tet_us"][key] > 0
        assert summary["tasks"]["plant"]["latency_us"][key] >= 0
