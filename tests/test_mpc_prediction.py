"""The prediction matrices against a brute-force simulation of the model."""

import numpy as np
import pytest

from mpc_node.prediction import cumulative_sum_matrix, prediction_matrices


def simulate_outputs(A, B, C, x0, u_prev, du, P, M):
    """y_{k+1..k+P} by stepping x+ = A x + B u with u_{k+j} = u_{k-1} + sum_{i<=min(j,M-1)} du_i."""
    nu = B.shape[1]
    moves = du.reshape(M, nu)
    x, u, ys = x0.copy(), u_prev.copy(), []
    for j in range(P):
        if j < M:
            u = u + moves[j]
        x = A @ x + B @ u
        ys.append(C @ x)
    return np.concatenate(ys)


@pytest.mark.parametrize("seed", range(12))
def test_prediction_matrices_equal_a_brute_force_simulation(seed):
    rng = np.random.default_rng(seed)
    n, nu, ny = rng.integers(1, 7), rng.integers(1, 4), rng.integers(1, 5)
    P = int(rng.integers(1, 15))
    M = int(rng.integers(1, P + 1))
    A = rng.normal(size=(n, n)) / np.sqrt(n)
    B = rng.normal(size=(n, nu))
    C = rng.normal(size=(ny, n))
    pred = prediction_matrices(A, B, C, P, M)
    assert pred.Sx.shape == (P * ny, n) and pred.Su1.shape == (P * ny, nu) and pred.Su.shape == (P * ny, M * nu)
    for _ in range(3):
        x0, u_prev, du = rng.normal(size=n), rng.normal(size=nu), rng.normal(size=M * nu)
        expected = simulate_outputs(A, B, C, x0, u_prev, du, P, M)
        np.testing.assert_allclose(pred.outputs(x0, u_prev, du), expected, rtol=1e-10, atol=1e-10)


def test_moves_keep_acting_after_the_control_horizon():
    """Listing A.1 leaves Su's rows beyond M at zero; a held move must still act there."""
    A, B = np.array([[0.9]]), np.array([[1.0]])
    pred = prediction_matrices(A, B, None, prediction_horizon=5, control_horizon=2)
    held = simulate_outputs(A, B, np.eye(1), np.zeros(1), np.zeros(1), np.array([1.0, 0.0]), 5, 2)
    assert np.all(pred.Su[2:, 0] != 0)
    np.testing.assert_allclose(pred.Su[:, 0], held)


def test_default_output_matrix_is_the_identity():
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(4, 4)) * 0.3, rng.normal(size=(4, 2))
    a = prediction_matrices(A, B, None, 6, 3)
    b = prediction_matrices(A, B, np.eye(4), 6, 3)
    np.testing.assert_array_equal(a.Su, b.Su)
    np.testing.assert_array_equal(a.Sx, b.Sx)


def test_cumulative_sum_matrix_gives_the_planned_inputs():
    rng = np.random.default_rng(0)
    M, nu = 4, 3
    du = rng.normal(size=M * nu)
    expected = np.cumsum(du.reshape(M, nu), axis=0).ravel()
    np.testing.assert_allclose(cumulative_sum_matrix(M, nu) @ du, expected)


@pytest.mark.parametrize(
    "P, M, message",
    [
        (0, 1, "prediction_horizon = 0"),
        (4, 0, "control_horizon = 0"),
        (3, 5, "control_horizon = 5 > prediction_horizon = 3"),
        (2.5, 1, "prediction_horizon = 2.5"),
    ],
)
def test_bad_horizons_name_the_value_and_what_is_valid(P, M, message):
    with pytest.raises(ValueError, match=message):
        prediction_matrices(np.eye(2), np.ones((2, 1)), None, P, M)


def test_mismatched_matrices_are_refused():
    with pytest.raises(ValueError, match="B has 3 rows"):
        prediction_matrices(np.eye(2), np.ones((3, 1)))
    with pytest.raises(ValueError, match="C has 3 columns"):
        prediction_matrices(np.eye(2), np.ones((2, 1)), np.ones((1, 3)))
