"""The DMDc algorithm (dmdc_node/dmdc.py) on known linear systems."""

import numpy as np
import pytest

from dmdc_node.dmdc import Dmdc, DmdcDataError, NotFittedError


def random_system(n=4, l=2, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))  # stable: spectral radius 0.9
    return a, rng.standard_normal((n, l))


def simulate(a, b, x0, u):
    x = np.empty((a.shape[0], u.shape[1] + 1))
    x[:, 0] = x0
    for k in range(u.shape[1]):
        x[:, k + 1] = a @ x[:, k] + b @ u[:, k]
    return x


@pytest.fixture
def known_data():
    a, b = random_system()
    rng = np.random.default_rng(1)
    u = rng.standard_normal((2, 60))
    x = simulate(a, b, rng.standard_normal(4), u)
    return a, b, x, u


def test_recovers_a_random_stable_system_from_noise_free_data(known_data):
    a, b, x, u = known_data
    dmdc = Dmdc().fit(x, u)
    np.testing.assert_allclose(dmdc.A, a, atol=1e-8)
    np.testing.assert_allclose(dmdc.B, b, atol=1e-8)
    assert dmdc.rank_used == 6


def test_explicit_x_and_x_prime_give_the_same_model(known_data):
    _, _, x, u = known_data
    shifted = Dmdc().fit(x, u)
    explicit = Dmdc().fit(x[:, :-1], u, X_next=x[:, 1:])
    np.testing.assert_allclose(explicit.A, shifted.A, atol=1e-12)
    np.testing.assert_allclose(explicit.B, shifted.B, atol=1e-12)


def test_predict_reproduces_the_data_and_extrapolates_with_new_inputs(known_data):
    a, b, x, u = known_data
    dmdc = Dmdc().fit(x, u)
    np.testing.assert_allclose(dmdc.predict(x[:, 0], u), x, atol=1e-8)
    new_u = np.random.default_rng(7).standard_normal((2, 200))  # longer than the training record
    x0 = np.array([0.1, -0.2, 0.3, 0.0])
    np.testing.assert_allclose(dmdc.predict(x0, new_u), simulate(a, b, x0, new_u), atol=1e-7)


def test_model_carries_its_sample_period(known_data):
    _, _, x, u = known_data
    model = Dmdc().fit(x, u).model(0.1)
    assert model.is_discrete and model.dt_s == 0.1 and model.B.shape == (4, 2)


def test_using_the_model_before_fit_is_a_clear_error():
    dmdc = Dmdc()
    for use in (lambda: dmdc.A, lambda: dmdc.B, lambda: dmdc.predict(np.zeros(4), np.zeros((2, 3)))):
        with pytest.raises(NotFittedError, match="call fit"):
            use()


def test_rank_deficient_inputs_are_refused_naming_the_dependent_rows(known_data):
    _, _, x, u = known_data
    twin = np.vstack([u[0], 2.0 * u[0]])  # the two inputs move together
    with pytest.raises(DmdcDataError, match="rank-deficient") as err:
        Dmdc(input_names=("da", "dr")).fit(x, twin)
    assert "'da'" in str(err.value) and "'dr'" in str(err.value)


def test_no_excitation_is_refused_naming_the_input(known_data):
    _, _, x, u = known_data
    silent = u.copy()
    silent[1] = 0.0
    with pytest.raises(DmdcDataError, match="no excitation: input 'dr'"):
        Dmdc(input_names=("da", "dr")).fit(x, silent)


def test_non_finite_data_are_refused_with_their_place(known_data):
    _, _, x, u = known_data
    bad = x.copy()
    bad[2, 17] = np.nan
    with pytest.raises(DmdcDataError, match="non-finite .* state 'r' at snapshot 17"):
        Dmdc(state_names=("beta", "p", "r", "phi")).fit(bad, u)
    bad_u = u.copy()
    bad_u[0, 3] = np.inf
    with pytest.raises(DmdcDataError, match="non-finite"):
        Dmdc().fit(x, bad_u)


def test_too_few_snapshots_are_refused(known_data):
    _, _, x, u = known_data
    with pytest.raises(DmdcDataError, match="too few snapshots: 5 snapshot pairs for 6 unknowns"):
        Dmdc().fit(x[:, :6], u[:, :5])


def test_mismatched_shapes_are_refused(known_data):
    _, _, x, u = known_data
    with pytest.raises(DmdcDataError, match="one input column per snapshot pair"):
        Dmdc().fit(x, u[:, :-3])


def test_truncation_rank_keeps_the_leading_singular_directions(known_data):
    _, _, x, u = known_data
    X, Xp = x[:, :-1], x[:, 1:]
    omega = np.vstack([X, u])
    r = 4
    dmdc = Dmdc(rank=r).fit(x, u)
    uu, s, vh = np.linalg.svd(omega, full_matrices=False)
    expected = Xp @ vh[:r].T @ np.diag(1 / s[:r]) @ uu[:, :r].T  # eq 2.11 with r terms
    np.testing.assert_allclose(np.hstack([dmdc.A, dmdc.B]), expected, atol=1e-12)
    assert dmdc.rank_used == r
    full = Dmdc().fit(x, u)
    assert not np.allclose(dmdc.A, full.A, atol=1e-3)  # truncation changed the model


def test_truncation_fits_data_whose_full_omega_is_rank_deficient(known_data):
    a, b, _, u = known_data
    twin = np.vstack([u[0], u[0]])
    x = simulate(a, b, np.zeros(4), twin)
    with pytest.raises(DmdcDataError):
        Dmdc().fit(x, twin)
    truncated = Dmdc(rank=5).fit(x, twin)
    # The two inputs cannot be told apart, but their sum effect is identified exactly.
    np.testing.assert_allclose(truncated.predict(x[:, 0], twin), x, atol=1e-8)


def test_rank_must_fit_omega(known_data):
    _, _, x, u = known_data
    with pytest.raises(ValueError, match="rank = 7: Omega has only 6 rows"):
        Dmdc(rank=7).fit(x, u)
    with pytest.raises(ValueError, match="rank = -1"):
        Dmdc(rank=-1)
