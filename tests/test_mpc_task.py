"""MpcTask's contract: activation, model handling, commands within limits, fallback, determinism."""

import dataclasses

import numpy as np
import pytest

from mpc_node.prediction import prediction_matrices
from mpc_node.task import MpcTask
from plant_node.linearize import trim_linearization, true_discrete_model
from rt_target.core.linear_model import LinearModel
from rt_target.core.signals import ModelUpdate, MpcSample

START = 50_000  # control_start_tick of the default scenario


def update(model=None, step=250):
    return ModelUpdate(step, step * 100 + 100, model or true_discrete_model(0.1), {})


def sample(tick, y=(0.0, 0.0, 0.0, 0.0), applied=(0.0, 0.0), p_com=0.0, beta_com=0.0):
    return MpcSample(tick, 2 if tick >= START else 1, tuple(y), tuple(applied), p_com, beta_com)


def with_mpc(scenario, **changes):
    return scenario.with_config("mpc", dataclasses.replace(scenario.config_of("mpc"), **changes))


@pytest.fixture(params=("daqp", "clarabel"))
def scenario_of_each_solver(request, default_scenario):
    """The default scenario with each QP solver: DAQP (the default) and Clarabel, its fallback."""
    return with_mpc(default_scenario, solver=request.param)


def linear_loop(task, n_steps, p_com_of_step, model_tick=25_100):
    """The task against the true linear aircraft at 10 ms (no actuators, no sensors), with
    the rate transition's one-period delay: step j reads x at 10j, its command acts from 10j+10."""
    fine = trim_linearization().discretize(0.01)
    state = task.initial_state()
    state, _ = task.decide(state, sample(model_tick), update())
    x, applied, commands = np.zeros(4), (0.0, 0.0), []
    tick = START - 10
    for j in range(n_steps):
        state, command = task.decide(state, sample(tick, x, applied, p_com_of_step(j)))
        commands.append(command)
        x = fine.A @ x + fine.B @ np.array(applied)  # the held command acts over [10j, 10j+10)
        applied = command.command
        tick += 10
    return state, commands


def test_no_command_before_the_step_whose_command_starts_the_control_phase(scenario_of_each_solver):
    task = MpcTask(scenario_of_each_solver)
    state, _ = task.decide(task.initial_state(), sample(25_100), update())
    state, command = task.decide(state, sample(START - 20))
    assert command is None and state.memory is None
    state, command = task.decide(state, sample(START - 10))
    assert command is not None
    assert (command.step, command.effective_tick) == (4999, START)
    assert command.fallback is False and command.solve_status == "Solved"
    assert len(command.command) == 2 and all(isinstance(v, float) for v in command.command)


def test_without_a_model_it_returns_none_and_records_why(default_scenario):
    task = MpcTask(default_scenario)
    state = task.initial_state()
    for tick in (START - 10, START):
        state, command = task.decide(state, sample(tick))
        assert command is None
    assert state.steps_without_model == 2
    assert "no model" in state.note
    state, command = task.decide(state, sample(START + 10), update())  # a late model still activates it
    assert command is not None and command.effective_tick == START + 20


def test_the_qp_is_built_when_the_model_arrives_not_in_control_steps(default_scenario, monkeypatch):
    task = MpcTask(default_scenario)
    state, _ = task.decide(task.initial_state(), sample(25_100), update())
    controller = state.controller
    assert controller is not None and state.model_step == 250

    def no_building(*args, **kwargs):
        raise AssertionError("a control step rebuilt the QP")

    monkeypatch.setattr("mpc_node.controller.MpcQp.__init__", no_building)
    monkeypatch.setattr("mpc_node.controller.prediction_matrices", no_building)
    for tick in range(START - 10, START + 100, 10):
        state, command = task.decide(state, sample(tick, p_com=0.5))
        assert command is not None and not command.fallback
    assert state.controller is controller


