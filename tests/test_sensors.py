import numpy as np
import pytest

from plant_node.integrators import heun_step
from plant_node.sensors import SENSORS, SensorFilter


@pytest.mark.parametrize("name", list(SENSORS))
def test_dc_gain_is_unity(name):
    """A constant input settles to (b0/a0) times itself; the printed coefficients give
    unity within 0.4 % (the beta sensor's 905.92/908.77 = 0.9969 is the farthest)."""
    sensor = SensorFilter(SENSORS[name])
    x = (0.0, 0.0)
    h = 1e-4
    for _ in range(20_000):  # 2 s, far beyond every sensor's settling time
        x = heun_step(lambda s: sensor.derivatives(s[0], s[1], 1.0), x, h)
    settled = sensor.output(x[0], x[1], 1.0)
    assert settled == pytest.approx(SENSORS[name].dc_gain, rel=1e-6)
    assert settled == pytest.approx(1.0, abs=0.004)


@pytest.mark.parametrize("name", list(SENSORS))
def test_state_space_matches_the_transfer_function(name):
    tf = SENSORS[name]
    sensor = SensorFilter(tf)
    a, b, c, d = tf.state_space()
    for w in (0.5, 5.0, 50.0):
        s = 1j * w
        h_tf = np.polyval(tf.numerator, s) / np.polyval(tf.denominator, s)
        h_ss = (c @ np.linalg.solve(s * np.eye(2) - a, b) + d).item()
        assert h_ss == pytest.approx(h_tf, rel=1e-10)
    np.testing.assert_allclose(sensor.steady_state(1.0), -np.linalg.solve(a, b).ravel())
