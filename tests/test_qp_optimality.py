"""tools/qp_optimality.py measures distance from the optimum rightly (zero at an exactly solved
KKT system, growing with each kind of error, a wrong working set refused), and on the QPs of
one flight DAQP is at least as close to the optimum as Clarabel (docs/mpc.md, "QP solver")."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import qp_optimality as opt  # noqa: E402
import solver_agreement  # noqa: E402

from rt_target.config.scenario import load_scenario  # noqa: E402

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


@pytest.fixture(scope="module")
def flight_qps():
    """The QPs of the short scenario's control phase as DAQP flies it, each with both answers."""
    qps, _ = solver_agreement.flight(load_scenario([SHORT]), "daqp")
    with_bounds = [q for q in qps if len(opt.daqp_working_rows(q["daqp"].active_set))]
    without = [q for q in qps if not len(opt.daqp_working_rows(q["daqp"].active_set))]
    assert len(with_bounds) >= 5 and len(without) >= 5, "the test needs QPs with and without a bound active"
    return with_bounds[:: max(1, len(with_bounds) // 8)] + without[:: max(1, len(without) // 4)]


def test_the_working_rows_are_the_rows_of_a_that_daqp_holds_at_its_bounds():
    n = 4  # 4 simple bounds on du, then 4 rows of T
    active = np.array([1, 0, 3, 0, 0, 3, 0, 1], dtype=np.intc)
    # du_0 at its upper (row 0), du_2 at its lower (row n + 2), T row 1 at its lower (row 3n + 1), T row 3 upper (2n + 3)
    assert opt.daqp_working_rows(active).tolist() == [0, n + 2, 2 * n + 3, 3 * n + 1]


def test_the_kkt_residuals_are_zero_at_an_exactly_solved_kkt_system_and_grow_with_each_error(flight_qps):
    rng = np.random.default_rng(5)
    for q in flight_qps:
        qp, f, b = q["qp"], q["f"], q["b"]
        H, A = qp.H, qp.A
        rows = opt.daqp_working_rows(q["daqp"].active_set)
        exact = opt.exact_optimum(H, f, A, b, rows)
        assert exact.certified, exact.why
        assert 0 < exact.rounding_bound < 1e-9
        residuals, floors = opt.kkt_residuals(H, f, A, b, exact.du, exact.z), opt.kkt_floors(H, f, A, b, exact.du, exact.z)
        for k in opt.RESIDUALS:
            assert residuals[k] <= floors[k], k
        # the primal moved by 1e-6 rad: stationarity grows by H times it (H >= 0.2 I)
        step = 1e-6 * rng.standard_normal(len(f))
        moved = opt.kkt_residuals(H, f, A, b, exact.du + step, exact.z)["stationarity"]
        assert moved >= 0.2 * np.linalg.norm(step) / np.sqrt(len(f)) and moved > 1e3 * floors["stationarity"]
        # a row pushed 1e-7 past its bound: primal feasibility says by how much
        slack = b - A @ exact.du
        i = int(np.argmin(slack))
        pushed = exact.du + A[i] * (slack[i] + 1e-7) / (A[i] @ A[i])
        assert opt.kkt_residuals(H, f, A, b, pushed, exact.z)["primal"] == pytest.approx(1e-7, rel=1e-6)
        # a multiplier on a row 1e-3 or more from its bound: complementarity is their product
        loose = int(np.argmax(slack))
        z = exact.z.copy()
        z[loose] = 1e-4
        assert opt.kkt_residuals(H, f, A, b, exact.du, z)["complementarity"] == pytest.approx(1e-4 * slack[loose])
        # a multiplier below zero: dual feasibility
        z[loose] = -1e-5
        assert opt.kkt_residuals(H, f, A, b, exact.du, z)["dual"] == pytest.approx(1e-5)


def test_a_working_set_that_is_not_the_optimums_is_refused(flight_qps):
    q = next(q for q in flight_qps if len(opt.daqp_working_rows(q["daqp"].active_set)))
    qp, f, b = q["qp"], q["f"], q["b"]
    rows = opt.daqp_working_rows(q["daqp"].active_set)
    dropped = opt.exact_optimum(qp.H, f, qp.A, b, rows[1:])  # an active bound let go: the moves cross it
    assert not dropped.certified and "violated" in dropped.why
    optimum = opt.exact_optimum(qp.H, f, qp.A, b, rows)
    loose = int(np.argmax(b - qp.A @ optimum.du))
    held = opt.exact_optimum(qp.H, f, qp.A, b, np.sort(np.append(rows, loose)))  # a bound far off held: pulled back
    assert not held.certified and "multiplier" in held.why


def test_daqp_is_at_least_as_close_to_the_optimum_as_clarabel_on_a_flights_qps(flight_qps):
    for q in flight_qps:
        qp, f, b, ours, theirs = q["qp"], q["f"], q["b"], q["daqp"], q["clarabel"]
        assert ours.ok and theirs.ok
        exact = opt.exact_optimum(qp.H, f, qp.A, b, opt.daqp_working_rows(ours.active_set))
        nu = qp.prediction.n_inputs
        ours_d = np.max(np.abs(ours.du[:nu] - exact.du[:nu]))
        theirs_d = np.max(np.abs(theirs.du[:nu] - exact.du[:nu]))
        assert opt.at_least_as_close(ours_d, theirs_d, exact.rounding_bound)
        r_ours = opt.kkt_residuals(qp.H, f, qp.A, b, ours.du, ours.z)
        r_theirs = opt.kkt_residuals(qp.H, f, qp.A, b, theirs.du, theirs.z)
        floors = opt.kkt_floors(qp.H, f, qp.A, b, ours.du, ours.z)
        for k in opt.RESIDUALS:
            assert opt.at_least_as_close(r_ours[k], r_theirs[k], floors[k]), k
