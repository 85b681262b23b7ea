"""examples/jsbsim_f16: JSBSim's F-16 as the plant. It trims and holds its condition, steps
deterministically, is the truth the DMDc is scored against, and flies the pipeline in
lockstep and in real time, bit for bit alike."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from realrun import ended_well

pytest.importorskip("jsbsim")

from rt_target.config.scenario import load_scenario  # noqa: E402
from rt_target.core.modes import label_modes  # noqa: E402
from rt_target.sim.engine import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
F16 = str(ROOT / "examples" / "jsbsim_f16" / "scenario.toml")
SHORT = str(ROOT / "tests" / "scenarios" / "short.toml")
sys.path.insert(0, str(ROOT / "examples" / "jsbsim_f16"))

from f16_plant import (ALTITUDE_M, AIRSPEED_M_S, FT, F16Plant, F16PlantTask, f16_linearization,  # noqa: E402
                       f16_params_for)  # fmt: skip


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(F16)


def fly(plant, commands):
    x = plant.initial_state()
    states = [x]
    for command in commands:
        x = plant.step(x, command)
        states.append(x)
    return np.array(states)


def test_the_f16_trims_and_holds_its_condition_for_the_scenario_with_no_command(scenario):
    plant = F16Plant(f16_params_for(scenario))
    states = fly(plant, [(0.0, 0.0)] * scenario.total_ticks)
    # Trimmed level: the lateral states stay at zero within 1e-3 deg (deg/s); the autopilot
    # holds the altitude within 1 m and the airspeed within 0.05 m/s.
    assert np.max(np.abs(np.degrees(states[:, :4]))) < 1e-3
    assert np.all(states[:, 4:8] == 0.0)
    f16 = plant._jsbsim
    assert abs(f16.fdm["position/h-sl-ft"] * FT - ALTITUDE_M) < 1.0
    assert abs(f16.fdm["velocities/vt-fps"] * FT - AIRSPEED_M_S) < 0.05
    assert 8.0 < f16.fdm["aero/alpha-deg"] < 10.0  # the alpha it trims at (9.2 deg)


def test_two_fresh_instances_step_bit_for_bit_alike_and_a_flight_from_trim_repeats(scenario):
    t = np.arange(2000) * scenario.tick_s
    commands = list(zip(np.radians(3.0) * np.sin(2 * np.pi * 0.8 * t), np.radians(4.0) * np.sin(2 * np.pi * 1.3 * t)))
    first, second = F16Plant(f16_params_for(scenario)), F16Plant(f16_params_for(scenario))
    a = fly(first, commands)
    assert np.abs(np.degrees(a[-1, 1])) > 1.0  # it rolled: the commands reached JSBSim
    assert np.array_equal(a, fly(second, commands))
    # Flown again from trim, the same instance starts a fresh trimmed FGFDMExec.
    assert np.array_equal(a, fly(first, commands))
    with pytest.raises(RuntimeError, match="steps on from the state it returned last"):
        first.step(tuple(a[5]), (0.0, 0.0))


def test_the_linearisation_has_the_thesis_modes_and_signs_and_is_the_dmdc_truth(scenario):
    model = f16_linearization()
    modes = label_modes(model.eigenvalues())
    assert modes["dutch_roll"].imag > 1.0 and modes["dutch_roll"].real < 0
    assert modes["roll"].real < -0.3 and abs(modes["spiral"].real) < 0.05
    # Our surfaces keep the thesis's signs: +da rolls left, +dr yaws left and rolls right.
    assert model.B[1, 0] < 0 and model.B[2, 1] < 0 and model.B[1, 1] > 0
    from dmdc_node.task import DmdcTask

    dmdc = DmdcTask(scenario)
    assert np.array_equal(dmdc.true_model.A, model.discretize(0.1).A)
    assert dmdc.mode_references == label_modes(model.eigenvalues())


def beta_dot_from_body_accelerations(fdm) -> float:
    """d/dt asin(v / V) from JSBSim's body velocities and their derivatives (no wind): an
    independent beta_dot, not JSBSim's aero/betadot-rad_sec."""
    u, v, w = (fdm[f"velocities/{c}-aero-fps"] for c in "uvw")
    du, dv, dw = (fdm[f"accelerations/{c}dot-ft_sec2"] for c in "uvw")
    speed = math.sqrt(u * u + v * v + w * w)
    speed_dot = (u * du + v * dv + w * dw) / speed
    return (dv * speed - v * speed_dot) / (speed * speed * math.sqrt(1.0 - (v / speed) ** 2))


