"""`rt-target bench`: the quick suite reports every figure, each positive, and the Markdown
has every section. How fast anything is is never asserted (the machine is a noisy VM)."""

import json
import math
import subprocess
import sys

import pytest

from rt_target.apps.bench import report
from rt_target.apps.bench.dmdc import SNAPSHOTS, STATES
from rt_target.apps.bench.mpc import grid_cells
from rt_target.apps.bench.timing import loglog_fit, series_fits, spread


def bench(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "rt_target.cli", "bench", *args], capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "BENCHMARKS.md"
    proc = bench("--quick", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out.read_text()


def expected_figures() -> list[str]:
    names = []
    for P, M in grid_cells():
        key = f"P={P},M={M}"
        for what in ("step_us", "solve_us", "closed_form_us", "build_us"):
            names += [f"mpc.{what}.median[{key}]", f"mpc.{what}.p99[{key}]"]
        names += [f"mpc.ratio_solve_to_closed_form[{key}]", f"mpc.ratio_step_to_closed_form[{key}]",
                  f"mpc.memory_bytes[{key}]"]  # fmt: skip
    for what in ("step_us", "solve_us", "closed_form_us", "build_us"):
        names += [f"mpc.exponent.{what}.joint_P", f"mpc.exponent.{what}.joint_M"]
        names += [f"mpc.exponent.{what}.vs_P[{M}]" for M in (2, 5, 10, 20)]
        names += [f"mpc.exponent.{what}.vs_M[{P}]" for P in (10, 20, 40, 80, 160)]
    for n in STATES:
        names += [f"dmdc.fit_us.median[n={n},m={m}]" for m in SNAPSHOTS]
        names.append(f"dmdc.exponent.vs_snapshots[{n}]")
    names += [f"dmdc.exponent.vs_states[{m}]" for m in SNAPSHOTS]
    names += ["dmdc.task.discovery_us.median", "dmdc.task.discovery_us.p99", "dmdc.task.ordinary_step_us.median",
              "plant.step_us.median", "plant.step_us.p99", "plant.lockstep.realtime_multiple",
              "plant.cold_step_us.median", "plant.cold_step_us.p99", "plant.cold_over_paced",
              "plant.python.step_us.median", "plant.python.cold_step_us.median", "plant.python_over_compiled.step",
              "plant.python_over_compiled.cold"]  # fmt: skip
    for size in ("sample", "frame"):
        names += [f"transport.{size}.one_way_us.p50", f"transport.{size}.one_way_us.p99", f"transport.{size}.bytes"]
    for part in ("total", "sample_sent_to_mpc_release", "mpc_release_latency", "mpc_input_wait",
                 "mpc_work_to_command_in_slot", "mpc_tet"):  # fmt: skip
        names += [f"realtime.end_to_end_us.{part}.p50", f"realtime.end_to_end_us.{part}.p99"]
    for task in ("plant", "mpc", "dmdc", "mpc_control_phase"):
        names += [f"realtime.tet_fraction.{task}.{stat}" for stat in ("p50", "p99", "max")]
    names.append("realtime.tet_fraction.dmdc_discovery_step")
    return names


@pytest.mark.realtime
def test_quick_suite_reports_every_figure_and_each_is_positive(quick):
    results, _ = quick
    figures = report.figures(results)
    missing = [name for name in expected_figures() if name not in figures]
    assert not missing, missing
    signed = "sample_sent_to_mpc_release"  # the MPC is released with its tick, before the sample is out
    for name, value in figures.items():
        assert value is not None and math.isfinite(value), name
        if ".exponent." not in name and signed not in name:  # an exponent may be ~0 or below; the rest > 0
            assert value > 0, (name, value)
    assert figures[f"realtime.end_to_end_us.{signed}.p50"] < 0
    # Spread across repeats is there: the quick suite repeats every timing.
    cell = next(c for c in results["mpc"]["cells"] if (c["P"], c["M"]) == (40, 10))
    assert cell["step_us"]["median"]["repeats"] >= 2
    assert cell["step_us"]["median"]["min"] <= cell["step_us"]["median"]["median"] <= cell["step_us"]["median"]["max"]
    assert results["transport"]["sizes"]["sample"]["bytes"] < 200 < 4000 < results["transport"]["sizes"]["frame"]["bytes"]
    assert results["realtime"]["summary"]["commands_per_run"][0] > 0


@pytest.mark.realtime
def test_quick_markdown_has_every_section_and_describes_the_machine(quick):
    results, markdown = quick
    for section in report.SECTIONS:
        assert section in markdown, section
    for fact in (results["machine"]["kernel"], results["machine"]["python"], results["machine"]["packages"]["clarabel"]):
        assert fact in markdown
    assert "n/a" not in markdown.split("## Notes")[0]
    assert report.table(results).count("\n") > 5


def test_log_log_fit_recovers_an_exponent_and_spread_is_over_repeats():
    x = [10, 20, 40, 80, 160]
    fit = loglog_fit(x, [3.0 * v**1.5 for v in x])
    assert fit["exponent"] == pytest.approx(1.5) and fit["range"] == [10, 160]
    fits = series_fits(x, [5.0 + v for v in x])
    assert fits["upper"]["range"] == [40, 160] and fits["upper"]["exponent"] > fits["full"]["exponent"]
    assert spread([3.0, 1.0, 2.0]) == {"median": 2.0, "min": 1.0, "max": 3.0, "repeats": 3}


def test_a_bad_out_path_is_one_line_and_status_2(tmp_path):
    from inprocess import cli

    proc = cli("bench", "--quick", "--out", str(tmp_path / "no" / "such" / "dir" / "B.md"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--out" in proc.stderr and "does not exist" in proc.stderr
