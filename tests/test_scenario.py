import numpy as np
import pytest

from rt_target.config.scenario import ScenarioError, load_scenario


def write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_default_scenario_loads_with_the_thesis_numbers(default_scenario):
    s = default_scenario
    assert (s.phases.training_end_s, s.phases.validation_end_s, s.phases.end_s) == (25.0, 50.0, 70.0)
    assert tuple(s.graph[name].rate_hz for name in ("plant", "mpc", "dmdc")) == (1000, 100, 10)
    assert (s.period_ticks("mpc"), s.period_ticks("dmdc"), s.total_ticks) == (10, 100, 70_000)
    assert (s.graph["plant"].core, s.graph["mpc"].core, s.graph["dmdc"].core) == (1, 0, 0)
    assert s.graph.clock.name == "plant" and s.controller == "mpc"
    mpc = s.config_of("mpc")
    assert (mpc.prediction_horizon, mpc.control_horizon) == (40, 10)
    assert {sw.surface for sw in s.sweeps} == {"da", "dr"}
    assert s.phase_at_tick(24_999) == "training" and s.phase_at_tick(25_000) == "validation"
    assert s.phase_at_tick(50_000) == "control"


def test_a_file_overrides_only_what_it_names(tmp_path):
    s = load_scenario(write(tmp_path, '[noise]\ncase = "high"\nseed = 7\n'))
    assert (s.noise.case, s.noise.seed) == ("high", 7)
    assert s.tick_hz == 1000 and s.graph == load_scenario().graph


@pytest.mark.parametrize(
    "text, fragments",
    [
        ("[mpc]\nprediction_horizon = 5\n", ["mpc.prediction_horizon = 5", "control_horizon (10)"]),
        ("[tasks.mpc]\nrate_hz = 300\n", ["tasks.mpc.rate_hz = 300", "whole multiple", "500"]),
        ("[tasks.dmdc]\nrate_hz = 0\n", ["tasks.dmdc.rate_hz = 0", "> 0"]),
        ("[rates]\nmpc_hz = 100\n", ["unknown key 'rates'", "[tasks.<name>] rate_hz"]),
        ("[tasks.mpc]\nspeed = 3\n", ["unknown key 'tasks.mpc.speed'", "rate_hz"]),
        ("[tasks.mpc]\npolicy = \"later\"\n", ["tasks.mpc.policy = 'later'", "catch_up"]),
        ("[tasks.mpc]\nfactory = \"no_such_module:Task\"\nrate_hz = 100\n", ["tasks.mpc.factory", "cannot import"]),
        ("[tasks.mpc]\ninputs = { sample = \"nobody\" }\n", ["tasks.mpc.inputs.sample = 'nobody'", "no such enabled task"]),
        ('[noise]\ncase = "loud"\n', ["noise.case = 'loud'", '"clean", "medium", "high"']),
        ("[mpc]\nrate_weights = [0.2, -1]\n", ["mpc.rate_weights", "> 0"]),
        ("[mpc]\ninput_limits_deg = [25]\n", ["mpc.input_limits_deg", "list of 2 numbers"]),
        ("[mpc]\ncontrol_horizon = 2.5\n", ["mpc.control_horizon = 2.5", "integer"]),
        ("[mpc]\nhorizon = 3\n", ["unknown key 'mpc.horizon'", "prediction_horizon"]),
        ("[plant]\nmass = 3\n", ["unknown key 'plant'", "tasks"]),
        ("[phases]\nvalidation_end_s = 20.0\n", ["training_end_s <= validation_end_s"]),
        ("[tasks.plant]\ncore = -1\n", ["tasks.plant.core = -1", ">= 0"]),
        ("[[control.roll]]\nstart_s = 10.0\nduration_s = 2.0\np_com_dps = 30.0\n", ["control.roll[0].start_s = 10.0", "control phase"]),
        ("[[training.sweep]]\nsurface = \"elevator\"\nstart_s = 0.0\nduration_s = 1.0\nf0_hz = 1.0\nf1_hz = 2.0\namplitude_deg = 1.0\n", ["training.sweep[0].surface = 'elevator'", '"da", "dr"']),
        ("[noise\ncase = 1\n", ["not valid TOML"]),
    ],
)
def test_bad_values_get_one_message_naming_key_value_and_what_is_allowed(tmp_path, text, fragments):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    for fragment in fragments:
        assert fragment in str(info.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_default_excitation_keeps_the_aircraft_near_its_linear_regime(classic_run):
    """docs/model.md: about |phi| < 30 deg and |beta| < 5 deg during training and validation."""
    trace = classic_run.trace
    before_control = trace.phase < 2
    x_deg = np.degrees(np.abs(trace.x[before_control]))
    assert x_deg[:, 3].max() < 30.0
    assert x_deg[:, 0].max() < 5.0
    # and it does excite the aircraft (a sweep per surface is seen in p and in r)
    assert x_deg[:, 1].max() > 5.0 and x_deg[:, 2].max() > 1.0
