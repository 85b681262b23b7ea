import math

import numpy as np
import pytest

from plant_node.actuators import AILERON, RUDDER, Actuator, ActuatorParams
from plant_node.integrators import heun_step


def simulate_actuator(params, command_of_t, t_end=0.5, h=1e-4):
    act = Actuator(params)
    x = (0.0, 0.0)
    out = [x]

    def project(s):
        return list(act.clamp(*s))

    for k in range(int(round(t_end / h))):
        cmd = act.saturate_command(command_of_t(k * h))
        x = heun_step(lambda s: act.derivatives(s[0], s[1], cmd), x, h, project)
        out.append(x)
    return np.array(out), h


@pytest.mark.parametrize("params", [AILERON, RUDDER], ids=["aileron", "rudder"])
def test_small_step_has_the_stated_frequency_and_damping(params):
    step = math.radians(0.5)  # small enough to stay clear of the rate limit
    x, h = simulate_actuator(params, lambda t: step, t_end=0.3)
    pos = x[:, 0] / step
    assert np.abs(x[:, 1]).max() < params.rate_limit_rad_s  # linear regime
    zeta, wn = params.damping, params.natural_frequency_rad_s
    wd = wn * math.sqrt(1 - zeta**2)
    overshoot = pos.max() - 1.0
    peak_time = np.argmax(pos) * h
    assert overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=0.02)
    assert peak_time == pytest.approx(math.pi / wd, rel=0.02)
    assert pos[-1] == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("params", [AILERON, RUDDER], ids=["aileron", "rudder"])
def test_limits_are_never_exceeded(params):
    # A large square wave: hits both the rate limit and the position stop.
    def command(t):
        return math.radians(90.0) * (1 if int(t / 0.8) % 2 == 0 else -1)

    x, h = simulate_actuator(params, command, t_end=2.5)
    assert np.abs(x[:, 0]).max() <= params.position_limit_rad + 1e-15
    assert np.abs(x[:, 1]).max() <= params.rate_limit_rad_s + 1e-15
    moved = np.abs(np.diff(x[:, 0])) / h
    assert moved.max() <= params.rate_limit_rad_s * (1 + 1e-12)
    # and the limits are actually reached, so the test exercises them
    assert np.abs(x[:, 0]).max() == pytest.approx(params.position_limit_rad)
    assert np.abs(x[:, 1]).max() == pytest.approx(params.rate_limit_rad_s)


def test_invalid_parameters_are_named():
    with pytest.raises(ValueError, match="rate_limit_rad_s = -1"):
        ActuatorParams("da", 0.4, -1, 75, 0.6)
