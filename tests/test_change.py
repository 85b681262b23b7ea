"""An aircraft that changes in flight ([change]): the scenario keys, the plant before and
after, the lockstep and real runs, and the study's section on it."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from realrun import ended_well
from test_realtime_run import assert_matches_lockstep
from test_study import _legibility_faults, study_main

from plant_node.aircraft import AircraftParams
from rt_target.apps.study import change, report
from rt_target.config.scenario import ScenarioError, load_scenario
from rt_target.reports.tables import sim_json
from rt_target.sim.engine import simulate

HERE = Path(__file__).parent / "scenarios"
SHORT, AT_5S = str(HERE / "short.toml"), str(HERE / "change_at_5s.toml")
SCENARIOS = ("aileron_damage", "airspeed_change")


def short_change(name):
    return [name, SHORT, AT_5S]


@pytest.mark.parametrize("text, message", [
    ("[change]\nat_s = 200.0\nairspeed_m_s = 120.0\n", "change.at_s = 200.0: must lie before the flight's end_s = 70"),
    ("[change]\nat_s = 60.0\n", "says no change"),
    ("[change]\nat_s = 60.0\nairspeed_m_s = 20.0\n", "change.airspeed_m_s = 20.0: must be a number >= 60"),
    ("[change]\nat_s = 60.0\naileron_effectiveness = 1.5\n", "must be a number <= 1.0"),
    ("[change]\nat_s = 60.0\nflaps = 1\n", "unknown key 'change.flaps'"),
])  # fmt: skip
def test_a_bad_change_is_named_with_what_is_valid(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(".", r"\.")):
        load_scenario(str(path))


def test_the_changed_aircraft_scales_what_the_change_says():
    before = AircraftParams()
    damaged = before.changed(None, 0.5)
    assert [c.da for c in (damaged.cy, damaged.cl, damaged.cn)] == [0.5 * c.da for c in (before.cy, before.cl, before.cn)]
    assert damaged.airspeed_m_s == before.airspeed_m_s and damaged.cl.p == before.cl.p
    slower = before.changed(120.0)
    assert slower.airspeed_m_s == 120.0 and slower.cl == before.cl
    assert slower.dynamic_pressure_pa == pytest.approx(before.dynamic_pressure_pa * 0.64)


@pytest.mark.parametrize("name", SCENARIOS)
def test_in_lockstep_the_aircraft_changes_at_its_tick_and_the_compiled_tick_flies_it_as_python_does(name):
    changed = load_scenario(short_change(name)).with_run_options(controller="classic")
    same = load_scenario(SHORT).with_run_options(controller="classic")
    k = changed.change_tick
    assert k == 5000
    a, b = simulate(changed, "classic"), simulate(same, "classic")
    assert a.clock_ticks == "batches"
    # Tick k's state is the last the old aircraft produced; from k + 1 the new one flies.
    np.testing.assert_array_equal(a.trace.plant_state[: k + 1], b.trace.plant_state[: k + 1])
    assert np.max(np.abs(a.trace.plant_state[k + 2 :, :4] - b.trace.plant_state[k + 2 :, :4])) > 1e-6
    python = simulate(changed, "classic", batch_clock=False)
    assert python.trace.plant_state.tobytes() == a.trace.plant_state.tobytes()
    after = sim_json(a)["change"]
    assert after["at_s"] == 5.0 and len(after["metrics_after"]["tau_r_steps_s"]) == 1  # the roll's end at 5.5 s


@pytest.mark.parametrize("name", SCENARIOS)
def test_each_built_in_change_scenario_flies_whole_in_lockstep(name):
    scenario = load_scenario(name)
    assert scenario.phases.end_s == 120.0 and scenario.change.at_s == 60.0
    result = simulate(scenario.with_run_options(controller="classic"), "classic")
    assert sim_json(result)["change"]["metrics_after"]["p_max_dps"] > 25.0


@pytest.mark.realtime
@pytest.mark.parametrize("name", SCENARIOS)
def test_a_real_run_of_a_change_scenario_equals_its_lockstep_run(tmp_path, name):
    layers = [a for layer in short_change(name) for a in ("--scenario", layer)]
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", *layers, "--out", str(tmp_path), "--no-record"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert ended_well(proc.returncode, tmp_path), proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["metrics"]["p_max_dps"] > 25.0
    assert summary["change"]["at_s"] == 5.0 and summary["change"]["metrics_after"]["p_max_dps"] > 0
    assert "after the aircraft's change at 5 s" in proc.stdout
    assert_matches_lockstep(summary)


@pytest.fixture(scope="module")
def change_study(tmp_path_factory):
    """The study's directory and the raw per-seed results it was written from."""
    out = tmp_path_factory.mktemp("change-study")
    argv = ["study", "--seeds", "1", "--out", str(out), "--no-margins", "--noise", "clean", "medium",
            "--methods", "robust", "adaptive"]  # fmt: skip
    for layer in short_change("aileron_damage"):
        argv += ["--scenario", layer]
    kept, write_study = {}, report.write_study

    def keep_raw(out, plan, raw, cases):
        kept["raw"] = raw
        return write_study(out, plan, raw, cases)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report, "write_study", keep_raw)
        assert study_main(argv) == 0
    return out, kept["raw"]


