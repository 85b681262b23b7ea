"""The DMDc task on the default scenario's measurements (dmdc_node/task.py)."""

from pathlib import Path
import json
from dataclasses import replace

import numpy as np
import pytest

from dmdc_node.replay import frames, replay
from dmdc_node.task import DmdcTask
from rt_target.config.scenario import load_scenario
from rt_target.core.signals import DmdcFrame

THESIS_SLACK_PCT = 1.0  # the issue allows one point of slack over Table 5.1
TABLE_5_1 = {"dutch_roll": 2.08, "roll": 0.82}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def measured_rows(scenario):
    """Measured rows of the open-loop 0-50 s, clean data (the same as an MPC run's)."""
    from rt_target.sim.engine import simulate

    return simulate(scenario, "classic", end_tick=scenario.control_start_tick + 1).trace.measurement


@pytest.fixture(scope="module")
def default_run(scenario, measured_rows):
    task = DmdcTask(scenario)
    state, updates = replay(task, measured_rows)
    return task, state, updates


def with_dmdc(scenario, **changes):
    return scenario.with_config("dmdc", replace(scenario.config_of("dmdc"), **changes))


def test_publishes_exactly_one_discrete_model_one_period_after_training(scenario, default_run):
    _, _, updates = default_run
    assert len(updates) == 1
    update = updates[0]
    n = scenario.period_ticks("dmdc")
    assert update.effective_tick == scenario.training_end_tick + n
    assert update.step == scenario.training_end_tick // n
    assert update.model.is_discrete and update.model.dt_s == pytest.approx(0.1)
    assert update.model.A.shape == (4, 4) and update.model.B.shape == (4, 2)
    json.dumps(update.report, allow_nan=False)


def test_clean_identification_is_no_worse_than_table_5_1(default_run):
    task, state, _ = default_run
    errors = task.report(state)["mode_error_pct"]
    for mode, theirs in TABLE_5_1.items():
        assert errors[mode] <= theirs + THESIS_SLACK_PCT, (mode, errors[mode])


def test_report_holds_the_thesis_comparisons(default_run):
    task, state, updates = default_run
    report = task.report(state)
    json.dumps(report, allow_nan=False)
    for key in ("A_d", "B_d", "dt_s", "eigenvalues_continuous", "modes", "mode_error_pct", "element_error_pct",
                "fit", "method", "snapshots"):  # fmt: skip
        assert key in report, key
    np.testing.assert_allclose(report["A_d"], updates[0].model.A)
    assert set(report["mode_error_pct"]) == {"dutch_roll", "roll", "spiral"}
    assert len(report["eigenvalues_continuous"]) == 4
    assert np.array(report["element_error_pct"]["A_d"]).shape == (4, 4)
    assert report["element_error_pct"]["mean_B_d"] is not None
    assert report["fit"]["training"]["samples"] == 250
    assert report["fit"]["validation"]["samples"] == 250
    assert report["fit"]["validation"]["window_s"] == [25.0, 50.0]
    assert report["snapshots"] == 249  # pairs from x at 0, 0.1, ..., 24.9 s
    assert "sensor models" in report["method"]


def test_continuous_eigenvalues_are_those_of_the_published_model(default_run):
    task, state, updates = default_run
    ours = sorted(updates[0].model.continuous_eigenvalues(), key=lambda z: (z.real, z.imag))
    reported = [complex(re, im) for re, im in task.report(state)["eigenvalues_continuous"]]
    np.testing.assert_allclose(reported, ours, atol=1e-12)


def test_identification_is_deterministic(scenario, measured_rows, default_run):
    _, _, updates = default_run
    _, again = replay(DmdcTask(scenario), measured_rows)
    assert np.array_equal(again[0].model.A, updates[0].model.A)
    assert np.array_equal(again[0].model.B, updates[0].model.B)


def test_plain_option_samples_the_measurements_at_t_k(scenario, measured_rows):
    plain = with_dmdc(scenario, input_sampling="instant", sensor_alignment="none", nuisance_terms=())
    task = DmdcTask(plain)
    state, updates = replay(task, measured_rows[: scenario.training_end_tick + 1])
    snapshots = np.array(state.snapshots)
    np.testing.assert_array_equal(snapshots, measured_rows[0 : scenario.training_end_tick : 100])
    assert len(updates) == 1 and "instantaneous sample" in updates[0].report["method"]


def test_steps_after_validation_do_nothing(scenario, default_run):
    task, state, _ = default_run
    later = DmdcFrame(state.next_tick, 2, np.zeros((100, 6)))
    assert task.take_frame(state, later) == (state, None)
    assert task.step(state, {"frame": later, "release": task.transition.release_at(later.tick)}) == (state, {"model": None})


# ---------------------------------------------------------------- refusals
# (A lost frame, or one with a non-finite value, is a gap, not a refusal: tests/test_dmdc_gaps.py.)


def refused(scenario, rows):
    task = DmdcTask(scenario)
    state, updates = replay(task, rows[: scenario.training_end_tick + 1])
    assert updates == []
    report = task.report(state)
    assert set(report) >= {"error"} and "mode_error_pct" not in report
    return report["error"]


def test_no_excitation_publishes_nothing(scenario):
    assert "no excitation" in refused(scenario, np.zeros((scenario.training_end_tick + 1, 6)))


def test_dependent_deflections_publish_nothing(scenario, measured_rows):
    rows = measured_rows.copy()
    rows[:, 5] = -rows[:, 4]  # rudder slaved to the aileron
    assert "rank-deficient" in refused(scenario, rows)


def test_too_short_a_training_window_publishes_nothing(scenario, measured_rows):
    short = scenario.with_overrides(phases=replace(scenario.phases, training_end_s=0.5))
    assert "too few snapshots" in refused(short, measured_rows)


def test_a_rank_larger_than_omega_is_a_configuration_error(scenario):
    with pytest.raises(ValueError, match=r"rank = 11: Omega has 10 rows"):
        DmdcTask(with_dmdc(scenario, rank=11, nuisance_terms=("beta2", "beta3")))


def test_a_truncation_rank_is_applied(scenario, measured_rows):
    truncated = with_dmdc(scenario, rank=8)
    task = DmdcTask(truncated)
    _, updates = replay(task, measured_rows[: scenario.training_end_tick + 1])
    assert updates[0].report["rank_used"] == 8


def test_the_dmdcs_description_names_the_plants_rate():
    from dmdc_node.task import DmdcTask
    from rt_target.config.scenario import load_scenario

    layer = Path(__file__).parent / "scenarios" / "plant_2khz.toml"
    text = DmdcTask(load_scenario([str(layer)])).method
    assert "from the 2 kHz measurement rows" in text and "Tustin at 2 kHz" in text
    assert "1 kHz" not in text
