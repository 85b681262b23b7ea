"""The final limiter: exact amplitude and per-period rate limits, never adding a violation."""

import numpy as np
import pytest

from mpc_node.limiter import limit_command

U_MAX = np.array([0.4, 0.5])
STEP = np.array([0.01, 0.02])


def test_a_command_inside_the_window_passes_unchanged():
    command, acted = limit_command([0.105, -0.21], [0.1, -0.2], U_MAX, STEP)
    assert command.tolist() == [0.105, -0.21] and not acted


def test_rate_and_amplitude_are_enforced_and_counted():
    command, acted = limit_command([0.2, 0.9], [0.1, 0.49], U_MAX, STEP)
    np.testing.assert_allclose(command, [0.11, 0.5])
    assert acted


@pytest.mark.parametrize("seed", range(5))
def test_random_commands_never_leave_the_window(seed):
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        previous = rng.uniform(-0.6, 0.6, 2)
        command, _ = limit_command(rng.uniform(-1, 1, 2), previous, U_MAX, STEP)
        applied = np.clip(previous, -U_MAX, U_MAX)  # what the plant made of the previous command
        assert np.all(np.abs(command) <= U_MAX)
        assert np.all(np.abs(command - applied) <= STEP + 1e-15)


def test_bad_limits_are_named():
    with pytest.raises(ValueError, match="step_limit"):
        limit_command([0, 0], [0, 0], U_MAX, [0.0, 0.1])