def test_unconstrained_first_command_is_the_first_move_of_minus_h_inverse_f(scenario_of_each_solver):
    loose = with_mpc(
        scenario_of_each_solver, input_limits_deg=(1e6, 1e6), rate_limits_dps=(1e9, 1e9),
        integral_gain_p=0.0, integral_gain_beta=0.0,
    )  # fmt: skip
    task = MpcTask(loose)
    model = true_discrete_model(0.1)
    state, _ = task.decide(task.initial_state(), sample(25_100), update(model))
    x, u_prev, p_com, beta_com = (0.01, -0.05, 0.02, 0.1), (0.02, -0.01), 0.5, 0.01
    state, command = task.decide(state, sample(START - 10, x, u_prev, p_com, beta_com))
    pred = prediction_matrices(model.A, model.B, None, 40, 10)
    Q = np.diag(np.tile([10.0, 1.0, 0.0, 0.0], 40))
    H = pred.Su.T @ Q @ pred.Su + np.diag(np.tile([0.2, 0.2], 10))
    r = np.tile([beta_com, p_com, 0.0, 0.0], 40)
    f = pred.Su.T @ Q @ (pred.Sx @ np.array(x) + pred.Su1 @ np.array(u_prev) - r)
    expected = np.array(u_prev) + np.linalg.solve(H, -f)[:2]
    np.testing.assert_allclose(command.command, expected, rtol=1e-6, atol=1e-9)


