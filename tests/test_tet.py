"""`rt-target tet`: the figures of a recording equal summary.json's; damaged files get one clear line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from realrun import ended_well

ROOT = Path(__file__).resolve().parents[1]
SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")
_RECORDING = {}

def rt_target(*args, timeout=120, cwd=ROOT):
    """`rt-target ARGS` as a subprocess: (exit code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)  # fmt: skip
    return proc.returncode, proc.stdout, proc.stderr


def short_recording(tmp_path_factory) -> Path:
    """One real 6 s run of the three nodes, recorded, shared by the tests of this session."""
    if "dir" not in _RECORDING:
        out = tmp_path_factory.mktemp("short-run")
        proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(out)],
                              capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
        assert ended_well(proc.returncode, out), proc.stderr
        _RECORDING["dir"] = out
    return _RECORDING["dir"]


@pytest.fixture(scope="session")
def recording(tmp_path_factory) -> Path:
    return short_recording(tmp_path_factory)


@pytest.mark.realtime
def test_tet_figures_equal_summary_json(recording, tmp_path):
    code, out, err = rt_target("tet", recording / "run.mcap", "--out", tmp_path, "--json", "--rrd")
    assert code == 0, err
    report = json.loads(out)
    summary = json.loads((recording / "summary.json").read_text())
    assert set(report["tasks"]) == set(summary["tasks"]) == {"plant", "mpc", "dmdc"}
    for task, expected in summary["tasks"].items():
        got = report["tasks"][task]
        for key in ("tet_us", "latency_us", "input_wait_us", "misses", "skipped", "steps", "miss_steps",
                    "tet_over_period_max", "rate_hz"):  # fmt: skip
            assert got[key] == expected[key], (task, key)
        assert got["tet_over_period_p99"] == pytest.approx(expected["tet_us"]["p99"] / (1e6 / expected["rate_hz"]))
    assert not report["truncated"] and report["notes"] == []
    png = tmp_path / "tet.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    verify = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(tmp_path / "tet.rrd")],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert verify.returncode == 0, verify.stderr


@pytest.mark.realtime
def test_tet_table_names_every_task_and_figure(recording, tmp_path):
    code, out, err = rt_target("tet", recording / "run.mcap", "--out", tmp_path)
    assert code == 0, err
    summary = json.loads((recording / "summary.json").read_text())
    lines = out.splitlines()
    for task, figures in summary["tasks"].items():
        tet_line = next(line for line in lines if line.split()[:1] == [task])
        assert "TET" in tet_line and f"{figures['tet_us']['max']:.1f}" in tet_line
        assert tet_line.split()[4] == str(figures["misses"])
        latency_line = lines[lines.index(tet_line) + 1]
        assert latency_line.split()[0] == "latency" and f"{figures['latency_us']['max']:.1f}" in latency_line
    assert (tmp_path / "tet.png").exists() and not (tmp_path / "tet.rrd").exists()


def test_skipped_steps_are_rebuilt_as_misses():
    """The MPC's overrun policy "skip" leaves no message for a skipped step: the rebuilt
    `ran` mask must count it, as timing_stats does on the node's own arrays."""
    from rt_target.runtime.loop import timing_stats
    from rt_target.recording.messages import task_timing
    from rt_target.recording.reader import RecordedMessage
    from rt_target.recording.schemas import timing_messages

    period = 10_000_000
    n = 50
    release = 5_000_000 + np.arange(n, dtype=np.int64) * period
    rng = np.random.default_rng(3)
    wake = release + rng.integers(10_000, 90_000, n)
    start = wake + 5_000
    end = start + rng.integers(20_000, 900_000, n)
    end[7] = release[7] + period + 1  # late: a miss
    ran = np.ones(n, dtype=bool)
    ran[[12, 13, 30]] = False  # skipped
    rows = {"step": np.arange(n), "ran": ran, "release_ns": release, "wake_ns": wake, "start_ns": start, "end_ns": end}
    messages = [RecordedMessage("/mpc/timing", 0, 0, i, json.loads(data))
                for i, data in timing_messages("mpc", rows, period, 10)]  # fmt: skip
    rebuilt = task_timing("mpc", messages)
    assert rebuilt.period_ns == period and rebuilt.ticks_per_step == 10
    expected = timing_stats(release, wake, start, end, ran, period)
    assert rebuilt.stats() == expected
    assert expected["misses"] == 4 and expected["skipped"] == 3


