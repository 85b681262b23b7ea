"""Noise-robust identification: instrumental variables, the Kalman filter in front of the
MPC, and their [dmdc] keys."""

from pathlib import Path

import numpy as np
import pytest

from dmdc_node.dmdc import Dmdc, DmdcDataError
from mpc_node.estimator import EstimatorUnavailable, SteadyStateKalman
from dmdc_node.instrumental import InstrumentalDmdc, instruments
from plant_node.linearize import true_discrete_model
from rt_target.core.linear_model import LinearModel
from rt_target.config.scenario import ScenarioError, load_scenario

SHORT = Path(__file__).parent / "scenarios" / "short.toml"


def simulate(model: LinearModel, steps: int, rng):
    """Noise-free states of a discrete system driven by low-passed random inputs."""
    white = rng.standard_normal((model.n_inputs, steps - 1)) * 0.02
    u = np.zeros_like(white)
    for k in range(1, steps - 1):
        u[:, k] = 0.7 * u[:, k - 1] + white[:, k]
    x = np.zeros((model.n_states, steps))
    for k in range(steps - 1):
        x[:, k + 1] = model.A @ x[:, k] + model.B @ u[:, k]
    return x, u


@pytest.fixture(scope="module")
def aircraft():
    return true_discrete_model(0.1)


def test_instruments_lag_only_the_marked_rows():
    omega = np.arange(12.0).reshape(3, 4)
    z = instruments(omega, [True, False, True], lag=2)
    np.testing.assert_array_equal(z, [[0, 1], [6, 7], [8, 9]])


def test_iv_recovers_a_noise_free_system_exactly(aircraft):
    x, u = simulate(aircraft, 400, np.random.default_rng(0))
    fit = InstrumentalDmdc(lagged_inputs=(False, False)).fit(x, u)
    np.testing.assert_allclose(fit.A, aircraft.A, atol=1e-8)
    np.testing.assert_allclose(fit.B, aircraft.B, atol=1e-8)


