import numpy as np
import pytest

from rt_target.core.modes import label_modes
from plant_node.linearize import trim_linearization, true_discrete_model
from rt_target.core import thesis


def test_jacobian_reproduces_eq_4_30_within_5_percent():
    model = trim_linearization()
    for ours, theirs in ((model.A, thesis.A_EQ_4_30), (model.B, thesis.B_EQ_4_30)):
        significant = np.abs(theirs) >= 0.05
        rel = np.abs(ours[significant] - theirs[significant]) / np.abs(theirs[significant])
        assert rel.max() <= 0.05, rel
        # Entries the thesis prints as zero are zero here too.
        assert np.allclose(ours[theirs == 0], 0.0, atol=1e-9)


def test_eigenvalues_match_table_4_4():
    modes = label_modes(trim_linearization().eigenvalues())
    for mode in ("dutch_roll", "roll"):
        ref = thesis.EIGENVALUES_TABLE_4_4[mode]
        assert abs(modes[mode] - ref) / abs(ref) <= 0.03
    assert modes["spiral"].real > 0, "the spiral mode is unstable"
    assert abs(modes["spiral"] - 0.0063) <= 0.0015


def test_zoh_discretisation_matches_eq_5_3():
    model = true_discrete_model(0.1)
    a_eq_5_3 = np.array([[0.991, 0.033, -0.093, 0.004], [-0.360, 0.917, 0.037, -0.001], [0.097, 0.001, 0.985, 0], [-0.016, 0.096, 0.038, 1]])
    b_eq_5_3 = np.array([[-0.009, 0.008], [-0.563, 0.15], [-0.005, -0.079], [-0.029, 0.006]])
    assert np.abs(model.A - a_eq_5_3).max() <= 0.006
    assert np.abs(model.B - b_eq_5_3).max() <= 0.006
    assert model.dt_s == 0.1


def test_zoh_round_trip_through_the_matrix_logarithm():
    continuous = trim_linearization()
    back = continuous.discretize(0.1).to_continuous()
    np.testing.assert_allclose(back.A, continuous.A, atol=1e-9)
    np.testing.assert_allclose(back.B, continuous.B, atol=1e-9)


def test_discretising_a_discrete_model_is_refused():
    with pytest.raises(ValueError, match="already discrete"):
        true_discrete_model(0.1).discretize(0.1)
