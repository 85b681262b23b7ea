"""The QP's two solvers: DAQP finds the optimum Clarabel approximates, falls back to
Clarabel when it has none, and stays a function of its inputs; the Clarabel path flies
what it flew before the step was made cheaper, bit for bit."""

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mpc_node.integral import IntegralAction
from mpc_node.limiter import limit_command, limit_values
from mpc_node.qp import DAQP_MAX_ITERATIONS, MpcQp
from mpc_node.task import MpcTask
from plant_node.linearize import trim_linearization, true_discrete_model
from plant_node.metrics import control_metrics
from rt_target.config.scenario import load_scenario
from rt_target.core.config_reader import ScenarioError
from rt_target.core.signals import ModelUpdate, MpcSample
from rt_target.reports.tables import sim_json
from rt_target.sim.engine import simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import qp_optimality  # noqa: E402

START = 50_000  # control_start_tick of the default scenario
SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")
# DAQP's first move may differ from Clarabel's as the MPC calls it (tolerances 1e-8) by no more
# than Clarabel's own accuracy on these QPs: on the study's flights Clarabel's first move is up
# to 4.5e-4 rad from the optimum (from -H^-1 f where no bound is active), DAQP's within 1e-12
# (docs/mpc.md, "QP solver"). A regression bound, not the acceptance tolerance for the default.
CLARABEL_ACCURACY_RAD = 5e-4
KKT_TOLERANCE = 1e-9  # DAQP's optimum: stationarity, feasibility, complementarity


def with_solver(scenario, solver):
    return scenario.with_config("mpc", dataclasses.replace(scenario.config_of("mpc"), solver=solver))


