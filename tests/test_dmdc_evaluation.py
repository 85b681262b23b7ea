"""The thesis's comparisons of a discovered model (dmdc_node/evaluation.py, modes.py)."""

import json

import numpy as np

from dmdc_node.evaluation import element_error_pct, fit_pct, json_matrix, mean_error_pct, mode_errors_pct
from rt_target.core.modes import label_modes
from rt_target.core import thesis


def test_eq_5_5_divides_by_the_discovered_element_as_printed():
    discovered = np.array([[2.0, -1.0], [0.5, 0.0]])
    true = np.array([[1.0, -1.5], [0.5, 0.2]])
    e = element_error_pct(discovered, true)
    # |2-1|/|2|, |-1+1.5|/|-1|, |0.5-0.5|/|0.5|, and 0/0 undefined.
    np.testing.assert_allclose(e[0], [50.0, 50.0])
    assert e[1, 0] == 0.0 and np.isnan(e[1, 1])
    conventional = element_error_pct(discovered, true, divide_by="true")
    np.testing.assert_allclose(conventional, [[100.0, 100.0 / 3.0], [0.0, 100.0]])
    assert mean_error_pct(e) == (50.0 + 50.0 + 0.0) / 3  # eq 5.6 over the defined elements
    assert json_matrix(e)[1][1] is None  # valid JSON, no NaN
    json.dumps(json_matrix(e), allow_nan=False)


def test_table_4_4_eigenvalues_have_zero_mode_error():
    ref = thesis.EIGENVALUES_TABLE_4_4
    lam = [ref["dutch_roll"], ref["dutch_roll"].conjugate(), ref["roll"], ref["spiral"]]
    assert all(e == 0.0 for e in mode_errors_pct(lam).values())


def test_mode_error_is_relative_distance_in_percent():
    ref = thesis.EIGENVALUES_TABLE_4_4
    lam = [ref["dutch_roll"] * 1.1, ref["dutch_roll"].conjugate() * 1.1, ref["roll"] * 0.9, ref["spiral"] * 2.0]
    errors = mode_errors_pct(lam)
    np.testing.assert_allclose([errors["dutch_roll"], errors["roll"], errors["spiral"]], [10.0, 10.0, 100.0])


def test_modes_are_labelled_by_shape():
    labelled = label_modes([-0.2 + 1.4j, -0.2 - 1.4j, -0.5, 0.01])
    assert labelled == {"dutch_roll": -0.2 + 1.4j, "roll": -0.5, "spiral": 0.01}


def test_four_real_roots_take_the_nearest_modes():
    labelled = label_modes([-1.3, -0.9, -0.45, 0.02])
    assert labelled["roll"] == -0.45 and labelled["spiral"] == 0.02
    assert labelled["dutch_roll"] in (-1.3, -0.9)


def test_merged_roll_spiral_pair_names_both_modes():
    labelled = label_modes([-0.2 + 1.4j, -0.2 - 1.4j, -0.25 + 0.1j, -0.25 - 0.1j])
    assert labelled["dutch_roll"] == -0.2 + 1.4j
    assert labelled["roll"] == labelled["spiral"] == -0.25 + 0.1j


def test_fit_pct_is_100_for_a_perfect_prediction_and_0_for_the_mean():
    rng = np.random.default_rng(0)
    y = rng.standard_normal((50, 2))
    np.testing.assert_allclose(fit_pct(y, y), [100.0, 100.0])
    np.testing.assert_allclose(fit_pct(y, np.broadcast_to(y.mean(axis=0), y.shape)), [0.0, 0.0], atol=1e-12)
