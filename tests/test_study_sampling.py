"""`rt-target study --sampling` (Appendix A): the DMDc at several intervals on the 6 s scenario."""

import json

import numpy as np
import pytest
from PIL import Image

from plant_node.linearize import true_discrete_model
from rt_target.apps.study import figures, report
from rt_target.apps.study.sampling import interval_problem
from rt_target.cli import UsageError
from test_study import SHORT, _legibility_faults, study_main

METHODS = ("thesis", "default", "iv")
CRITERIA_FIGURES = ("tau_r_s", "p_max_dps", "beta_max_deg")


@pytest.fixture(scope="module")
def sampling_study(tmp_path_factory):
    """One seed, clean and high noise, intervals 0.02, 0.1 and 0.5 s (0.5 s leaves the 3 s
    training 5 snapshot pairs: every DMDc refuses), the MPC flown on each model."""
    kept = {}
    write_study = report.write_study

    def keep_inputs(out, plan, raw, cases):
        kept.update(raw=raw, cases=cases)
        return write_study(out, plan, raw, cases)

    out = tmp_path_factory.mktemp("sampling")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report, "write_study", keep_inputs)
        code = study_main(["study", "--scenario", str(SHORT), "--seeds", "1", "--noise", "clean", "high", "--no-margins",
                           "--methods", *METHODS, "--sampling-intervals", "0.5", "0.02", "0.1", "--sampling-flights",
                           "1", "--workers", "1", "--out", str(out)])  # fmt: skip
    assert code == 0
    return out, json.loads((out / "study.json").read_text()), kept


def _mean(node):
    return node.get("mean") if isinstance(node, dict) else node


def test_the_errors_are_finite_where_a_model_was_published_and_a_refusal_is_reported(sampling_study):
    _, doc, _ = sampling_study
    section = doc["sampling"]
    assert section["intervals_s"] == [0.02, 0.1, 0.5] and section["methods"] == list(METHODS)
    published = 0
    for noise in ("clean", "high"):
        for m in METHODS:
            for key, node in section["identification"][noise][m].items():
                if node["refused"]["count"]:
                    assert "no model published" in str(node["error"]), (noise, m, key)
                    continue
                published += 1
                values = [_mean(node["mee_per_s"])] + [_mean(v) for v in node["mode_error_vs_plant_jacobian_pct"].values()]
                assert len(values) == 4 and all(np.isfinite(values)), (noise, m, key)
    clean_default = section["identification"]["clean"]["default"]
    assert not clean_default["0.02"]["refused"]["count"] and not clean_default["0.1"]["refused"]["count"]
    assert "too few snapshots" in clean_default["0.5"]["error"]
    flight = section["flights"]["clean"]["default"]["0.5"]
    assert flight["flown"]["count"] == 0 and flight["meets"]["beta"]["count"] == 0
    assert published >= 6


@pytest.mark.parametrize("noise", ["clean", "high"])
def test_at_the_scenarios_own_interval_it_is_the_studys_identification_and_flight(sampling_study, noise):
    """The same method on the same data: the sampling section at 0.1 s must be the study's
    own case, mode for mode and criterion for criterion."""
    _, doc, _ = sampling_study
    compared = 0
    for m in METHODS:
        case = doc["cases"][f"{noise}/mpc/{m}"]
        ours = doc["sampling"]["identification"][noise][m]["0.1"]
        if "mode_error_pct" not in (case.get("identification") or {}):
            assert ours["refused"]["count"] == 1
            continue
        compared += 1
        for key in ("mode_error_pct", "mode_error_vs_plant_jacobian_pct"):
            for mode, value in case["identification"][key].items():
                assert ours[key][mode]["mean"] == pytest.approx(value["mean"], rel=1e-12, abs=1e-12), (m, key, mode)
        flight = doc["sampling"]["flights"][noise][m]["0.1"]
        if flight["control_ok"]["count"]:
            for key in CRITERIA_FIGURES:  # tau_r is None where p never covered 63 % of a step
                theirs = _mean(case["metrics"][key])
                assert _mean(flight[key]) == (None if theirs is None else pytest.approx(theirs, rel=1e-12)), (m, key)
    assert compared >= 1


def test_the_report_has_the_section_and_the_figures_are_legible(sampling_study):
    out, doc, kept = sampling_study
    text = (out / "study.md").read_text()
    assert "## 7. The DMDc's sampling interval (Appendix A, Figure A.1)" in text and "## 8. Run time" in text
    assert "![eigenvalue error against the DMDc sampling interval](sampling.png)" in text
    assert {"sampling.png", "sampling_control.png"} <= set(doc["study"]["figures"])
    drawn = {"sampling.png": figures.sampling_errors(kept["raw"]), "sampling_control.png": figures.sampling_control(kept["raw"])}
    for name, fig in drawn.items():
        with Image.open(out / name) as png:
            assert png.info["dpi"][0] >= 100 and png.size[0] / fig.get_figwidth() >= 99.5, name
        axes_text = " ".join(ax.get_title() for ax in fig.axes)
        assert name != "sampling.png" or all(mode in axes_text for mode in ("Dutch roll", "roll", "spiral"))
    assert [f for name, fig in drawn.items() for f in _legibility_faults(name, fig)] == []


def test_a_model_converted_to_the_mpcs_sample_time_is_the_exact_zoh_model():
    """What the MPC is given for an interval other than its own: exact for a ZOH model."""
    for dt in (0.02, 0.5):
        converted = true_discrete_model(dt).to_continuous().discretize(0.1)
        np.testing.assert_allclose(converted.A, true_discrete_model(0.1).A, atol=1e-12)
        np.testing.assert_allclose(converted.B, true_discrete_model(0.1).B, atol=1e-12)


def test_an_interval_must_be_a_rate_the_graph_can_run(default_scenario):
    assert [interval_problem(default_scenario, s) for s in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 0.25)] == [None] * 7
    assert "whole number of the clock's 1 ms ticks" in interval_problem(default_scenario, 0.0125)
    assert "must divide 1000 ticks" in interval_problem(default_scenario, 0.3)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--sampling-intervals", "0.3"], r"--sampling-intervals 0.3: 300 ticks: a task's rate_hz is a whole divisor"),
        (["--sampling-intervals", "0"], r"--sampling-intervals 0: not a whole number of the clock's 1 ms ticks"),
        (["--sampling-flights", "-1"], r"--sampling-flights -1: must be an integer >= 0"),
        (["--sampling", "--methods", "robust"], r"--sampling: compares the DMDc methods thesis, default, iv"),
    ],
)
def test_bad_sampling_options_are_usage_errors(argv, message):
    with pytest.raises(UsageError, match=message):
        study_main(["study", *argv])


def test_without_the_option_the_plan_has_no_sampling_section():
    import argparse

    from rt_target.apps.study.cli import add_parser, plan_from_args

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    assert plan_from_args(parser.parse_args(["study"])).sampling is None
    plan = plan_from_args(parser.parse_args(["study", "--sampling-flights", "0", "--seeds", "2"]))
    assert plan.sampling.flight_seeds == 0 and plan.sampling.intervals_s == (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
    assert all(u[3] is None or u[3][2] is False for u in plan.units() if u[0] == "seed")
