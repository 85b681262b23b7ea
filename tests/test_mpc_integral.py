"""The integral action: eq 3.25, gain signs from B, anti-windup."""

import numpy as np
import pytest

from mpc_node.integral import IntegralAction
from plant_node.linearize import true_discrete_model

LIMITS = np.radians([25.0, 30.0])


def test_gain_signs_follow_the_true_model_as_table_5_7():
    B = true_discrete_model(0.1).B
    gains = IntegralAction.from_model(B, 0.25, 0.25, 0.01, LIMITS).gains
    assert gains == {"p->da": -0.25, "beta->dr": 0.25}  # Table 5.7: K_I(p-da) -0.25, K_I(beta-dr) +0.25


@pytest.mark.parametrize("sign_p, sign_beta", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_gain_signs_follow_the_matching_entries_of_b(sign_p, sign_beta):
    B = np.abs(true_discrete_model(0.1).B)
    B[1, 0] *= sign_p  # p <- da
    B[0, 1] *= sign_beta  # beta <- dr
    B[0, 0] *= -sign_p  # other entries must not matter
    gains = IntegralAction.from_model(B, -0.3, 0.2, 0.01, LIMITS).gains  # magnitudes only
    assert gains == {"p->da": sign_p * 0.3, "beta->dr": sign_beta * 0.2}


def test_forward_euler_step_and_its_channels():
    B = true_discrete_model(0.1).B
    integral = IntegralAction.from_model(B, 0.25, 0.5, 0.01, LIMITS)
    u = integral.step([0.001, -0.002], reference=[0.02, 0.5, 9.0, 9.0], measured=[0.01, 0.1, 0.0, 0.0])
    # da += K_p dt (p_com - p), dr += K_beta dt (beta_com - beta); r and phi play no part.
    assert u[0] == pytest.approx(0.001 - 0.25 * 0.01 * 0.4)
    assert u[1] == pytest.approx(-0.002 + 0.5 * 0.01 * 0.01)


def test_integral_pushes_the_output_towards_its_reference_through_b():
    """One step of the model with the integral's input reduces the error's growth."""
    model = true_discrete_model(0.1)
    integral = IntegralAction.from_model(model.B, 0.25, 0.25, 0.01, LIMITS)
    u = integral.step([0.0, 0.0], reference=[0.01, 0.2, 0, 0], measured=[0.0, 0.0, 0, 0])
    dy = model.B @ u
    assert dy[1] > 0 and dy[0] > 0  # p and beta both move towards positive references


def test_anti_windup_keeps_the_integral_within_the_input_limits():
    integral = IntegralAction.from_model(true_discrete_model(0.1).B, 0.25, 0.25, 0.01, LIMITS)
    u = np.zeros(2)
    for _ in range(100_000):
        u = integral.step(u, reference=[1.0, -5.0, 0, 0], measured=[0, 0, 0, 0])
    np.testing.assert_allclose(np.abs(u), LIMITS)


def test_zero_b_entry_switches_that_loop_off():
    B = true_discrete_model(0.1).B.copy()
    B[0, 1] = 0.0
    assert IntegralAction.from_model(B, 0.25, 0.25, 0.01, LIMITS).gains["beta->dr"] == 0.0
