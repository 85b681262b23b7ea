"""The whole thesis pipeline in lockstep: DMDc discovers the model at 25 s, the MPC flies from 50 s."""

import json

import numpy as np
import pytest

from plant_node.metrics import control_metrics


@pytest.fixture(scope="module")
def clean_mpc_run(mpc_run):
    return mpc_run


def test_identification_beats_table_5_1_with_one_point_of_slack(clean_mpc_run):
    errors = clean_mpc_run.identification["mode_error_pct"]
    assert errors["dutch_roll"] <= 2.08 + 1.0
    assert errors["roll"] <= 0.82 + 1.0


def test_mpc_on_the_discovered_model_meets_table_5_6(clean_mpc_run):
    m = control_metrics(clean_mpc_run.trace)
    assert m["tau_r_s"] is not None and m["tau_r_s"] <= 1.0
    assert m["p_max_dps"] >= 30.0
    assert m["beta_max_deg"] <= 2.0
    assert clean_mpc_run.commands and not any(c.fallback for c in clean_mpc_run.commands)
    assert [u.effective_tick for u in clean_mpc_run.model_updates] == [25_100]


def test_the_full_run_is_well_under_20_s_of_wall_time(clean_mpc_run):
    assert clean_mpc_run.wall_s < 20.0


def test_sim_mpc_json_has_the_identification_object(clean_mpc_run):
    from rt_target.core.json_files import finite
    from rt_target.reports.tables import sim_json

    data = json.loads(json.dumps(finite(sim_json(clean_mpc_run))))  # what `rt-target sim --json` prints
    ident = data["identification"]
    assert np.array(ident["A_d"]).shape == (4, 4) and np.array(ident["B_d"]).shape == (4, 2)
    assert len(ident["eigenvalues_continuous"]) == 4
    assert set(ident["mode_error_pct"]) == {"dutch_roll", "roll", "spiral"}
    assert "validation" in ident["fit"] and "training" in ident["fit"]
    for key in ("tau_r_s", "p_max_dps", "beta_max_deg"):
        assert key in data["metrics"]
