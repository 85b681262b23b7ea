"""The MPC flying the nonlinear plant in lockstep with the TRUE discrete model (no DMDc).

A stand-in identifier task (mpc_node/fixed_model.py) publishes `true_discrete_model(0.1)`
once, at DMDc step 250 (tick 25 000, effective 25 100), so these figures isolate the MPC
from identification.
"""

import dataclasses

import numpy as np
import pytest

from mpc_node.fixed_model import FixedModelSource
from mpc_node.task import MpcTask
from plant_node.aircraft import AircraftParams
from plant_node.task import PlantTask
from plant_node.metrics import control_metrics
from rt_target.sim.engine import simulate


class RecordingMpcTask(MpcTask):
    """MpcTask that keeps its inputs and final state, for replay and counters."""

    def __init__(self, scenario, entry=None):
        super().__init__(scenario, entry)
        self.received, self.final_state = [], None

    def step(self, state, inputs):
        self.received.append(dict(inputs))
        state, outputs = super().step(state, inputs)
        self.final_state = state
        return state, outputs


def run_with_true_model(scenario, plant_task=PlantTask):
    scenario = scenario.with_run_options(controller="mpc")
    graph = scenario.graph
    mpc = RecordingMpcTask(scenario, graph["mpc"])
    tasks = {graph.clock.name: plant_task(scenario, graph.clock), "dmdc": FixedModelSource(scenario, graph["dmdc"]),
             "mpc": mpc}  # fmt: skip
    return simulate(scenario, tasks=tasks), mpc


@pytest.fixture(scope="module")
def true_model_run(default_scenario):
    return run_with_true_model(default_scenario)


def test_roll_criteria_of_table_5_6_are_met(true_model_run):
    result, _ = true_model_run
    m = control_metrics(result.trace)
    assert m["tau_r_s"] is not None and m["tau_r_s"] <= 1.0
    assert all(t is not None and t <= 1.0 for t in m["tau_r_steps_s"])
    assert m["p_max_dps"] >= 30.0


def test_sideslip_stays_within_2_deg_in_the_roll_from_wings_level(true_model_run):
    """The first roll (52-54 s) starts wings level and stays below 60 deg of bank."""
    trace = true_model_run[0].trace
    window = (trace.t_s >= 50.0) & (trace.t_s < 57.0)
    assert np.degrees(np.max(np.abs(trace.x[window, 3]))) < 60.0
    assert np.degrees(np.max(np.abs(trace.x[window, 0]))) <= 2.0


def test_sideslip_criterion_over_the_whole_control_phase(true_model_run):
    assert control_metrics(true_model_run[0].trace)["beta_max_deg"] <= 2.0


@pytest.fixture(scope="module")
def bank_to_bank():
    from rt_target.config.scenario import load_scenario

    return load_scenario("bank_to_bank")


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="bank-to-bank rolls reach ~-90 deg bank, where the model's linear gravity term "
    "g cos(alpha) phi / V overstates g cos(alpha) sin(phi) / V by 40-60 %: |beta| ~2.6 deg "
    "(docs/control.md)",
)
def test_sideslip_criterion_in_bank_to_bank_rolls(bank_to_bank):
    assert control_metrics(run_with_true_model(bank_to_bank)[0].trace)["beta_max_deg"] <= 2.0


def test_with_linear_kinematics_the_same_mpc_meets_the_sideslip_criterion(bank_to_bank):
    """The diagnosis of the xfail above: remove the plant's nonlinearity, keep everything else."""

    class LinearAircraftPlant(PlantTask):
        def __init__(self, scenario, entry=None, **options):
            super().__init__(scenario, entry, **options)
            params = dataclasses.replace(self.plant.params, aircraft=AircraftParams(nonlinear=False))
            self.plant = type(self.plant)(params)

    result, _ = run_with_true_model(bank_to_bank, LinearAircraftPlant)
    m = control_metrics(result.trace)
    assert m["beta_max_deg"] <= 2.0
    assert np.degrees(np.min(result.trace.x[result.trace.phase == 2, 3])) < -60.0  # same large bank


def test_applied_100_hz_commands_respect_the_10_ms_rate_bound_and_the_limits(true_model_run, default_scenario):
    result, _ = true_model_run
    trace = result.trace
    start = default_scenario.control_start_tick
    command = trace.command[start - 1 :]  # from the last open-loop command on
    step_max = np.radians(default_scenario.config_of("mpc").rate_limits_dps) * 0.01
    u_max = np.radians(default_scenario.config_of("mpc").input_limits_deg)
    changes = np.abs(np.diff(command, axis=0))
    assert np.all(changes <= step_max * (1 + 1e-12))
    assert np.all(np.abs(command) <= u_max)
    # The commands change only at MPC effective ticks (every 10 ms) and are held between.
    moving = np.flatnonzero(np.any(changes > 0, axis=1)) + start
    assert np.all(moving % default_scenario.period_ticks("mpc") == 0)
    assert np.max(changes[:, 0] / step_max[0]) > 0.5  # the bound is exercised, not vacuous


def test_every_control_step_solves_and_the_run_is_fast(true_model_run, default_scenario):
    result, mpc = true_model_run
    n_active = (default_scenario.total_ticks - default_scenario.control_start_tick) // 10 + 1
    assert len(result.commands) == n_active
    assert [c.effective_tick for c in result.commands] == list(range(50_000, 70_001, 10))
    assert not any(c.fallback for c in result.commands)
    report = MpcTask.report(mpc.final_state)
    assert report["fallbacks"] == 0 and report["steps_without_model"] == 0 and report["model_step"] == 250
    assert report["limiter_acts"] == 0  # the QP's bounds, not the final limiter, kept the limits
    assert result.wall_s < 20.0


def test_replaying_the_run_inputs_gives_the_same_commands_bit_for_bit(true_model_run, default_scenario):
    result, mpc = true_model_run
    task = MpcTask(default_scenario)
    state, replayed = task.initial_state(), []
    for inputs in mpc.received:
        state, outputs = task.step(state, inputs)
        if outputs["command"] is not None:
            replayed.append(outputs["command"])
    assert replayed == result.commands