def roll_flight(task, n_steps=600):
    """The task flying the true linear aircraft at 10 ms through +-30 deg/s roll-rate steps
    (the bench's problem: rate and amplitude bounds bind), every QP it solves recorded as
    (f, b, warm start, solution)."""
    state = task.take_model(task.initial_state(), ModelUpdate(250, 25_100, true_discrete_model(0.1), {}))
    qp, solved = state.controller.qp, []
    solve = qp.solve

    def recording(f, b, warm_start=None):
        solution = solve(f, b, warm_start)
        solved.append((f, b, warm_start, solution))
        return solution

    qp.solve = recording
    fine = trim_linearization().discretize(0.01)
    x, applied, tick, commands = np.zeros(4), (0.0, 0.0), START - 10, []
    for j in range(n_steps):
        p_com = math.radians((30.0, 0.0, -30.0, 0.0)[(j // 150) % 4])
        state, command = task.decide(state, MpcSample(tick, 2, tuple(x), applied, p_com, 0.0))
        commands.append(command)
        x = fine.A @ x + fine.B @ np.array(applied)
        applied, tick = command.command, tick + 10
    qp.solve = solve
    return state, qp, solved, commands


@pytest.fixture(scope="module")
def daqp_flight(default_scenario):
    return roll_flight(MpcTask(with_solver(default_scenario, "daqp")))


def kkt_residual(qp, f, b, solution) -> float:
    """The largest of the four KKT residuals of A du <= b at a solution and its duals (tools/qp_optimality.py)."""
    return max(qp_optimality.kkt_residuals(qp.H, f, qp.A, b, solution.du, solution.z).values())


def test_daqp_finds_the_optimum_of_every_qp_and_stays_within_clarabels_accuracy_of_clarabel(daqp_flight):
    state, qp, solved, _ = daqp_flight
    assert state.daqp_fallbacks == 0 and all(s.solver == "daqp" for *_, s in solved)
    worst_kkt, worst_unconstrained, worst_from_clarabel, bound_active = 0.0, 0.0, 0.0, 0
    for f, b, _, ours in solved:
        theirs = qp.solve_clarabel(f, b)
        assert theirs.ok
        worst_kkt = max(worst_kkt, kkt_residual(qp, f, b, ours))
        if np.any(ours.active_set):
            bound_active += 1
        else:  # no bound in the working set: the optimum is -H^-1 f, whoever solves
            worst_unconstrained = max(worst_unconstrained, np.max(np.abs(ours.du - qp.unconstrained(f))))
        objective = lambda du: 0.5 * du @ qp.H @ du + f @ du  # noqa: E731
        assert objective(ours.du) <= objective(theirs.du) + 1e-12
        worst_from_clarabel = max(worst_from_clarabel, np.max(np.abs(ours.du[:2] - theirs.du[:2])))
    assert bound_active > 100 and len(solved) - bound_active > 100, "the test needs QPs with and without bounds"
    assert worst_kkt <= KKT_TOLERANCE
    assert worst_unconstrained <= 1e-10
    assert worst_from_clarabel <= CLARABEL_ACCURACY_RAD


def test_daqp_is_warm_started_from_the_last_optimum_and_lands_on_the_cold_optimum(daqp_flight):
    _, qp, solved, _ = daqp_flight
    warm_iterations, cold_iterations = [], []
    for f, b, warm_start, ours in solved:
        cold = qp.solve_daqp(f, b, None)
        np.testing.assert_allclose(ours.du, cold.du, rtol=0, atol=1e-9)
        warm_iterations.append(ours.iterations)
        cold_iterations.append(cold.iterations)
    assert sum(w is not None for _, _, w, _ in solved) == len(solved) - 1  # all but the first start warm
    assert np.mean(warm_iterations) < np.mean(cold_iterations)
    assert max(warm_iterations) < DAQP_MAX_ITERATIONS


def test_a_daqp_solve_depends_on_its_inputs_alone(daqp_flight):
    """The step is state in, state out: DAQP's workspace keeps no trace of earlier solves."""
    _, qp, solved, _ = daqp_flight
    picked = solved[::37]
    first = [qp.solve_daqp(f, b, warm).du for f, b, warm, _ in picked]
    again = [qp.solve_daqp(f, b, warm).du for f, b, warm, _ in reversed(picked)][::-1]
    for a, b, (*_, flown) in zip(first, again, picked):
        assert a.tobytes() == b.tobytes() == flown.du.tobytes()


def test_daqp_duals_satisfy_the_kkt_conditions_of_a_bound_problem():
    """Upper and lower bounds in the working set (the sense flags of the warm start)."""
    from mpc_node.prediction import prediction_matrices
    from mpc_node.schedule import move_limits

    model = true_discrete_model(0.1)
    qp = MpcQp(prediction_matrices(model.A, model.B, None, 40, 10), [10.0, 1.0, 0.0, 0.0], [0.2, 0.2], "daqp")
    limits = move_limits(np.radians([80.0, 120.0]), 0.01, 0.1, 10)
    u_max = np.radians([25.0, 30.0])
    for u_prev, p_com in ((np.radians([24.0, -5.0]), -1.5), (np.radians([-24.0, 5.0]), 1.5)):
        f = qp.gradient(np.zeros(4), u_prev, np.array([0.05, p_com, 0.0, 0.0]))
        b = qp.constraint_vector(u_prev, -limits, limits, -u_max, u_max)
        solution = qp.solve(f, b)
        assert solution.solver == "daqp" and solution.ok
        assert kkt_residual(qp, f, b, solution) <= KKT_TOLERANCE
        assert np.max(solution.z[2 * qp.n_moves :]) > 1e-3, "an amplitude bound should be active"
        warm = qp.solve(f, b, solution.active_set)  # the working set it found, given back
        assert warm.iterations <= 1 and np.max(np.abs(warm.du - solution.du)) <= 1e-12


def test_daqp_at_its_iteration_limit_falls_back_to_clarabel_and_is_counted(default_scenario):
    daqp_task, clarabel_task = MpcTask(with_solver(default_scenario, "daqp")), MpcTask(with_solver(default_scenario, "clarabel"))
    update = ModelUpdate(250, 25_100, true_discrete_model(0.1), {})
    d_state = daqp_task.take_model(daqp_task.initial_state(), update)
    c_state = clarabel_task.take_model(clarabel_task.initial_state(), update)
    d_state.controller.qp._daqp.settings = {"iter_limit": 1}
    sample = MpcSample(START - 10, 2, (0.01, 0.2, 0.0, 0.1), (0.05, -0.02), 0.5, 0.0)
    d_state, d_command = daqp_task.decide(d_state, sample)
    c_state, c_command = clarabel_task.decide(c_state, sample)
    assert d_command == c_command and not d_command.fallback  # Clarabel's answer, flown
    assert d_state.daqp_fallbacks == 1 and d_state.fallbacks == 0
    report = MpcTask.report(d_state)
    assert report["solver"] == "daqp" and report["daqp_fallbacks"] == 1
    assert report["daqp_note"] == f"tick {START - 10}: DAQP exit flag -4, left to Clarabel (Solved)"
    assert d_state.memory.active_set is None  # the next DAQP solve starts cold
    d_state.controller.qp._daqp.settings = {"iter_limit": DAQP_MAX_ITERATIONS}
    d_state, d_command = daqp_task.decide(d_state, sample._replace(tick=START, applied_command=d_command.command))
    assert d_state.daqp_fallbacks == 1 and d_state.memory.active_set is not None
    assert MpcTask.report(c_state)["daqp_fallbacks"] == 0


def test_an_infeasible_qp_goes_from_daqp_to_clarabel_and_then_holds_the_command(default_scenario, monkeypatch):
    task = MpcTask(with_solver(default_scenario, "daqp"))
    state, _, _, commands = roll_flight(task, 5)
    controller = state.controller
    infeasible = controller.qp.constraint_vector(np.zeros(2), 0.1, -0.1, -1.0, 1.0)  # lower rate bound above upper
    monkeypatch.setattr(controller, "bounds", lambda memory, u_int: infeasible)
    state, held = task.decide(state, MpcSample(START + 40, 2, (0.0, 0.2, 0.0, 0.0), commands[-1].command, 0.5, 0.0))
    assert held.fallback and "Infeasible" in held.solve_status  # Clarabel's verdict
    assert held.command == commands[-1].command
    assert state.fallbacks == 1 and state.daqp_fallbacks == 1 and "DAQP" in state.daqp_note


def test_the_solver_is_read_from_the_scenario_and_a_bad_name_is_refused(tmp_path, default_scenario):
    assert default_scenario.config_of("mpc").solver == "daqp"  # Clarabel its fallback (docs/mpc.md, "QP solver")
    path = tmp_path / "s.toml"
    path.write_text('[mpc]\nsolver = "daqp"\n')
    assert load_scenario([str(path)]).config_of("mpc").solver == "daqp"
    path.write_text('[mpc]\nsolver = "osqp"\n')
    with pytest.raises(ScenarioError) as raised:
        load_scenario([str(path)])
    message = str(raised.value)
    assert "\n" not in message and "mpc.solver = 'osqp': must be one of \"clarabel\", \"daqp\"" in message


# ------------------------------------------------- the Clarabel path, bit for bit


def reference_step(controller, memory, x, reference):
    """The control step as it was before its two-element arithmetic left numpy (kept here
    verbatim as the reference): (command, u_int) of a step whose QP solves."""
    x, reference = np.asarray(x, dtype=float), np.asarray(reference, dtype=float)
    integral = controller.integral
    u_int = np.array(memory.u_int, dtype=float)
    for loop in integral.loops:
        u_int[loop.input] += loop.gain * integral.dt_s * (reference[loop.output] - x[loop.output])
    u_int = np.clip(u_int, -integral.limits, integral.limits)
    qp = controller.qp
    f = qp.Fx @ x + qp.Fu @ memory.u_mpc - qp.Fr @ reference
    du_hi, du_lo = controller.move_max.copy(), -controller.move_max.copy()
    d_int = u_int - memory.u_int
    du_hi[0] -= d_int
    du_lo[0] -= d_int
    b = qp.constraint_vector(memory.u_mpc, du_lo, du_hi, -controller.u_max - u_int, controller.u_max - u_int)
    solution = qp.solve_clarabel(f, b)
    wanted = memory.u_mpc + solution.du[: controller.n_inputs] + u_int
    command, _ = limit_command(wanted, memory.u_cmd, controller.u_max, controller.step_max)
    return command, u_int, b


def test_the_clarabel_path_flies_the_reference_step_bit_for_bit():
    """A lockstep flight (tests/scenarios/short.toml, the DMDc's model): every control step's
    command, integral and bounds equal the reference step's bytes."""
    scenario = with_solver(load_scenario([SHORT]), "clarabel")
    task = MpcTask(scenario)
    checked = []
    build = task.build_controller

    def building(model):
        controller = build(model)
        step, bounds = controller.step, controller.bounds

        def checking(memory, x, reference, *timer):  # timer: the task's phase timer (rt_target.core.phases)
            nxt, outcome = step(memory, x, reference, *timer)
            if not outcome.fallback:
                command, u_int, b = reference_step(controller, memory, x, reference)
                assert outcome.command.tobytes() == command.tobytes()
                assert nxt.u_int.tobytes() == u_int.tobytes()
                assert bounds(memory, controller.integral.step(memory.u_int, reference, np.asarray(x))).tobytes() == b.tobytes()
                checked.append(outcome.command)
            return nxt, outcome

        controller.step = checking
        return controller

    task.build_controller = building
    result = simulate(scenario, "mpc", tasks={"mpc": task})
    assert len(checked) == len(result.commands) > 150
    summary = sim_json(result)["mpc"]
    assert summary["solver"] == "clarabel" and summary["daqp_fallbacks"] == 0


def test_a_daqp_flight_flies_clarabels_table_5_6_figures():
    scenario = load_scenario([SHORT])
    flights = {solver: simulate(with_solver(scenario, solver), "mpc") for solver in ("clarabel", "daqp")}
    ours, theirs = (control_metrics(flights[s].trace) for s in ("daqp", "clarabel"))
    assert abs(ours["tau_r_s"] - theirs["tau_r_s"]) <= 0.001
    assert abs(ours["p_max_dps"] - theirs["p_max_dps"]) <= 0.05
    assert abs(ours["beta_max_deg"] - theirs["beta_max_deg"]) <= 0.01
    assert ours["meets"] == theirs["meets"]
    report = flights["daqp"].controller_report
    assert report["solver"] == "daqp" and report["daqp_fallbacks"] == 0 and report["fallbacks"] == 0
    assert report["limiter_acts"] == 0  # DAQP's bounds hold without the limiter's help
    commands = {s: np.array([c.command for c in flights[s].commands]) for s in flights}
    assert np.max(np.abs(commands["daqp"] - commands["clarabel"])) <= 2e-3


def test_the_fast_limiter_and_integral_compute_numpys_values_bit_for_bit():
    rng = np.random.default_rng(3)
    u_max, step = np.array([0.4, 0.5]), np.array([0.01, 0.02])
    for _ in range(2000):
        previous = rng.uniform(-0.6, 0.6, 2)
        command = np.where(rng.random(2) < 0.2, previous, rng.uniform(-0.6, 0.6, 2))  # ties at the window too
        expected, acted = limit_command(command, previous, u_max, step)
        got, got_acted = limit_values(command.tolist(), previous.tolist(), u_max.tolist(), step.tolist())
        assert np.array(got).tobytes() == expected.tobytes() and got_acted == acted
    integral = IntegralAction.from_model(true_discrete_model(0.1).B, 0.25, 0.25, 0.01, u_max)
    for _ in range(500):
        u_int, reference, measured = rng.uniform(-0.45, 0.45, 2), rng.normal(size=4) * 30, rng.normal(size=4)
        expected = np.array(u_int, dtype=float)
        for loop in integral.loops:
            expected[loop.input] += loop.gain * integral.dt_s * (reference[loop.output] - measured[loop.output])
        expected = np.clip(expected, -integral.limits, integral.limits)
        assert integral.step(u_int, reference, measured).tobytes() == expected.tobytes()
