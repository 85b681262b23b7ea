"""A user's mistakes get one clear message and no traceback."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from inprocess import cli

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


def cli_process(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "rt_target.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[mpc]\ninput_limits_deg = [0.0, 30.0]\n", "mpc.input_limits_deg"),
        ("[mpc]\nrate_limits_dps = [80.0, -1.0]\n", "mpc.rate_limits_dps"),
        ("[mpc]\noutput_weights = [0.0, 0.0, 0.0, 0.0]\n", "at least one weight must be > 0"),
        ("[mpc]\nrate_weights = [0.0, 0.2]\n", "mpc.rate_weights"),
        ("[mpc]\nprediction_horizon = 4\ncontrol_horizon = 8\n", "prediction_horizon = 4"),
        ("[tasks.mpc]\nrate_hz = 300\n", "whole multiple of the clock task's (plant, 1000 Hz)"),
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
    assert not (tmp_path / "out").exists()  # nothing was started, and no empty run directory is left behind


@pytest.mark.realtime
def test_a_core_map_naming_missing_cpus_warns_once_and_runs_unpinned(tmp_path):
    scenario = tmp_path / "cores.toml"
    scenario.write_text(Path(SHORT).read_text() + "\n[tasks.plant]\ncore = 64\n")
    proc = cli_process("run", "--scenario", str(scenario), "--duration", "1", "--out", str(tmp_path / "out"), "--no-record")
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "tasks.plant.core = 64" in line]
    assert len(warnings) == 1 and "runs unpinned" in warnings[0]


def test_unknown_command_line_values_are_refused(tmp_path):
    proc = cli("sim", "--noise", "loud")
    assert proc.returncode == 2 and "invalid choice: 'loud'" in proc.stderr
    proc = cli("run", "--duration", "-3", "--out", str(tmp_path))
    assert proc.returncode == 2 and "--duration -3" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli("sim", "--scenario", str(tmp_path / "missing.toml"))
    assert proc.returncode == 2 and "cannot read scenario file" in proc.stderr and "built-in scenarios" in proc.stderr


# ---------------------------------------------------------------- inputs that used to slip through


def one_line(proc, fragment: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert fragment in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_a_scenario_that_is_not_utf8_names_the_file(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("name = \"caf\xe9\"\n".encode("latin-1"))
    for command in (["sim"], ["run", "--out", str(tmp_path / "out")]):
        one_line(cli(*command, "--scenario", str(bad)), f"{bad}: not UTF-8 text")


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[mpc]\nprediction_horizon = 1000000\n", "mpc.prediction_horizon = 1000000: must be an integer <= 1000"),
        ("[mpc]\ncontrol_horizon = 400\nprediction_horizon = 400\n", "mpc.control_horizon = 400: must be an integer <= 50"),
        ("[dmdc]\nrank = 13\n", "dmdc.rank = 13: must be 0..12"),
        ("[tasks.plant]\nrate_hz = 1000000\n", "tasks.plant.rate_hz = 1000000: must be an integer <= 10000"),
        ("[control]\nbeta_com_deg = 1e300\n", "control.beta_com_deg = 1e+300: must lie within +-10 deg"),
        ("[[control.roll]]\nstart_s = 52.0\nduration_s = 1.0\np_com_dps = 900.0\n", "within +-180 deg/s"),
        ("[[training.sweep]]\nsurface = \"da\"\nstart_s = 0.0\nduration_s = 5.0\nf0_hz = 0.2\nf1_hz = 1.0\n"
         "amplitude_deg = 40.0\n", "training.sweep[0].amplitude_deg = 40.0: must lie within the da actuator's"),
        ("[mpc]\ninput_limits_deg = [40.0, 30.0]\n", "must be <= the actuator's position limit 25 deg"),
        ("[control]\nreversion = \"panic\"\n", "control.reversion = 'panic'"),
    ],
)
def test_values_beyond_what_can_work_are_refused_with_the_bound(tmp_path, text, fragment):
    bad = tmp_path / "big.toml"
    bad.write_text(text)
    one_line(cli("sim", "--scenario", str(bad)), fragment)


def test_the_documented_noise_sigma_override_is_accepted(tmp_path):
    from rt_target.config.scenario import load_scenario

    layer = tmp_path / "sigma.toml"
    layer.write_text("[noise]\ncase = \"high\"\nsigma = [0.0056, 0.02, 0.071]\n")
    assert load_scenario(str(layer)).noise.sigma == (0.0056, 0.02, 0.071)


@pytest.mark.parametrize("duration", ["inf", "nan", "1e-4", "0"])
def test_a_duration_that_cannot_run_is_refused(tmp_path, duration):
    one_line(cli("run", "--duration", duration, "--out", str(tmp_path / "out")), f"--duration {float(duration):g}")
    assert not (tmp_path / "out" / "pids.json").exists()


@pytest.mark.parametrize("command", ["run", "sim"])
def test_an_out_that_is_a_file_or_cannot_be_written_is_refused(tmp_path, command):
    a_file = tmp_path / "file"
    a_file.write_text("")
    one_line(cli(command, "--out", str(a_file), "--duration", "1") if command == "run" else cli(command, "--out", str(a_file)),
             "exists and is not a directory")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.geteuid() == 0:  # root writes anywhere; a read-only bind of it then
            target = Path("/proc/rt-target-cannot-write")
        else:
            target = locked / "out"
        args = ["--duration", "1"] if command == "run" else []
        one_line(cli(command, "--out", str(target), *args), "--out")
    finally:
        locked.chmod(0o700)


@pytest.mark.parametrize("command", [["tet"], ["replay", "--save", "x.rrd"]])
def test_readers_refuse_what_is_not_a_regular_file_at_once(tmp_path, command):
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)
    one_line(cli(*command[:1], str(fifo), *command[1:]), "not a regular file")


def test_a_zero_tail_ends_the_stream_at_once(tmp_path):
    """The MCAP magic, then 64 MB of zeros (a preallocated file whose writer died): read in
    under a few seconds, where stepping through the zeros took about a minute."""
    import time

    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        f.write(b"\x89MCAP0\r\n")
        f.truncate(64 << 20)
    started = time.monotonic()
    proc = cli("tet", str(path))
    assert time.monotonic() - started < 10
    one_line(proc, "no complete chunk could be read")
