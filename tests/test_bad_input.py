"""A user's mistakes get one clear message and no traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "rt_target.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[mpc]\ninput_limits_deg = [0.0, 30.0]\n", "mpc.input_limits_deg"),
        ("[mpc]\nrate_limits_dps = [80.0, -1.0]\n", "mpc.rate_limits_dps"),
        ("[mpc]\noutput_weights = [0.0, 0.0, 0.0, 0.0]\n", "at least one weight must be > 0"),
        ("[mpc]\nrate_weights = [0.0, 0.2]\n", "mpc.rate_weights"),
        ("[mpc]\nprediction_horizon = 4\ncontrol_horizon = 8\n", "prediction_horizon = 4"),
        ("[rates]\nmpc_hz = 300\n", "whole multiple of the plant period"),
        ('[noise]\ncase = "loud"\n', "noise.case = 'loud'"),
        ("[controls]\n", "unknown key 'controls'"),
        ("this is = = not toml\n", "not valid TOML"),
    ],
)
def test_bad_scenario_files_fail_before_anything_runs(tmp_path, text, fragment):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    for command in (["sim"], ["run", "--out", str(tmp_path / "out")]):
        proc = cli(*command, "--scenario", str(bad))
        assert proc.returncode == 2, proc.stderr
        assert fragment in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "pids.json").exists()  # nothing was started


def test_a_core_map_naming_missing_cpus_warns_once_and_runs_unpinned(tmp_path):
    scenario = tmp_path / "cores.toml"
    scenario.write_text(Path(SHORT).read_text() + "\n[cores]\nplant = 64\nmpc = 0\ndmdc = 0\n")
    proc = cli("run", "--scenario", str(scenario), "--duration", "1", "--out", str(tmp_path / "out"), "--no-record")
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "cores.plant = 64" in line]
    assert len(warnings) == 1 and "runs unpinned" in warnings[0]


def test_unknown_command_line_values_are_refused(tmp_path):
    proc = cli("sim", "--noise", "loud")
    assert proc.returncode == 2 and "invalid choice: 'loud'" in proc.stderr
    proc = cli("run", "--duration", "-3", "--out", str(tmp_path))
    assert proc.returncode == 2 and "--duration -3" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli("sim", "--scenario", str(tmp_path / "missing.toml"))
    assert proc.returncode == 2 and "cannot read scenario file" in proc.stderr and "built-in scenarios" in proc.stderr