def test_iv_beats_least_squares_on_noisy_states(aircraft):
    """Measurement noise on the states biases least squares (errors in variables); the
    lagged instruments remove the bias. Mean over seeds of the error in A."""
    ls_errors, iv_errors = [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        x, u = simulate(aircraft, 600, rng)
        noisy = x + rng.standard_normal(x.shape) * 0.25 * x.std(axis=1, keepdims=True)
        ls = Dmdc().fit(noisy, u)
        iv = InstrumentalDmdc(lagged_inputs=(False, False)).fit(noisy, u)
        ls_errors.append(np.linalg.norm(ls.A - aircraft.A))
        iv_errors.append(np.linalg.norm(iv.A - aircraft.A))
    assert np.mean(iv_errors) < 0.3 * np.mean(ls_errors)
    assert all(iv < ls for iv, ls in zip(iv_errors, ls_errors))


def test_iv_refuses_what_dmdc_refuses(aircraft):
    x, u = simulate(aircraft, 100, np.random.default_rng(1))
    u[1] = 0.0
    with pytest.raises(DmdcDataError, match="no excitation"):
        InstrumentalDmdc(lagged_inputs=(False, False)).fit(x, u)
    with pytest.raises(ValueError, match="lagged_inputs has 1 entries for 2 input rows"):
        InstrumentalDmdc(lagged_inputs=(False,)).fit(x, np.ones_like(u))


def test_kalman_estimate_beats_the_measurement(aircraft):
    """On the true model with known sensor noise, the filtered states are closer to the
    truth than the measurements; with no noise the filter hands the measurement through."""
    rng = np.random.default_rng(2)
    period_s = 0.01
    fast = aircraft.to_continuous().discretize(period_s)
    sigmas = np.array([0.0056, 0.02, 0.0071])
    steps = 3000
    u = np.repeat(rng.standard_normal((steps // 50, 2)) * 0.02, 50, axis=0)
    x = np.zeros((steps, 4))
    for k in range(steps - 1):
        x[k + 1] = fast.A @ x[k] + fast.B @ u[k]
    noise = np.zeros_like(x)
    noise[:, :3] = rng.standard_normal((steps, 3)) * sigmas
    y = x + noise
    kf = SteadyStateKalman.design(aircraft, np.eye(4) * 1e-8, sigmas, period_s)
    estimate = y[0]
    errors = []
    for k in range(1, steps):
        estimate = kf.update(estimate, u[k - 1], y[k])
        errors.append(estimate - x[k])
    rms_filtered = np.sqrt(np.mean(np.square(errors[500:]), axis=0))[:3]
    assert np.all(rms_filtered < 0.5 * sigmas)
    clean = SteadyStateKalman.design(aircraft, np.eye(4) * 1e-8, (0.0, 0.0, 0.0), period_s)
    np.testing.assert_allclose(clean.K, np.eye(4), atol=0.02)


def test_kalman_needs_the_residual_covariance(aircraft):
    with pytest.raises(EstimatorUnavailable, match="residual_covariance"):
        SteadyStateKalman.design(aircraft, None, (0.01, 0.01, 0.01), 0.01)


def test_the_mpc_uses_the_filter_when_the_scenario_asks(tmp_path):
    from rt_target.sim.engine import simulate as lockstep

    path = tmp_path / "kf.toml"
    path.write_text('[dmdc]\nregression = "instrumental_variables"\n[mpc]\nstate_estimator = "kalman"\n')
    scenario = load_scenario([SHORT, path])
    result = lockstep(scenario, "mpc")
    assert result.identification["options"]["regression"] == "instrumental_variables"
    assert "instrumental variables" in result.identification["method"]
    assert np.array(result.identification["residual_covariance"]).shape == (4, 4)
    assert not any(c.fallback for c in result.commands) and len(result.commands) > 0


def test_a_model_the_qp_cannot_be_built_for_is_rejected_not_fatal(default_scenario, aircraft):
    from mpc_node.task import MpcTask
    from rt_target.core.signals import ModelUpdate

    task = MpcTask(default_scenario)
    wild = LinearModel(np.diag([87.0, 1.7, 0.98, 0.98]), aircraft.B, 0.1)
    state = task.take_model(task.initial_state(), ModelUpdate(250, 25_100, wild, {}))
    assert state.controller is None and state.rejected_models == 1 and "rejected" in state.note


@pytest.mark.parametrize(
    "line, message",
    [
        ('regression = "tls"', "dmdc.regression = 'tls': must be one of \"least_squares\""),
        ("adaptive = 1", "dmdc.adaptive = 1: must be true or false"),
        ("forgetting = 1.5", "dmdc.forgetting = 1.5: must be in \\(0, 1\\]"),
        ("forgetting = 0", "dmdc.forgetting = 0: must be a number > 0"),
        ("update_every_s = 0.25", "dmdc.update_every_s = 0.25: must be a whole number of DMDc periods"),
    ],
)
def test_bad_robust_options_are_refused_naming_the_key(tmp_path, line, message):
    path = tmp_path / "s.toml"
    path.write_text(f"[dmdc]\n{line}\n")
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_the_defaults_are_the_plain_dmdc(default_scenario):
    cfg = default_scenario.config_of("dmdc")
    estimator = default_scenario.config_of("mpc").state_estimator
    assert (cfg.regression, cfg.adaptive, estimator) == ("least_squares", False, "none")


def test_an_unknown_state_estimator_is_refused_naming_the_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[mpc]\nstate_estimator = "ekf"\n')
    with pytest.raises(ScenarioError, match="mpc.state_estimator = 'ekf': must be one of"):
        load_scenario(path)


def test_the_fast_model_is_the_zoh_model_at_the_task_period(aircraft):
    from mpc_node.estimator import fast_model

    A_f, B_f = fast_model(aircraft.A, aircraft.B, 10)
    reference = aircraft.to_continuous().discretize(0.01)
    np.testing.assert_allclose(A_f, reference.A, atol=1e-12)
    np.testing.assert_allclose(B_f, reference.B, atol=1e-12)
    with pytest.raises(EstimatorUnavailable, match="negative real axis"):
        fast_model(np.diag([0.9, -0.5]), np.ones((2, 1)), 10)


def test_the_doubling_riccati_solution_is_scipys(aircraft):
    from scipy import linalg

    from mpc_node.estimator import fast_model, filter_riccati

    A_f, _ = fast_model(aircraft.A, aircraft.B, 10)
    Q, R = np.eye(4) * 1e-8, np.diag([0.0056, 0.02, 0.0071, 1e-6]) ** 2
    P = filter_riccati(A_f, Q, R)
    np.testing.assert_allclose(P, linalg.solve_discrete_are(A_f.T, np.eye(4), Q, R), rtol=1e-9, atol=1e-18)
