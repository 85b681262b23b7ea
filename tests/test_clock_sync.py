"""The NTP-style estimate of another host's clock: within its stated bound of the truth,
whatever the split of the delay between the two legs, and the drift found."""

import numpy as np
import pytest

from rt_target.transport.clock_sync import estimate


def exchanges(offset_ns, drift_ppm, n=300, rng=None, out_ns=(80_000, 400_000), back_ns=(80_000, 900_000)):
    """Round trips between our clock and a master's = ours + offset + drift * t, legs of random,
    unequal delays (the return leg slower: the worst case for the symmetric assumption)."""
    rng = rng or np.random.default_rng(0)
    master = lambda ours: ours + offset_ns + drift_ppm * 1e-6 * ours  # noqa: E731
    samples, t = [], 1_000_000_000
    for _ in range(n):
        t1 = t
        arrive = t1 + rng.uniform(*out_ns)
        t2 = master(arrive)
        t3 = t2 + rng.uniform(5_000, 30_000)
        back = (t3 - offset_ns) / (1 + drift_ppm * 1e-6) + rng.uniform(*back_ns)  # our time when it lands
        samples.append((t1, round(t2), round(t3), round(back)))
        t = round(back) + 5_000_000
    return samples, master


@pytest.mark.parametrize("offset_s, drift_ppm", [(0.0, 0.0), (87.0, 0.0), (-3600.5, 12.0), (1e5, -40.0)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_true_offset_lies_within_the_stated_uncertainty(offset_s, drift_ppm, seed):
    samples, master = exchanges(offset_s * 1e9, drift_ppm, rng=np.random.default_rng(seed))
    est = estimate(samples)
    truth = master(est.at_ns) - est.at_ns
    assert abs(est.offset_ns - truth) <= est.uncertainty_ns
    assert est.uncertainty_ns < 0.6e6  # the quickest legs here are 160-300 us round trips
    assert abs(est.drift_ppm - drift_ppm) <= est.drift_uncertainty_ppm
    later = est.at_ns + 10_000_000_000  # 10 s on: the bound has grown with the drift's
    assert abs(est.master_time(later) - master(later)) <= est.uncertainty_at(later)


def test_symmetric_legs_give_the_offset_to_the_nanosecond_scale():
    samples, master = exchanges(5e9, 0.0, out_ns=(200_000, 200_001), back_ns=(200_000, 200_001))
    est = estimate(samples)
    assert abs(est.offset_ns - (master(est.at_ns) - est.at_ns)) < 20_000


def test_stamps_that_are_not_one_exchange_are_refused():
    with pytest.raises(ValueError, match="negative delay"):
        estimate([(10, 0, 100, 20), (30, 0, 1, 40)])
    with pytest.raises(ValueError, match="at least 2"):
        estimate([(0, 1, 2, 3)])


def test_a_longer_exchange_bounds_the_drift_tighter():
    short, _ = exchanges(0.0, 20.0, n=100)
    long, _ = exchanges(0.0, 20.0, n=2000)
    assert estimate(long).drift_uncertainty_ppm < estimate(short).drift_uncertainty_ppm / 10
