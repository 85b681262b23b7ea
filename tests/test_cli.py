import json
import subprocess
import sys

import numpy as np
import pytest

from inprocess import cli


def run_cli(*args):
    proc = cli(*args)
    return proc.returncode, proc.stdout, proc.stderr


def test_model_json_has_a_b_and_eigenvalues():
    code, out, _ = run_cli("model", "--json")
    data = json.loads(out)
    assert code == 0
    assert np.array(data["A"]).shape == (4, 4) and np.array(data["B"]).shape == (4, 2)
    assert len(data["eigenvalues"]) == 4 and all(len(e) == 2 for e in data["eigenvalues"])


def test_model_table_is_readable():
    code, out, _ = run_cli("model")
    assert code == 0 and "dutch_roll" in out and "eq 4.30" in out


def test_sim_classic_json_and_out_dir(tmp_path):
    code, out, err = run_cli("sim", "--controller", "classic", "--noise", "clean", "--json", "--out", str(tmp_path))
    assert code == 0
    data = json.loads(out)
    m = data["metrics"]
    for key in ("tau_r_s", "p_max_dps", "beta_max_deg"):
        assert isinstance(m[key], float)
    assert set(m["ce_deg_s"]) == {"da", "dr"} and set(m["cre_deg"]) == {"da", "dr"}
    assert data["sim_s"] == 70.0 and data["wall_s"] > 0
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["tick", "t_s", "phase"] and "p_rad_s" in header
    rows = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    assert rows.shape == (70_000, len(header))
    assert json.loads((tmp_path / "summary.json").read_text())["metrics"] == m


def test_bad_scenario_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[mpc]\nprediction_horizon = 3\n")
    code, out, err = run_cli("sim", "--scenario", str(bad))
    assert code == 2
    assert err.count("\n") == 1 and "prediction_horizon = 3" in err and "Traceback" not in err


def test_console_script_entry_point_runs():
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "model", "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "eigenvalues" in json.loads(proc.stdout)


def test_a_run_that_fails_to_start_leaves_no_cyclictest_beside_behind(monkeypatch):
    # An orphaned witness keeps waking above the next run's tasks every 200 us: it must be
    # stopped on every way out of a run, a Ctrl-C during start-up or a launcher error.
    from types import SimpleNamespace

    from rt_target import cli
    from rt_target.witness import beside

    stopped = []
    witness = SimpleNamespace(stop=lambda: stopped.append(True) or {})
    monkeypatch.setattr(beside, "start_beside", lambda launcher: {1: witness})

    def run():
        raise KeyboardInterrupt

    launcher = SimpleNamespace(warnings=[], command="run", run=run, request_stop=lambda why: None,
                               config=SimpleNamespace(clock="plant", nodes={"plant": SimpleNamespace(cpu=1)}))  # fmt: skip
    with pytest.raises(KeyboardInterrupt):
        cli._execute(launcher, SimpleNamespace(clear=lambda: None), 0, cli.StopSignals(), beside=True)
    assert stopped == [True]


@pytest.mark.parametrize("rate_hz", [1000, 2000, 3000, 5000])
def test_timeseries_csv_gives_each_tick_its_own_time_at_any_plant_rate(tmp_path, rate_hz):
    """t_s is k / rate_hz, written with enough decimals that no two ticks share a time
    (at 2 kHz, 3 decimals gave pairs of ticks the same t_s)."""
    from plant_node.trace import CSV_COLUMNS, Trace

    n = 50
    trace = Trace(1.0 / rate_hz, np.arange(n), np.zeros(n, int), np.zeros((n, 16)), np.zeros((n, 6)), np.zeros((n, 2)),
                  np.zeros(n), np.zeros(n))  # fmt: skip
    rows = np.loadtxt(trace.save_csv(tmp_path / "timeseries.csv"), delimiter=",", skiprows=1)
    t_s = rows[:, CSV_COLUMNS.index("t_s")]
    assert np.unique(t_s).size == n
    assert np.allclose(t_s, np.arange(n) / rate_hz, rtol=0, atol=1e-10)


@pytest.mark.parametrize("args, typed, meant", [
    (["sim", "--nosie", "clean"], "--nosie", "--noise"),
    (["sim", "--cont", "classic"], "--cont", "--controller"),  # an abbreviation: refused, not guessed
    (["bench", "--quik"], "--quik", "--quick"),
    (["study", "--seed", "3"], "--seed", "--seeds"),
])
def test_a_misspelled_option_gets_its_commands_usage_and_a_suggestion(args, typed, meant):
    code, out, err = run_cli(*args)
    assert code == 2 and out == ""
    assert f"usage: rt-target {args[0]} " in err, err  # the command's usage, not the top level's
    assert f"unrecognized arguments: {typed}" in err and f"did you mean {meant}?" in err, err
    assert "Traceback" not in err


def test_an_abbreviated_top_level_option_is_refused():
    code, _, err = run_cli("--vers")
    assert code == 2 and "--vers" in err and "did you mean --version?" in err


def test_a_misspelled_command_gets_a_suggestion():
    code, _, err = run_cli("smi", "--json")
    assert code == 2 and "invalid choice: 'smi'" in err and "did you mean sim?" in err, err
