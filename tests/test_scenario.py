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


# ---------------------------------------------------------------- layers of one's own tasks
# A user's controller in a folder of their own, laid over the default in layers.
CONTROLLER = '''
from rt_target.core.signals import MpcCommand
from rt_target.core.task import Input


class Proportional:
    inputs = {"sample": Input("sample", "trigger")}
    outputs = {"command": "command"}
    config_table = "gains"

    @staticmethod
    def parse_config(reader, entry, graph):
        gains = {"k_p": reader.number("k_p")}
        reader.done()
        return gains

    def __init__(self, scenario, entry):
        self.k_p = scenario.config_of(entry.name)["k_p"]

    def initial_state(self):
        return 0

    def step(self, state, inputs):
        sample, release = inputs["sample"], inputs["release"]
        da = self.k_p * (sample.p_com - sample.y[1])
        return state + 1, {"command": MpcCommand(release.step, release.effective_tick, (da, 0.0))}

    def report(self, state):
        return {"commands": state}


class Faster(Proportional):
    pass
'''

OWN_CONTROLLER = '''
[tasks.mine]
factory = "controller.py:Proportional"
rate_hz = 50
core = 0
inputs = { sample = "plant" }

[tasks.mpc]
enabled = false

[tasks.plant]
inputs = { command = "mine" }

[gains]
k_p = -0.8
'''


def layers(tmp_path, *texts) -> list[str]:
    """The controller module, and each text as a layer file beside it (in order)."""
    (tmp_path / "controller.py").write_text(CONTROLLER)
    paths = []
    for i, text in enumerate(texts):
        path = tmp_path / f"layer{i}.toml"
        path.write_text(text)
        paths.append(str(path))
    return paths


def test_a_later_layer_changing_a_tasks_factory_keeps_the_earlier_layers_schedule(tmp_path):
    s = load_scenario(layers(tmp_path, OWN_CONTROLLER, '[tasks.mine]\nfactory = "controller.py:Faster"\n'
                                                       'inputs = { sample = "plant" }\n'))
    entry = s.graph["mine"]
    assert entry.factory.endswith("controller.py:Faster") and s.graph.task_class("mine").__name__ == "Faster"
    assert (entry.rate_hz, entry.core, entry.inputs) == (50, 0, {"sample": "plant"})


def test_a_factory_change_starts_the_tasks_inputs_afresh_as_they_are_the_new_classs(tmp_path):
    # The default's MPC reads a model; a controller in its place that does not is fine
    # without restating the MPC's schedule.
    s = load_scenario(layers(tmp_path, '[tasks.mpc]\nfactory = "controller.py:Proportional"\n'
                                       'inputs = { sample = "plant" }\n\n[gains]\nk_p = -0.8\n'))
    entry = s.graph["mpc"]
    assert (entry.rate_hz, entry.priority, entry.inputs) == (100, 70, {"sample": "plant"})
    assert "dmdc" not in s.graph.active_names


def test_a_later_layer_may_disable_a_task_an_earlier_one_added(tmp_path):
    s = load_scenario(layers(tmp_path, OWN_CONTROLLER, "[tasks.mine]\nenabled = false\n",
                             '[tasks.plant]\ninputs = { command = "" }\n'))  # fmt: skip
    assert not s.graph["mine"].enabled and s.controller == "classic"


def test_a_later_layer_may_connect_an_input_an_earlier_one_left_out(tmp_path):
    text = OWN_CONTROLLER.replace('inputs = { sample = "plant" }', "")
    s = load_scenario(layers(tmp_path, text, '[tasks.mine]\ninputs = { sample = "plant" }\n'))
    assert s.graph["mine"].inputs == {"sample": "plant"}


def test_a_task_of_ones_own_named_after_a_builtin_leaves_the_builtins_table_alone(tmp_path):
    # Named mpc, in the MPC's place: the default's [mpc] table, which nothing reads now,
    # is no error of the user's.
    s = load_scenario(layers(tmp_path, OWN_CONTROLLER.replace("mine", "mpc").replace("[tasks.mpc]\nenabled = false\n", "")))
    assert s.graph.task_class("mpc").__name__ == "Proportional" and s.controller == "mpc"
    assert s.config_of("mpc") == {"k_p": -0.8}


def test_a_table_of_the_users_own_that_nothing_reads_is_still_refused(tmp_path):
    with pytest.raises(ScenarioError, match="unknown key 'gainz'"):
        load_scenario(layers(tmp_path, OWN_CONTROLLER + "\n[gainz]\nk_p = 1.0\n"))


def test_a_disabled_task_is_not_held_to_the_clocks_rate(tmp_path):
    # The default's classical-law task (1000 Hz, disabled) must not break a 500 Hz plant.
    s = load_scenario(layers(tmp_path, "[tasks.plant]\nrate_hz = 500\n"))
    assert s.tick_hz == 500 and s.period_ticks("mpc") == 5
    with pytest.raises(ScenarioError, match=r"tasks\.claw\.rate_hz = 1000: the period must be a whole multiple"):
        s.with_run_options(controller="claw")  # enabled, it is held to it


def test_an_output_of_an_unknown_signal_is_blamed_on_the_task_that_declares_it(tmp_path):
    paths = layers(tmp_path, OWN_CONTROLLER)
    module = tmp_path / "controller.py"
    module.write_text(module.read_text().replace('outputs = {"command": "command"}', 'outputs = {"command": "comand"}'))
    with pytest.raises(ScenarioError) as info:
        load_scenario(paths)
    message = str(info.value)
    assert "tasks.mine.factory" in message and "'comand'" in message and "command" in message
    assert "tasks.plant" not in message
