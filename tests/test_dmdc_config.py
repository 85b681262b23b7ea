"""The [dmdc] keys of a scenario file."""

import pytest

from rt_target.config.scenario import ScenarioError, load_scenario


def load(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_scenario(path)


def test_plain_dmdc_is_selectable(tmp_path):
    sc = load(tmp_path, '[dmdc]\ninput_sampling = "instant"\nsensor_alignment = "none"\nnuisance_terms = []\n')
    cfg = sc.config_of("dmdc")
    assert (cfg.input_sampling, cfg.sensor_alignment, cfg.nuisance_terms) == ("instant", "none", ())


@pytest.mark.parametrize(
    "line, message",
    [
        ('input_sampling = "average"', 'dmdc.input_sampling = \'average\': must be one of "instant"'),
        ('sensor_alignment = "ideal"', "dmdc.sensor_alignment = 'ideal': must be one of"),
        ('nuisance_terms = ["beta4"]', "dmdc.nuisance_terms = \\['beta4'\\]: must be a list of distinct names"),
        ('nuisance_terms = ["beta2", "beta2"]', "must be a list of distinct names"),
        ("nuisance_terms = \"beta2\"", "must be a list"),
        ("rank = -1", "dmdc.rank = -1: must be an integer >= 0"),
    ],
)
def test_bad_dmdc_values_are_refused_naming_the_key(tmp_path, line, message):
    with pytest.raises(ScenarioError, match=message):
        load(tmp_path, f"[dmdc]\n{line}\n")