def test_the_derivatives_are_of_these_surfaces_whatever_was_asked_before():
    """beta_dot from one pass of JSBSim's models belongs to the pass before (its auxiliary
    model runs before the accelerations): the derivatives must be of the surfaces asked for."""
    from f16_plant import F16Jsbsim

    f16 = F16Jsbsim(0.001)
    surfaces = [(0.0, 0.0), (0.01, 0.0), (-0.01, 0.0), (0.0, 0.02), (0.01, -0.02), (0.0, 0.0)]
    for da, dr in surfaces:
        derivatives = f16.derivatives(da, dr)
        assert derivatives[0] == pytest.approx(beta_dot_from_body_accelerations(f16.fdm), rel=1e-9, abs=1e-12), (da, dr)
    for before in surfaces:  # the same surfaces give the same derivatives after any others
        f16.derivatives(*before)
        assert np.array_equal(f16.derivatives(0.01, -0.02), derivatives_at(f16, 0.01, -0.02))


def derivatives_at(f16, da, dr):
    f16.derivatives(0.0, 0.0)
    return f16.derivatives(da, dr)


def test_the_linearisations_b_is_the_central_difference_of_an_independent_beta_dot():
    from f16_plant import F16Jsbsim

    f16, step = F16Jsbsim(0.001), 1e-5
    b = f16_linearization().B
    for j in range(2):
        du = np.zeros(2)
        du[j] = step
        f16.derivatives(*du)
        plus = beta_dot_from_body_accelerations(f16.fdm)
        f16.derivatives(*-du)
        minus = beta_dot_from_body_accelerations(f16.fdm)
        assert b[0, j] == pytest.approx((plus - minus) / (2 * step), rel=1e-6)
    # The F-16's side force: +da (our sign) and +dr both push beta up at this trim.
    assert b[0, 0] > 0.001 and b[0, 1] > 0.005


def test_a_short_lockstep_run_flies_and_identifies_against_the_f16():
    scenario = load_scenario([F16, SHORT])
    assert scenario.graph.task_class("plant").__name__ == F16PlantTask.__name__
    result = simulate(scenario)
    ident = result.reports["dmdc"]
    assert ident.get("error") is None
    assert ident["mode_error_reference"] == "plant_linearization"
    assert ident["mode_error_pct"] == ident["mode_error_vs_plant_jacobian_pct"]
    truth = label_modes(f16_linearization().eigenvalues())
    assert ident["modes"]["roll"]["plant_jacobian"] == [truth["roll"].real, 0.0]
    assert all(math.isfinite(e) for e in ident["mode_error_pct"].values())
    assert result.commands and result.reports["plant"]["departure"] is None
    p = np.degrees(result.trace.x[result.trace.phase == 2, 1])
    assert np.max(p) > 15.0  # the MPC rolls the F-16 on the 30 deg/s command


@pytest.mark.realtime
def test_a_short_real_run_equals_its_lockstep(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", F16, "--scenario", SHORT,
                           "--out", str(out)], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert ended_well(proc.returncode, out), proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["compared_ticks"] == 6000
    if summary["first_transfer_miss_tick"] is None:
        assert summary["lockstep_match"] == 0.0, summary


def test_after_the_real_time_plants_warm_up_its_first_tick_loads_no_model(scenario, monkeypatch):
    """The warm-up flies a tick from trim; the loop's tick 0 then takes the spare trimmed
    FGFDMExec, built beforehand: no model is loaded or trimmed inside the real-time loop."""
    import f16_plant
    from plant_node.realtime import PlantTicker
    from rt_target.runtime.records import clock_columns
    from rt_target.runtime.shared_columns import SharedColumns

    short = load_scenario([F16, SHORT])
    task = short.graph.task_class("plant")(short, short.graph["plant"])
    columns = SharedColumns(clock_columns(type(task)), 10, None).columns
    ticker = PlantTicker(task, columns, 10)
    ticker.warm_up()
    built = []
    original = f16_plant.F16Jsbsim.__init__
    monkeypatch.setattr(f16_plant.F16Jsbsim, "__init__", lambda self, dt_s: (built.append(dt_s), original(self, dt_s))[1])
    for k in range(3):
        ticker.tick(k, {})
    assert built == []


def test_a_flight_from_trim_frees_no_fgfdmexec_inside_the_loop(scenario):
    """Tick 0 of a real run after the warm-up's tick takes the spare FGFDMExec; freeing the
    one the warm-up flew there cost that tick ~0.8 ms of CPU (a miss of ours at step 0)."""
    import weakref

    plant = F16Plant(f16_params_for(scenario))
    x0 = plant.initial_state()
    plant.step(x0, (0.0, 0.0))  # the warm-up's throwaway tick
    flown = weakref.ref(plant._jsbsim)
    plant.step(x0, (0.0, 0.0))  # the loop's tick 0: a flight from trim again
    assert plant._jsbsim is not flown() and flown() is not None


def test_the_study_refuses_the_f16_in_one_line_before_any_work():
    """The study resumes each case from a checkpoint of the plant's state, which JSBSim
    cannot restore: it failed with a worker's traceback after the prefix had run."""
    from test_study import study_main

    from rt_target.core.errors import UsageError

    with pytest.raises(UsageError, match=r"F16PlantTask .*cannot resume from a checkpoint.*rt-target sim"):
        study_main(["study", "--scenario", F16, "--seeds", "1", "--no-margins", "--noise", "clean"])
