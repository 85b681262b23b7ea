import math

import numpy as np
import pytest

from plant_node.claw import ClassicalControlLaw, ClawGains
from plant_node.plant import Plant


def fly_roll(gains, t_end=6.0):
    plant, claw = Plant(), ClassicalControlLaw(gains)
    x, s = plant.initial_state(), claw.initial_state()
    states = []
    for k in range(int(t_end * 1000)):
        p_com = math.radians(30.0) if 1.0 <= k / 1000 < 3.0 else 0.0
        y = plant.measure(x, k)
        s, u = claw.step(s, y.p, y.r, y.beta, p_com, 0.0)
        x = plant.step(x, u)
        states.append(x[:4])
    return np.degrees(np.array(states))


def test_roll_rate_loop_tracks_the_command():
    states = fly_roll(ClawGains())
    p = states[:, 1]
    assert p[1000:3000].max() >= 30.0
    assert abs(p[2900] - 30.0) < 1.5  # the integrator removes the steady error


def test_aileron_rudder_interconnect_sign_coordinates_the_roll():
    """The documented ARI sign keeps the sideslip of a 30 deg/s roll small; the literal
    product k_ari * da_com fights the coordination (here it diverges)."""
    coordinated = np.abs(fly_roll(ClawGains())[:, 0]).max()
    reversed_ari = fly_roll(ClawGains(k_ari=+0.8))
    assert coordinated < 6.0
    assert np.abs(reversed_ari[:, 0]).max() > 2 * coordinated


def test_each_loop_alone_is_negative_feedback():
    """Closing each loop with the linearised aircraft moves the mode it acts on to the left."""
    from plant_node.linearize import trim_linearization

    m = trim_linearization()
    a, b = m.A, m.B
    # roll: da = k_p (0 - p)
    k_p = ClawGains().k_p
    closed = a - np.outer(b[:, 0], [0, k_p, 0, 0])
    roll_open = min(np.linalg.eigvals(a).real)
    assert min(np.linalg.eigvals(closed).real) < 5 * roll_open  # roll mode ten times faster
    # yaw damper: dr = k_r (0 - r) raises the Dutch-roll damping
    k_r = ClawGains().k_r
    closed = a - np.outer(b[:, 1], [0, 0, k_r, 0])
    damping = lambda lam: -lam.real / abs(lam)  # noqa: E731
    dr_open = max(np.linalg.eigvals(a), key=lambda z: z.imag)
    dr_closed = max(np.linalg.eigvals(closed), key=lambda z: z.imag)
    assert damping(dr_closed) > damping(dr_open)


def test_period_must_be_positive():
    with pytest.raises(ValueError, match="dt_s = 0"):
        ClassicalControlLaw(dt_s=0)