def test_the_study_of_a_changing_aircraft_reports_each_controller_after_the_change(change_study):
    out, _ = change_study
    text = (out / "study.md").read_text()
    section = text[text.index("The aircraft changes: at 5 s: aileron effectiveness 50%"):]
    for noise in ("clean", "medium"):
        table = section[section.index(f"### {noise}"):]
        assert table.index("classic law") < table.index("MPC, IV DMDc + Kalman |") < table.index("adaptive")
        assert "τ_r, first roll after it [s]" in table
    tracking = section[section.index("### The adaptive model beside the aircraft"):]
    assert "| -2.928 |" in tracking  # the changed aircraft's roll power: half of -5.857
    assert "adaptive, the last one" in tracking and "batch (discovered at the end of training)" in tracking
    assert "![the adaptive model beside the changed aircraft](change.png)" in section
    assert (out / "change.png").is_file()


def test_the_tracking_figure_is_legible_and_draws_both_linearisations(change_study):
    out, raw = change_study
    doc = json.loads((out / "study.json").read_text())
    assert "change.png" in doc["study"]["figures"]
    fig = change.tracking_figure(raw, ["clean", "medium"])
    assert _legibility_faults("change.png", fig) == []
    roll_power = fig.axes[3 * 2]  # the last row, first column
    levels = sorted(round(line.get_ydata()[0], 3) for line in roll_power.get_lines() if line.get_linestyle() == "--")
    assert levels == [-5.857, -2.928]


def test_the_sim_table_sets_no_thesis_figures_beside_an_aircraft_the_thesis_did_not_fly():
    """The thesis's Table 5.6 figures are for its aircraft at one condition: beside a flight
    whose aircraft changes they compare nothing, and the table printed them."""
    from rt_target.reports.tables import sim_table

    data = sim_json(simulate(load_scenario(short_change("aileron_damage")).with_run_options(controller="classic"),
                             "classic"))  # fmt: skip
    assert data["thesis"] is None
    table = sim_table(data)
    assert "thesis" not in table and "n/a" not in table.split("after the aircraft")[0]
    assert "0.590" not in table  # the thesis's classical-law tau_r
    default = sim_table(sim_json(simulate(load_scenario(SHORT).with_run_options(controller="classic"), "classic")))
    assert "thesis" in default and "0.590" in default


def test_an_airspeed_change_says_it_holds_alpha():
    """The changed aircraft keeps the trim's alpha (no longitudinal re-trim): level flight at
    120 m/s would need about 31 deg, outside the one condition Table 4.2 is given at."""
    from plant_node.aircraft import AircraftParams
    from rt_target.core.flight import AircraftChange

    params = AircraftParams()
    assert params.changed(airspeed_m_s=120.0).alpha_rad == params.alpha_rad
    text = AircraftChange(60.0, airspeed_m_s=120.0).describe()
    assert "airspeed 120 m/s" in text and "alpha held" in text and "no longitudinal re-trim" in text, text
    assert "alpha" not in AircraftChange(60.0, aileron_effectiveness=0.5).describe()
