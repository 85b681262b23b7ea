"""Sensor alignment and interval sampling (dmdc_node/conditioning.py, sampling.py)."""

import numpy as np
import pytest
from scipy import signal

from dmdc_node.conditioning import CHANNEL_SENSORS, group_delay_s, make_conditioner
from dmdc_node.sampling import IntervalSampler, trapezoid_weights
from plant_node.sensors import SENSORS

DT_S = 0.001


def numeric_group_delay_s(tf, w=1e-3):
    """-d(phase)/d(omega) near 0, by differencing the frequency response."""
    _, h = signal.freqs(tf.numerator, tf.denominator, worN=[w, 2 * w])
    return -(np.unwrap(np.angle(h))[1] - np.unwrap(np.angle(h))[0]) / w


@pytest.mark.parametrize("name", ["beta", "p", "phi"])
def test_group_delay_formula_matches_the_sensor_phase(name):
    tf = SENSORS[name]
    assert group_delay_s(tf) == pytest.approx(numeric_group_delay_s(tf), rel=1e-3)
    assert 0.03 < group_delay_s(tf) < 0.06  # 38-57 ms measured on the sensors of docs/model.md
    assert group_delay_s(None) == 0.0


def chirp(t):
    return 0.05 * np.sin(2 * np.pi * (0.2 * t + 0.5 * t * t))  # 0.2 Hz rising at 1 Hz/s


def test_sensor_matched_alignment_gives_every_channel_the_same_dynamics():
    t = np.arange(0, 6.0, DT_S)
    truth = chirp(t)
    rows = np.empty((t.size, 6))
    for c, tf in enumerate(CHANNEL_SENSORS):  # what each sensor reports for the same true signal
        rows[:, c] = truth if tf is None else signal.lsim((tf.numerator, tf.denominator), truth, t)[1]
    cond = make_conditioner("sensor_matched", DT_S)
    _, out = cond.apply(cond.rest_state(rows[0]), rows)
    scale = np.max(np.abs(out[:, 4]))
    for c in range(4):  # each state channel now equals the (directly measured) deflection channel
        assert np.max(np.abs(out[:, c] - out[:, 4])) < 2e-3 * scale, c
    unaligned = np.max(np.abs(rows[:, 1] - rows[:, 4]))
    assert unaligned > 20 * 2e-3 * scale  # and without the alignment they differ far more


def test_group_delay_alignment_delays_each_channel_by_the_rest_of_the_largest_delay():
    cond = make_conditioner("group_delay", DT_S)
    lag = max(group_delay_s(tf) for tf in CHANNEL_SENSORS)
    assert cond.lag_s == pytest.approx(lag)
    impulse = np.zeros((200, 6))
    impulse[0] = 1.0
    _, out = cond.apply(cond.rest_state(np.zeros(6)), impulse)
    for c, tf in enumerate(CHANNEL_SENSORS):
        centre_ticks = np.sum(np.arange(200) * out[:, c]) / np.sum(out[:, c])
        assert centre_ticks == pytest.approx((lag - group_delay_s(tf)) / DT_S, abs=1e-9)


@pytest.mark.parametrize("alignment", ["none", "group_delay", "sensor_matched"])
def test_conditioning_starts_at_rest_and_runs_frame_by_frame(alignment):
    cond = make_conditioner(alignment, DT_S)
    rows = np.random.default_rng(0).standard_normal((300, 6)) + 1.0
    rows[0] = 1.0
    _, whole = cond.apply(cond.rest_state(rows[0]), rows)
    state, parts = cond.rest_state(rows[0]), []
    for chunk in (rows[:1], rows[1:101], rows[101:201], rows[201:]):
        state, out = cond.apply(state, chunk)
        parts.append(out)
    np.testing.assert_allclose(np.vstack(parts), whole, atol=1e-12)
    constant = np.ones((50, 6))
    _, out = cond.apply(cond.rest_state(constant[0]), constant)
    np.testing.assert_allclose(out, np.broadcast_to(out[0], out.shape), atol=1e-9)  # no start transient


def test_interval_moments_recover_a_linear_deflection_exactly():
    n = 100
    s = np.linspace(-1, 1, n + 1)
    rows = np.zeros((n + 1, 6))
    rows[:, 0:4] = [0.1, 0.2, 0.3, 0.4]
    rows[:, 4] = 0.7 + 0.3 * s  # mean 0.7, Legendre slope coefficient 0.3
    rows[:, 5] = -0.2 + 0.0 * s
    sampled = IntervalSampler("mean_and_slope", (), n).sample(rows)
    np.testing.assert_allclose(sampled, [0.1, 0.2, 0.3, 0.4, 0.7, -0.2, 0.3, 0.0], atol=1e-12)
    mean_w, slope_w = trapezoid_weights(n)
    assert mean_w.sum() == pytest.approx(1.0) and slope_w.sum() == pytest.approx(0.0, abs=1e-12)


def test_instant_sampling_takes_the_values_at_t_k():
    rows = np.arange(101 * 6, dtype=float).reshape(101, 6) / 100
    sampled = IntervalSampler("instant", ("beta3",), 100).sample(rows)
    np.testing.assert_allclose(sampled, list(rows[0]) + [rows[0, 0] ** 3])


def test_nuisance_terms_are_interval_means_and_named():
    rows = np.zeros((101, 6))
    rows[:, 0] = np.linspace(0.0, 0.1, 101)
    sampler = IntervalSampler("mean", ("beta2", "beta3"), 100)
    sampled = sampler.sample(rows)
    mean_w, _ = trapezoid_weights(100)
    np.testing.assert_allclose(sampled[6:], [mean_w @ rows[:, 0] ** 2, mean_w @ rows[:, 0] ** 3])
    assert sampler.extra_names == ("beta^2", "beta^3")


def test_unknown_options_are_refused():
    with pytest.raises(ValueError, match="input_sampling = 'average'"):
        IntervalSampler("average", (), 100)
    with pytest.raises(ValueError, match="nuisance_terms"):
        IntervalSampler("mean", ("beta4",), 100)
    with pytest.raises(ValueError, match="sensor alignment 'ideal'"):
        make_conditioner("ideal", DT_S)
