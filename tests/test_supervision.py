"""The plant's supervision of the MPC's commands: checked where taken, reversion, hand-back,
departure; and the control-phase verdict of a run that did not get what it needed."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from plant_node.supervision import CommandSupervisor, SupervisionConfig
from plant_node.task import PlantTask
from rt_target.config.scenario import load_scenario
from rt_target.reports.tables import sim_json, sim_table
from rt_target.sim.engine import simulate

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")
LIMITS = (math.radians(25.0), math.radians(30.0))


from inprocess import cli


def supervisor(**changes) -> CommandSupervisor:
    return CommandSupervisor(dataclasses.replace(SupervisionConfig(), **changes), LIMITS)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (1e300, 0.0), (0.5, 0.0), (0.0, -0.6), (1.0,), "x"])
def test_a_command_not_finite_or_beyond_a_stop_is_dropped_and_counted(bad):
    sup = supervisor()
    state, taken = sup.take(sup.initial_state(), 50_000, bad)
    assert taken is None and state.rejected == 1 and state.missing == 0
    state, taken = sup.take(state, 50_010, (0.1, -0.1))
    assert taken == (0.1, -0.1) and state.bad_in_a_row == 0


def test_reversion_after_n_bad_ticks_in_a_row_and_hand_back_after_m_good():
    sup = supervisor(reversion_after=3, reengage_after=4)
    state = sup.initial_state()
    for i, command in enumerate([None, (math.nan, 0.0), None]):
        assert not state.reverted
        state, _ = sup.take(state, 100 + 10 * i, command)
    assert state.reverted and sup.flies_classic(state)
    assert state.reversions == ((120, "3 MPC commands in a row missing"),)
    assert (state.missing, state.rejected) == (2, 1)
    for i in range(3):  # three good ones are not yet enough
        state, taken = sup.take(state, 130 + 10 * i, (0.01, 0.0))
        assert taken is None and state.reverted
    state, taken = sup.take(state, 160, (0.02, 0.0))
    assert taken == (0.02, 0.0) and not state.reverted and state.reengagements == (160,)


def test_a_latched_reversion_never_hands_back_and_hold_mode_flies_no_classical_law():
    sup = supervisor(reversion_after=1, reengage_after=0, reversion="hold")
    state, _ = sup.take(sup.initial_state(), 10, None)
    assert state.reverted and not sup.flies_classic(state)
    for k in range(20, 2000, 10):
        state, taken = sup.take(state, k, (0.0, 0.0))
        assert taken is None
    assert state.reverted and state.reengagements == ()


def test_departure_limits_and_non_finite_states():
    sup = supervisor()
    assert sup.departure((0.1, 1.0, 0.0, 3.0)) is None
    assert "beta" in sup.departure((math.radians(21), 0.0, 0.0, 0.0))
    assert "|p|" in sup.departure((0.0, -math.radians(181), 0.0, 0.0))
    assert "not finite" in sup.departure((0.0, 0.0, math.nan, 0.0))
    assert "not finite" in sup.departure((0.0, 0.0, 0.0, -math.inf))


def test_the_plant_flies_the_classical_law_after_reversion_in_lockstep():
    """A forged NaN for every MPC tick after 52 s: the plant rejects all of them, reverts
    after 5 and the classical law flies the aircraft within its limits to the end."""
    scenario = load_scenario()
    task = PlantTask(scenario, controller="mpc")
    state = task.initial_state()
    claw_task = PlantTask(scenario, controller="classic")
    applied_nan = False
    for k in range(scenario.total_ticks):
        command = (math.nan, math.nan) if k >= 52_000 else (0.0, 0.0)
        state, record = task.fly(state, command if k % 10 == 0 else None)
        applied_nan = applied_nan or not all(math.isfinite(c) for c in record.command)
    sup = state.supervision
    assert not applied_nan
    assert sup.reversions[0][0] == 52_040 and sup.rejected == (scenario.total_ticks - 52_000) // 10
    assert state.departure is None
    assert claw_task.supervisor.departure(state.plant) is None


def test_no_model_means_reversion_a_verdict_and_exit_3(tmp_path):
    """Training without excitation: the DMDc refuses, no model comes, every MPC command is
    missing; the plant reverts to the classical law, and `sim` says so and exits 3."""
    layer = tmp_path / "silent.toml"
    text = Path(SHORT).read_text().replace("amplitude_deg = 2.5", "amplitude_deg = 0.0").replace(
        "amplitude_deg = 6.0", "amplitude_deg = 0.0")  # fmt: skip
    layer.write_text(text)
    scenario = load_scenario(str(layer))
    result = simulate(scenario)
    control = sim_json(result)["control"]
    assert control["ok"] is False
    assert any("no model" in why for why in control["why"])
    assert control["reversions"][0]["tick"] == scenario.control_start_tick + 4 * scenario.period_ticks("mpc")
    proc = cli("sim", "--scenario", str(layer), "--json")
    assert proc.returncode == 3, proc.stderr
    assert json.loads(proc.stdout)["control"]["ok"] is False


def test_a_diverging_classical_law_departs_ends_the_simulation_and_exits_3(tmp_path):
    layer = tmp_path / "diverge.toml"
    layer.write_text("[claw]\nk_p = 8.0\n")
    proc = cli("sim", "--controller", "classic", "--scenario", str(layer), "--json")
    assert proc.returncode == 3
    data = json.loads(proc.stdout)  # valid JSON: no NaN anywhere
    departure = data["control"]["departure"]
    assert departure and departure["t_s"] < 70.0 and data["sim_s"] < 70.0
    table = sim_table(data)  # what `rt-target sim` prints without --json
    assert "NOT OK: the aircraft departed at" in table and "nan" not in table.lower()


def test_the_mpc_plans_from_the_command_in_effect_when_it_was_not_its_own():
    from mpc_node.task import MpcTask
    from plant_node.linearize import true_discrete_model
    from rt_target.core.signals import ModelUpdate, MpcSample

    scenario = load_scenario()
    task = MpcTask(scenario)
    start = scenario.control_start_tick - 10
    update = ModelUpdate(0, 0, true_discrete_model(scenario.config_of("mpc").ts_s), {})
    state, first = task.decide(task.initial_state(), MpcSample(start, 1, (0.0,) * 4, (0.0, 0.0), 0.5, 0.0), update)
    ours = MpcSample(start + 10, 2, (0.0,) * 4, first.command, 0.5, 0.0)
    held = MpcSample(start + 10, 2, (0.0,) * 4, (0.0, 0.0), 0.5, 0.0)  # the plant flew something else
    _, after_ours = task.decide(state, ours)
    _, after_held = task.decide(state, held)
    step = math.radians(80.0) * 0.01  # the aileron's rate limit over one MPC period
    assert abs(after_held.command[0] - 0.0) <= step + 1e-12  # re-planned from 0, within one step of it
    assert abs(after_ours.command[0] - first.command[0]) <= step + 1e-12
    assert after_held.command != after_ours.command


def _oscillation(t_s, p_dps, p_com_dps):
    from plant_node.metrics import sustained_oscillation

    return sustained_oscillation(t_s, np.radians(p_dps), np.radians(p_com_dps), np.ones(t_s.size, bool))


def test_the_oscillation_criterion_on_a_limit_cycle_a_damped_one_and_a_step_response():
    t = np.arange(0.0, 30.0, 0.001)
    p_com = np.where((t % 8.0) < 2.0, 30.0, np.where((t % 8.0) < 4.0, -30.0, 0.0))  # doublets
    # Sustained: +-120 deg/s at 0.31 Hz about the commands (the classical law's with half an aileron).
    cycle = _oscillation(t, p_com + 120.0 * np.sin(2 * np.pi * 0.31 * t), p_com)
    assert cycle is not None and cycle["half_cycles"] >= 6 and cycle["from_s"] < 5.0
    assert cycle["period_s"] == pytest.approx(1 / 0.31, rel=0.1) and "sustained oscillation" in cycle["why"]
    # Damped: swings of 60 deg/s across the command that die out within two cycles: not sustained.
    damped = p_com + 60.0 * np.exp(-t / 1.5) * np.sin(2 * np.pi * 0.5 * t)
    assert _oscillation(t, damped, p_com) is None
    # A first-order response to the doublets with 20 % overshoot crosses no band of 30 deg/s.
    step = np.zeros_like(t)
    for k in range(1, t.size):
        step[k] = step[k - 1] + 0.001 / 0.1 * (1.2 * p_com[k] - step[k - 1])
    assert _oscillation(t, step, p_com) is None


def test_a_limit_cycle_after_the_damage_is_a_control_phase_not_flown_as_asked(tmp_path):
    """The classical law with half an aileron swings +-150 deg/s and never departs: its
    control phase was not flown as asked, and sim says so and exits 3."""
    proc = cli("sim", "--scenario", "aileron_damage", "--controller", "classic", "--json")
    data = json.loads(proc.stdout)
    assert proc.returncode == 3 and data["control"]["ok"] is False and data["control"]["departure"] is None
    oscillation = data["metrics"]["sustained_oscillation"]
    assert oscillation and 60.0 < oscillation["from_s"] < 90.0 and oscillation["half_cycles"] >= 10
    assert any("sustained oscillation" in why for why in data["control"]["why"])
    assert "NOT OK: a sustained oscillation" in sim_table(data)


@pytest.mark.parametrize("args", [["--controller", "mpc"], ["--controller", "classic"],
                                  ["--scenario", "aileron_damage", "--controller", "mpc"],
                                  ["--scenario", "airspeed_change", "--controller", "classic"],
                                  ["--scenario", "bank_to_bank", "--controller", "classic"]])  # fmt: skip
def test_good_flights_have_no_sustained_oscillation(args):
    proc = cli("sim", *args, "--json")
    data = json.loads(proc.stdout)
    assert data["metrics"]["sustained_oscillation"] is None and data["control"]["ok"] is True, data["control"]