def _no_traceback(err: str) -> None:
    assert "Traceback" not in err, err


@pytest.mark.realtime
def test_tet_on_a_truncated_file_says_so_and_analyses_what_survived(recording, tmp_path):
    data = (recording / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    code, out, err = rt_target("tet", cut, "--out", tmp_path, "--json")
    _no_traceback(err)
    assert code == 0, err
    assert len(err.strip().splitlines()) == 1 and "truncated" in err and err.startswith("rt-target tet: warning:")
    report = json.loads(out)
    summary = json.loads((recording / "summary.json").read_text())
    assert report["truncated"]
    plant = report["tasks"]["plant"]
    assert 1000 < plant["steps"] < summary["tasks"]["plant"]["steps"]
    assert plant["tet_us"]["max"] <= summary["tasks"]["plant"]["tet_us"]["max"]


def test_tet_on_a_file_that_is_not_mcap_exits_2_with_one_line(tmp_path):
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("this is not a recording\n" * 20)
    code, out, err = rt_target("tet", bogus)
    _no_traceback(err)
    assert code == 2 and out == ""
    assert err.strip().splitlines() == [f"rt-target tet: error: {bogus}: not an MCAP file "
                                        "(it does not start with the MCAP magic bytes)"]  # fmt: skip


@pytest.mark.realtime
def test_tet_on_a_damaged_file_exits_2_with_the_reason(recording, tmp_path):
    from mcap.reader import make_reader

    path = recording / "run.mcap"
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    chunk = chunks[len(chunks) // 2]  # spoil the compressed records in the middle of one chunk
    data = bytearray(path.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 256] = bytes(b ^ 0xFF for b in data[middle : middle + 256])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    code, out, err = rt_target("tet", damaged)
    _no_traceback(err)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rt-target tet: error: {damaged}: ")
    assert "damaged" in lines[0] or "not a readable MCAP" in lines[0]


def test_tet_on_a_missing_file_exits_2(tmp_path):
    code, _, err = rt_target("tet", tmp_path / "nothing.mcap")
    _no_traceback(err)
    assert code == 2 and err.strip() == f"rt-target tet: error: {tmp_path / 'nothing.mcap'}: no such file"


def test_the_pictures_time_axis_marks_each_miss_when_it_happened_ours_or_the_machines(tmp_path):
    """tet.png's last row: every missed or skipped step at its release's time, on its task's
    row, in the colour of whose it was (the summary.json of a --beside run beside)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from test_profile import write_recording, write_summary

    from rt_target.recording import tet
    from rt_target.recording.attribution import miss_attribution

    write_recording(tmp_path)
    write_summary(tmp_path, plant_ours=[30])
    loaded, timing, report = tet.analyse(tmp_path / "run.mcap")
    attribution, _ = miss_attribution(loaded, timing, "tet")
    fig, ax = plt.subplots()
    tet._miss_times(ax, report, timing, attribution)
    marked = {c.get_label(): c.get_offsets().tolist() for c in ax.collections}
    plt.close(fig)
    assert marked == {"the machine's (cyclictest stalled)": [[0.012, 0.0]], "ours": [[0.03, 0.0]],
                      "deadline miss (whose: not known)": [[0.02, 1.0]]}  # the MPC's skipped step 2: no verdict for it
    assert tet.save_png(report, timing, tmp_path / "tet.png", attribution).stat().st_size > 0
