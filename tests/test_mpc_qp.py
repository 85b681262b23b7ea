"""The MPC's QP: its cost, the unconstrained optimum, the constrained optimum's KKT conditions."""

import clarabel
import numpy as np
import pytest
from scipy import sparse

from mpc_node.prediction import prediction_matrices
from mpc_node.qp import MpcQp
from mpc_node.schedule import move_limits
from plant_node.linearize import true_discrete_model

WEIGHTS_Y = [10.0, 1.0, 0.0, 0.0]  # Table 5.7
WEIGHTS_DU = [0.2, 0.2]
U_MAX = np.radians([25.0, 30.0])
RATE_MAX = np.radians([80.0, 120.0])


@pytest.fixture(scope="module")
def qp():
    model = true_discrete_model(0.1)
    return MpcQp(prediction_matrices(model.A, model.B, None, 40, 10), WEIGHTS_Y, WEIGHTS_DU)


def table_bounds(qp, u_prev, u_lo=-U_MAX, u_hi=U_MAX):
    limits = move_limits(RATE_MAX, 0.01, 0.1, 10)
    return qp.constraint_vector(u_prev, -limits, limits, u_lo, u_hi)


def test_hessian_and_gradient_follow_the_cost_definition(qp):
    pred = qp.prediction
    rng = np.random.default_rng(1)
    x, u_prev, r = rng.normal(size=4) * 0.1, rng.normal(size=2) * 0.1, np.array([0.01, 0.5, 0.0, 0.0])
    Q = np.diag(np.tile(WEIGHTS_Y, 40))
    R = np.diag(np.tile(WEIGHTS_DU, 10))
    np.testing.assert_allclose(qp.H, pred.Su.T @ Q @ pred.Su + R, rtol=1e-12, atol=1e-12)
    f = pred.Su.T @ Q @ (pred.Sx @ x + pred.Su1 @ u_prev - np.tile(r, 40))
    np.testing.assert_allclose(qp.gradient(x, u_prev, r), f, rtol=1e-10, atol=1e-12)

    # 1/2 du'H du + f'du is half the thesis's cost (eq 3.2) up to a constant.
    def cost(du):
        e = pred.outputs(x, u_prev, du) - np.tile(r, 40)
        return e @ Q @ e + du @ R @ du

    du1, du2 = rng.normal(size=20) * 0.01, rng.normal(size=20) * 0.01
    half = lambda du: 0.5 * du @ qp.H @ du + f @ du  # noqa: E731
    assert cost(du1) - cost(du2) == pytest.approx(2 * (half(du1) - half(du2)), rel=1e-9)


def test_unconstrained_step_equals_minus_h_inverse_f(qp):
    rng = np.random.default_rng(2)
    for _ in range(5):
        x, u_prev = rng.normal(size=4) * 0.05, rng.normal(size=2) * 0.05
        f = qp.gradient(x, u_prev, np.array([0.0, 0.3, 0.0, 0.0]))
        loose = qp.constraint_vector(u_prev, -1e3, 1e3, -1e3, 1e3)
        solution = qp.solve(f, loose)
        closed_form = -np.linalg.solve(qp.H, f)
        assert solution.status == "Solved"
        np.testing.assert_allclose(solution.du, closed_form, rtol=1e-6, atol=1e-9)
        # Norm-wise: an element near zero carries the rounding of the whole solve (BLAS kernels vary).
        assert np.linalg.norm(qp.unconstrained(f) - closed_form) <= 1e-10 * np.linalg.norm(closed_form)


def active_problem(qp):
    """A hard left roll demand with the aileron already near its limit: both the
    first-move rate bound and the amplitude bounds bind."""
    u_prev = np.radians([24.0, -5.0])
    f = qp.gradient(np.zeros(4), u_prev, np.array([0.05, -1.5, 0.0, 0.0]))
    return u_prev, f, table_bounds(qp, u_prev)


def test_constrained_optimum_satisfies_the_kkt_conditions(qp):
    u_prev, f, b = active_problem(qp)
    solution = qp.solve(f, b)
    assert solution.status == "Solved"
    du, z = solution.du, solution.z
    slack = b - qp.A @ du
    scale = max(1.0, np.max(np.abs(f)))
    np.testing.assert_array_less(np.abs(qp.H @ du + f + qp.A.T @ z), 1e-6 * scale)  # stationarity
    assert np.min(slack) >= -1e-8  # primal feasibility
    assert np.min(z) >= -1e-9  # dual feasibility
    assert np.max(np.abs(z * slack)) <= 1e-7 * scale  # complementary slackness
    n = qp.n_moves
    assert np.max(z[: 2 * n]) > 1e-3, "a rate bound should be active in this problem"
    assert np.max(z[2 * n :]) > 1e-3, "an amplitude bound should be active in this problem"
    assert np.linalg.norm(du - qp.unconstrained(f)) > 1e-3  # the bounds changed the answer


def test_every_planned_input_and_move_stays_within_its_bound(qp):
    u_prev, f, b = active_problem(qp)
    du = qp.solve(f, b).du
    moves = du.reshape(10, 2)
    planned = u_prev + np.cumsum(moves, axis=0)
    limits = move_limits(RATE_MAX, 0.01, 0.1, 10)
    tol = 1e-9
    assert np.all(np.abs(moves) <= limits + tol)
    assert np.all(np.abs(planned) <= U_MAX + tol)
    assert np.max(np.abs(moves[0])) > 0.9 * limits[0].min()  # the first move is really rate-bound


def test_thesis_bounds_on_single_moves_would_let_the_plan_exceed_the_limits(qp):
    """Eq 3.5/3.8 bound du_j + u_prev; the same demand then plans inputs beyond +-25 deg."""
    u_prev, f, b = active_problem(qp)
    n = qp.n_moves
    eye = np.eye(n)
    thesis_A = sparse.csc_matrix(np.vstack([eye, -eye, eye, -eye]))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(
        sparse.csc_matrix(np.triu(qp.H)), f, thesis_A, b, [clarabel.NonnegativeConeT(4 * n)], settings
    )
    thesis_du = np.array(solver.solve().x)
    thesis_planned = u_prev + np.cumsum(thesis_du.reshape(10, 2), axis=0)
    assert np.max(np.abs(thesis_planned[:, 0])) > U_MAX[0] + 1e-3
    ours = u_prev + np.cumsum(qp.solve(f, b).du.reshape(10, 2), axis=0)
    assert np.max(np.abs(ours[:, 0])) <= U_MAX[0] + 1e-9


def test_infeasible_bounds_report_the_solver_status_and_no_moves(qp):
    u_prev = np.zeros(2)
    f = qp.gradient(np.zeros(4), u_prev, np.zeros(4))
    b = qp.constraint_vector(u_prev, 0.1, -0.1, -U_MAX, U_MAX)  # lower rate bound above upper
    solution = qp.solve(f, b)
    assert not solution.ok
    assert "Infeasible" in solution.status
    assert np.all(np.isnan(solution.du))
    # The solver recovers on the next, feasible problem.
    assert qp.solve(f, table_bounds(qp, u_prev)).ok


def test_weights_are_checked_against_the_model_sizes():
    model = true_discrete_model(0.1)
    pred = prediction_matrices(model.A, model.B, None, 5, 2)
    with pytest.raises(ValueError, match="need 4 weights"):
        MpcQp(pred, [1.0, 1.0], WEIGHTS_DU)
    with pytest.raises(ValueError, match="weights > 0"):
        MpcQp(pred, WEIGHTS_Y, [0.2, 0.0])
