"""`rt-target study` end to end on the 6 s scenario: study.json, the report and its figures."""

import argparse
import json
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.transforms import Bbox
from PIL import Image

from rt_target.cli import UsageError
from rt_target.apps.study import figures, margin_runs, report
from rt_target.apps.study.cli import add_parser

SHORT = Path(__file__).parent / "scenarios" / "short.toml"
SIM_KEYS = {"scenario", "controller", "noise", "metrics", "thesis", "wall_s", "sim_s", "realtime_ratio"}


def study_main(argv):
    parser = argparse.ArgumentParser(prog="rt-target")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def study_inputs():
    """What the study handed to `report.write_study`: the raw per-seed results and the cases."""
    return {}


@pytest.fixture(scope="module")
def study(tmp_path_factory, monkeypatch_module, study_inputs):
    # Margins: one step each way, no bisection (a resolution of the whole step) and a 3 s
    # judged tail, so the test stays short (the search itself is tested in
    # tests/test_margins.py); forked workers inherit this.
    monkeypatch_module.setattr(margin_runs, "GAIN_UP_DB", (20.0,))
    monkeypatch_module.setattr(margin_runs, "GAIN_DOWN_DB", (-40.0,))
    monkeypatch_module.setattr(margin_runs, "GAIN_RESOLUTION_DB", 20.0)
    monkeypatch_module.setattr(margin_runs, "DELAY_STEPS_MS", (400,))
    monkeypatch_module.setattr(margin_runs, "DELAY_RESOLUTION_TICKS", 400)
    monkeypatch_module.setattr(margin_runs, "TAIL_S", 4.0)
    write_study = report.write_study

    def keep_inputs(out, plan, raw, cases):
        study_inputs.update(raw=raw, cases=cases)
        return write_study(out, plan, raw, cases)

    monkeypatch_module.setattr(report, "write_study", keep_inputs)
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


def _points(line) -> np.ndarray:
    """A line's data points and points along its segments, in display coordinates."""
    xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
    if len(xy) > 1 and line.get_linestyle() not in ("None", "none", "", " "):
        steps = np.linspace(0.0, 1.0, 9)[:, None, None]
        xy = (xy[:-1] + steps * (xy[1:] - xy[:-1])).reshape(-1, 2)
    return xy[np.isfinite(xy).all(axis=1)]


def _legibility_faults(name: str, fig) -> list[str]:
    """Legends under 8 pt, and legends over a plotted line's points inside an axes."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    faults = [] if legends else [f"{name}: no legend"]
    for legend in legends:
        texts = legend.get_texts() + ([legend.get_title()] if legend.get_title().get_text() else [])
        faults += [f"{name}: legend text {t.get_text()!r} at {t.get_fontsize()} pt" for t in texts if t.get_fontsize() < 8]
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            inside = Bbox.intersection(box, ax.get_window_extent(renderer))
            if inside is None:
                continue
            for line in ax.get_lines():
                x, y = _points(line).T
                if np.any((x > inside.x0) & (x < inside.x1) & (y > inside.y0) & (y < inside.y1)):
                    faults.append(f"{name}: a legend covers the line {line.get_label()!r} of {ax.get_title()!r}")
    return faults


def test_the_reports_generated_by_line_names_the_options_that_made_it(study):
    out, _ = study
    line = next(l for l in (out / "study.md").read_text().splitlines() if l.startswith("Generated by"))
    command = line.split("`")[1]
    assert command == (f"rt-target study --out {out} --seeds 2 --margin-seeds 1 --noise clean high --methods robust "
                       f"adaptive --scenario {SHORT}")  # fmt: skip


def test_every_figure_is_legible(study, study_inputs):
    out, doc = study
    raw, cases = study_inputs["raw"], study_inputs["cases"]
    noises, methods = doc["study"]["noises"], list(doc["study"]["methods"])
    drawn = {name: fig for name, fig in figures.study_figures(raw, cases, noises, methods) if fig is not None}
    assert list(drawn) == doc["study"]["figures"]
    for name, fig in drawn.items():
        with Image.open(out / name) as png:
            dpi, width_px = png.info["dpi"][0], png.size[0]  # pHYs, and the pixels against the figure's inches
        assert dpi >= 100 and width_px / fig.get_figwidth() >= 99.5, (name, dpi, width_px)
    # The report draws fits and eigenvalues for thesis/default/iv, none of which this study runs: draw its own.
    drawn |= {f"fits_{n}.png (robust, adaptive)": figures.fits(raw, n, ("robust", "adaptive")) for n in noises}
    drawn["eigenvalues.png (robust, adaptive)"] = figures.eigenvalues(raw, noises, ("robust", "adaptive"))
    assert all(fig is not None for fig in drawn.values())
    assert [f for name, fig in drawn.items() for f in _legibility_faults(name, fig)] == []


@pytest.mark.parametrize(
    "argv, message",
    [(["--seeds", "0"], "--seeds 0: must be an integer >= 1"), (["--methods", "tls"], "--methods tls: not a method; valid:")],
)
def test_bad_arguments_are_usage_errors(argv, message):
    with pytest.raises(UsageError, match=message):
        study_main(["study", *argv])


def test_the_adaptive_table_takes_each_seeds_last_model_when_seeds_published_different_counts():
    """One seed publishing a model fewer than the others left the aggregated history ragged,
    and the report failed on it after the whole study had run."""
    from rt_target.apps.study.aggregate import aggregate

    def seed(errors):
        return {"metrics": {"beta_max_deg": 1.0, "cre_deg": {"da": 1.0, "dr": 2.0}}, "mpc": {"model_updates": len(errors)},
                "identification": {"mode_error_pct": {"roll": 1.0},
                                   "adaptive": {"history": [{"tick": i, "mode_error_pct": {"roll": e}} for i, e in enumerate(errors)]}}}  # fmt: skip

    entry = aggregate([seed([5.0, 3.0]), seed([4.0, 2.0, 1.0])])
    rows = report._adaptive({"high/mpc/adaptive": entry}, ["high"])
    row = next(r for r in rows if r.startswith("| high"))
    assert "| 2.00 ± 1.00 [1.00, 3.00] |" in row  # the last models' errors, 3.0 and 1.0