def test_commands_and_their_10_ms_changes_stay_within_the_limits(scenario_of_each_solver):
    task = MpcTask(scenario_of_each_solver)
    p_com = lambda j: 1.5 if (j // 40) % 2 == 0 else -1.5  # noqa: E731  hard, rate-limited demand
    state, commands = linear_loop(task, 240, p_com)
    u = np.array([c.command for c in commands])
    u_max = np.radians([25.0, 30.0])
    step_max = np.radians([80.0, 120.0]) * 0.01
    changes = np.abs(np.diff(np.vstack([[0.0, 0.0], u]), axis=0))
    assert np.all(np.abs(u) <= u_max)
    assert np.all(changes <= step_max * (1 + 1e-12))
    assert np.any(changes[:, 0] >= step_max[0] * (1 - 1e-6)), "the test needs the rate bound to bind"
    assert np.any(np.abs(u[:, 0]) >= u_max[0] * (1 - 1e-6)), "the test needs the amplitude bound to bind"
    assert state.fallbacks == 0 and not any(c.fallback for c in commands)
    assert state.limiter_acts == 0  # the QP's shifted bounds already held MPC + integral in limits


def test_an_infeasible_qp_falls_back_to_holding_the_last_command(scenario_of_each_solver, monkeypatch):
    task = MpcTask(scenario_of_each_solver)
    state, commands = linear_loop(task, 5, lambda j: 0.5)
    last = commands[-1]
    controller = state.controller
    infeasible = controller.qp.constraint_vector(np.zeros(2), 0.1, -0.1, -1.0, 1.0)
    monkeypatch.setattr(controller, "bounds", lambda memory, u_int: infeasible)
    u_int_before = state.memory.u_int.copy()
    state, held = task.decide(state, sample(START + 40, (0.0, 0.2, 0.0, 0.0), last.command, 0.5))
    assert held.fallback is True and "Infeasible" in held.solve_status
    assert held.command == last.command
    assert state.fallbacks == 1 and "fallback" in state.note
    np.testing.assert_array_equal(state.memory.u_int, u_int_before)  # the integral is frozen
    monkeypatch.undo()
    state, resumed = task.decide(state, sample(START + 50, (0.0, 0.2, 0.0, 0.0), held.command, 0.5))
    assert resumed.fallback is False and state.solved == 6


def test_the_task_step_is_decide_on_its_inputs_and_reports_a_fallback_as_an_event(default_scenario):
    task = MpcTask(default_scenario)
    release = task.transition.release_at(25_100)
    state, out = task.step(task.initial_state(), {"sample": sample(25_100), "model": update(), "release": release})
    assert out == {"command": None} and state.model_step == 250
    y = (np.nan, 0.1, 0.0, 0.0)
    inputs = {"sample": sample(START - 10, y), "model": None, "release": task.transition.release_at(START - 10)}
    stepped, out = task.step(state, inputs)
    decided, command = task.decide(state, inputs["sample"])
    assert out["command"] == command and MpcTask.report(stepped) == MpcTask.report(decided)
    assert stepped.fallbacks == 1
    assert command.fallback and out["events"] == [("qp_fallback", START - 10, {"status": "NonFiniteInput"})]


def test_a_non_finite_measurement_holds_the_command_and_spares_the_integral(scenario_of_each_solver):
    task = MpcTask(scenario_of_each_solver)
    state, commands = linear_loop(task, 5, lambda j: 0.5)
    u_int_before = state.memory.u_int.copy()
    state, held = task.decide(state, sample(START + 40, (np.nan, 0.1, 0.0, 0.0), commands[-1].command, 0.5))
    assert held.fallback and held.solve_status == "NonFiniteInput"
    assert held.command == commands[-1].command
    np.testing.assert_array_equal(state.memory.u_int, u_int_before)


def test_an_open_loop_command_beyond_the_limits_is_taken_as_the_plant_saturates_it(default_scenario):
    task = MpcTask(default_scenario)
    state, _ = task.decide(task.initial_state(), sample(25_100), update())
    state, first = task.decide(state, sample(START - 10, applied=(np.radians(40.0), np.radians(-50.0))))
    assert first.command[0] <= np.radians(25.0) and first.command[1] >= -np.radians(30.0)


def test_a_model_with_nan_is_rejected_and_the_previous_model_kept(default_scenario):
    task = MpcTask(default_scenario)
    state, _ = task.decide(task.initial_state(), sample(25_100), update())
    good = state.controller
    bad_A = true_discrete_model(0.1).A.copy()
    bad_A[0, 0] = np.nan
    state, _ = task.decide(state, sample(25_200), update(LinearModel(bad_A, true_discrete_model(0.1).B, 0.1), 251))
    assert state.controller is good and state.rejected_models == 1 and "non-finite" in state.note


def test_a_model_on_another_timebase_is_refused_with_the_valid_value(default_scenario):
    """Checked where it is taken: dropped and counted, the MPC carries on (a ValueError out of
    the step would have killed the MPC's process)."""
    task = MpcTask(default_scenario)
    state, _ = task.decide(task.initial_state(), sample(25_100), update(true_discrete_model(0.05)))
    assert state.rejected_models == 1 and state.controller is None
    assert "dt_s = 0.05: the model must be sampled every 0.1 s" in state.note
    state, _ = task.decide(state, sample(25_110), update(trim_linearization()))
    assert state.rejected_models == 2 and "dt_s = 0.0" in state.note


def test_a_model_of_the_wrong_shape_or_with_a_negative_real_eigenvalue_is_refused(default_scenario):
    from rt_target.core.linear_model import LinearModel

    task = MpcTask(default_scenario)
    good = true_discrete_model(0.1)
    state, _ = task.decide(task.initial_state(), sample(25_100), update(good))
    assert state.controller is not None
    for bad in (LinearModel(np.eye(3), np.ones((3, 2)), 0.1), LinearModel(np.eye(4), np.ones((4, 3)), 0.1),
                LinearModel(np.diag([0.9, 0.9, 0.9, -0.5]), good.B, 0.1)):  # fmt: skip
        before = state.controller
        state, _ = task.decide(state, sample(25_110), update(bad))
        assert state.controller is before  # the previous model stays
    assert state.rejected_models == 3 and "negative real axis" in state.note


def test_integral_gains_take_their_signs_from_the_delivered_model(default_scenario):
    task = MpcTask(default_scenario)
    model = true_discrete_model(0.1)
    state, _ = task.decide(task.initial_state(), sample(25_100), update(model))
    assert MpcTask.report(state)["integral_gains"] == {"p->da": -0.25, "beta->dr": 0.25}
    flipped = LinearModel(model.A, -model.B, 0.1)  # a model with the opposite sign convention
    state, _ = task.decide(state, sample(25_200), update(flipped, 251))
    assert MpcTask.report(state)["integral_gains"] == {"p->da": 0.25, "beta->dr": -0.25}


def test_same_inputs_give_the_same_commands_bit_for_bit(scenario_of_each_solver):
    p_com = lambda j: 0.52 if 20 <= j < 120 else 0.0  # noqa: E731
    _, a = linear_loop(MpcTask(scenario_of_each_solver), 200, p_com)
    _, b = linear_loop(MpcTask(scenario_of_each_solver), 200, p_com)
    assert [c.command for c in a] == [c.command for c in b]
    assert a == b
