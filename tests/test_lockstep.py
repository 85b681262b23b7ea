import numpy as np

from plant_node.task import PlantTask
from rt_target.core.rate_transition import MeasurementFrame, RateTransition
from rt_target.sim.engine import simulate


def test_rate_transition_tick_arithmetic():
    rt = RateTransition(10)
    assert rt.read_tick(4999) == 49_990 and rt.effective_tick(4999) == 50_000
    assert rt.is_release(50_000) and not rt.is_release(50_001)
    assert rt.step_of(50_009) == 5000


def test_measurement_frame_hands_over_the_ticks_since_the_last_release():
    frames = MeasurementFrame(3, 1)
    got = [frames.push(k, [k]) for k in range(7)]
    assert got[0].ravel().tolist() == [0]
    assert got[1] is None and got[2] is None
    assert got[3].ravel().tolist() == [1, 2, 3]
    assert got[6].ravel().tolist() == [4, 5, 6]


def test_classic_run_covers_70_s_and_reports_the_table_5_6_figures(classic_run):
    trace = classic_run.trace
    assert len(trace) == 70_000 and classic_run.sim_s == 70.0
    assert set(np.unique(trace.phase)) == {0, 1, 2}
    from plant_node.metrics import control_metrics

    m = control_metrics(trace)
    # The thesis's classical law: tau_r 0.59 s, p_max >= 30 deg/s, fails |beta| <= 2 deg.
    assert m["tau_r_s"] is not None and m["tau_r_s"] <= 1.0
    assert m["p_max_dps"] >= 30.0
    assert m["beta_max_deg"] > 2.0
    assert classic_run.wall_s < classic_run.sim_s  # far faster than real time


def test_lockstep_is_deterministic_with_noise(default_scenario):
    noisy = default_scenario.with_run_options(controller="classic").with_overrides(
        noise=type(default_scenario.noise)("high", 5, None)
    )
    a = simulate(noisy, end_tick=3000).trace
    b = simulate(noisy, end_tick=3000).trace
    np.testing.assert_array_equal(a.plant_state, b.plant_state)
    np.testing.assert_array_equal(a.measurement, b.measurement)
    assert np.std(a.measurement[:, 1] - a.x[:, 1]) > 0.01  # the noise is really there


def test_held_mpc_command_stays_applied_until_a_new_one_arrives(default_scenario):
    task = PlantTask(default_scenario, controller="mpc")
    state = task.initial_state()
    state = type(state)(default_scenario.control_start_tick, state.plant, state.claw, state.command)
    state, first = task.fly(state, (0.01, -0.02))
    state, held = task.fly(state, None)
    assert first.command == (0.01, -0.02) and first.mpc_command_applied
    assert held.command == (0.01, -0.02) and not held.mpc_command_applied
