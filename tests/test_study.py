"""`rt-target study` end to end on the 6 s scenario: study.json, the report and its figures."""

import argparse
import json
import re
from pathlib import Path

import pytest

from rt_target.cli import UsageError
from rt_target.apps.study import margin_runs
from rt_target.apps.study.cli import add_parser

SHORT = Path(__file__).parent / "scenarios" / "short.toml"
SIM_KEYS = {"scenario", "controller", "noise", "metrics", "thesis", "wall_s", "sim_s", "realtime_ratio"}


def study_main(argv):
    parser = argparse.ArgumentParser(prog="rt-target")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def study(tmp_path_factory, monkeypatch_module):
    # Margins: one step each way, no bisection (a resolution of the whole step) and a 3 s
    # judged tail, so the test stays short (the search itself is tested in
    # tests/test_margins.py); forked workers inherit this.
    monkeypatch_module.setattr(margin_runs, "GAIN_UP_DB", (20.0,))
    monkeypatch_module.setattr(margin_runs, "GAIN_DOWN_DB", (-40.0,))
    monkeypatch_module.setattr(margin_runs, "GAIN_RESOLUTION_DB", 20.0)
    monkeypatch_module.setattr(margin_runs, "DELAY_STEPS_MS", (400,))
    monkeypatch_module.setattr(margin_runs, "DELAY_RESOLUTION_TICKS", 400)
    monkeypatch_module.setattr(margin_runs, "TAIL_S", 4.0)
    out = tmp_path_factory.mktemp("study")
    code = study_main(["study", "--scenario", str(SHORT), "--seeds", "2", "--out", str(out), "--margin-seeds", "1",
                       "--noise", "clean", "high", "--methods", "robust", "adaptive"])  # fmt: skip
    assert code == 0
    return out, json.loads((out / "study.json").read_text())


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_one_entry_per_noise_controller_and_method(study):
    _, doc = study
    expected = {f"{n}/classic" for n in ("clean", "high")}
    expected |= {f"{n}/mpc/{m}" for n in ("clean", "high") for m in ("robust", "adaptive")}
    assert set(doc["cases"]) == expected


def test_entries_have_the_keys_of_sim_json_aggregated_over_seeds(study):
    _, doc = study
    entry = doc["cases"]["high/mpc/robust"]
    assert SIM_KEYS <= set(entry) and "identification" in entry and "mpc" in entry
    beta = entry["metrics"]["beta_max_deg"]
    assert set(beta) >= {"mean", "std", "min", "max", "per_seed"} and len(beta["per_seed"]) == 2
    assert beta["min"] <= beta["mean"] <= beta["max"]
    assert entry["metrics"]["meets"]["beta"]["of"] == 2
    assert entry["seeds"] == [1, 2] and doc["cases"]["clean/mpc/robust"]["seeds"] == [1]
    assert set(entry["identification"]["mode_error_pct"]) == {"dutch_roll", "roll", "spiral"}
    assert len(entry["identification"]["A_d"]["mean"]) == 4  # a matrix: element-wise statistics


def test_margins_are_in_the_entries_that_had_them(study):
    _, doc = study
    clean = doc["cases"]["clean/classic"]["margins"]
    assert set(clean["surfaces"]) == {"da", "dr"} and clean["seeds"] == [1]
    assert "margins" in doc["cases"]["high/mpc/robust"] and "margins" not in doc["cases"]["high/mpc/adaptive"]
    assert doc["study"]["classic_linear_margins"]["dr"]["gm_upper_db"] > 0


def test_the_report_shows_the_thesis_beside_ours_and_its_figures_exist(study):
    out, doc = study
    text = (out / "study.md").read_text()
    for table in ("Table 5.1", "Table 5.5", "Table 5.8", "Table 5.12", "Table 5.9", "Table 5.13"):
        assert table in text
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(images) >= 8
    for name in images:
        assert (out / name).stat().st_size > 1000
    assert set(doc["study"]["figures"]) == set(images)


@pytest.mark.parametrize(
    "argv, message",
    [(["--seeds", "0"], "--seeds 0: must be an integer >= 1"), (["--methods", "tls"], "--methods tls: not a method; valid:")],
)
def test_bad_arguments_are_usage_errors(argv, message):
    with pytest.raises(UsageError, match=message):
        study_main(["study", *argv])
