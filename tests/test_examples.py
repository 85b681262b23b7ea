"""The examples: tasks of one's own (examples/<name>/: a module and a scenario each) fly in
the lockstep engine and in a real run, recorded and re-run like the built-in tasks, and
nothing outside their folder names them."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from realrun import ended_well

from rt_target.config.scenario import load_scenario
from rt_target.sim.engine import simulate

ROOT = Path(__file__).resolve().parent.parent
LQR = str(ROOT / "examples" / "lqr" / "scenario.toml")
PLAIN_DMD = str(ROOT / "examples" / "plain_dmd" / "scenario.toml")
SHORT = str(ROOT / "tests" / "scenarios" / "short.toml")
TRAINING_END_TICK = 25_200  # the default scenario's training, and the two releases that publish its model


def test_nothing_outside_an_example_names_it():
    names = re.compile(r"\b(lqr|LqrTask|plain_dmd|PlainDmdTask|jsbsim|F16PlantTask)\b")
    for package in ("rt_target", "plant_node", "mpc_node", "dmdc_node"):
        for path in (ROOT / package).rglob("*.py"):
            assert not names.search(path.read_text()), path
        for path in (ROOT / package).rglob("*.toml"):
            assert not names.search(path.read_text()), path


def test_plain_dmd_finds_the_model_the_builtin_dmdc_finds_configured_as_the_thesis_states_it(tmp_path):
    builtin_plain = tmp_path / "plain.toml"
    builtin_plain.write_text('[dmdc]\ninput_sampling = "instant"\nsensor_alignment = "none"\nnuisance_terms = []\n')
    ours = simulate(load_scenario(PLAIN_DMD), end_tick=TRAINING_END_TICK)
    builtin = simulate(load_scenario(str(builtin_plain)), end_tick=TRAINING_END_TICK)
    [mine], [theirs] = ours.outputs["plain_dmd"], builtin.outputs["dmdc"]
    assert mine.effective_tick == theirs.effective_tick == 25_100
    # The same least squares on the same instant samples; the built-in leaves out the last
    # pair (its snapshot is the interval a frame closes), so they differ in that pair alone.
    assert np.max(np.abs(mine.model.A - theirs.model.A)) < 1e-4
    assert np.max(np.abs(mine.model.B - theirs.model.B)) < 1e-4
    assert mine.model.dt_s == theirs.model.dt_s == 0.1
    report = ours.reports["plain_dmd"]
    assert report["published"] and set(report["mode_error_pct"]) == {"dutch_roll", "roll", "spiral"}


def test_the_lqr_flies_the_control_phase_within_the_limits_on_the_discovered_model():
    scenario = load_scenario([SHORT, LQR])
    assert scenario.controller == "lqr" and "mpc" not in scenario.graph.active_names
    result = simulate(scenario)
    commands = [c for c in result.outputs["lqr"] if c is not None]
    assert commands and result.commands == commands
    u = np.degrees([c.command for c in commands])
    assert np.all(np.abs(u) <= np.array([25.0, 30.0]) + 1e-9)
    assert np.all(np.abs(np.diff(u, axis=0)) <= np.array([80.0, 120.0]) * 0.01 + 1e-9)
    report = result.reports["lqr"]
    assert report["model_step"] is not None and report["steps_without_model"] == 0 and report["gain"]
    # The commands act at the LQR's effective ticks: one 10 ms period after each release.
    assert all(c.effective_tick % 10 == 0 for c in commands)
    assert result.trace.command[commands[0].effective_tick].tolist() == list(commands[0].command)


def test_the_lqr_design_stabilises_the_model_it_was_designed_on():
    from plant_node.linearize import true_discrete_model
    from rt_target.core.task import entry_of

    scenario = load_scenario(LQR)
    cls = scenario.graph.task_class("lqr")
    task = cls(scenario, entry_of(scenario, cls, scenario.graph["lqr"]))
    model = true_discrete_model(0.1).to_continuous().discretize(0.01)
    K = task.design(true_discrete_model(0.1))
    A = np.zeros((6, 6))
    A[:4, :4], A[4:, 4:] = model.A, np.eye(2)
    A[4, 0] = A[5, 1] = -0.01
    B = np.vstack([model.B, np.zeros((2, 2))])
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0


def test_an_example_flies_again_bit_for_bit():
    scenario = load_scenario([SHORT, LQR])
    first, second = simulate(scenario), simulate(scenario)
    assert np.array_equal(first.trace.plant_state, second.trace.plant_state)


# ---------------------------------------------------------------- real runs

def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "rt_target.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.realtime
@pytest.mark.parametrize("example, task, signal", [(LQR, "lqr", "command"), (PLAIN_DMD, "plain_dmd", "model")])
def test_an_example_runs_in_real_time_recorded_and_its_task_re_runs_against_the_recording(tmp_path, example, task,
                                                                                           signal):
    out = tmp_path / "run"
    proc = run_cli("run", "--scenario", SHORT, "--scenario", example, "--out", str(out))
    assert ended_well(proc.returncode, out), proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert task in summary["tasks"] and summary["tasks"][task]["steps"] > 0
    assert summary["compared_ticks"] == 6000
    if summary["first_transfer_miss_tick"] is None:
        assert summary["lockstep_match"] == 0.0, summary

    from rt_target.recording.messages import load

    loaded = load(out / "run.mcap")
    assert loaded.topics.get(f"/{task}/{signal}"), sorted(loaded.topics)
    # The task's own module went with the recording: the re-run needs nothing else.
    rerun = run_cli("replay", str(out / "run.mcap"), "--rerun-node", task, "--no-realtime", "--json",
                    "--out", str(tmp_path / "rerun"))  # fmt: skip
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    comparison = json.loads(rerun.stdout)
    assert comparison["node"] == task and comparison["signal"] == signal and comparison["equal"], comparison
