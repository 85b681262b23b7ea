import numpy as np
import pytest

from plant_node.noise import NOISE_CASES, MeasurementNoise, NoiseSpec


def draws(spec, ticks):
    noise = MeasurementNoise(spec)
    return np.array([noise.at_tick(k) for k in ticks])


def test_same_seed_same_noise_and_independent_of_call_order():
    ticks = list(range(0, 5000, 7))
    a = draws(NoiseSpec("medium", 42), ticks)
    b = draws(NoiseSpec("medium", 42), ticks[::-1])[::-1]
    np.testing.assert_array_equal(a, b)


def test_different_seeds_differ():
    ticks = range(100)
    assert not np.allclose(draws(NoiseSpec("medium", 1), ticks), draws(NoiseSpec("medium", 2), ticks))


@pytest.mark.parametrize("case", ["medium", "high"])
def test_standard_deviations_follow_table_5_3(case):
    samples = draws(NoiseSpec(case, 3), range(40_000))
    np.testing.assert_allclose(samples.std(axis=0), NOISE_CASES[case], rtol=0.03)
    np.testing.assert_allclose(samples.mean(axis=0), 0.0, atol=0.03 * max(NOISE_CASES[case]))


def test_clean_is_exactly_zero_and_sigma_override_is_used():
    assert not np.any(draws(NoiseSpec("clean", 1), range(10)))
    custom = draws(NoiseSpec("high", 1, sigma=(0.0, 0.0, 0.071)), range(20_000))
    assert not np.any(custom[:, :2])
    assert custom[:, 2].std() == pytest.approx(0.071, rel=0.03)
