"""The live Rerun view: a real `rt-target run --live serve`, and the layout's batching."""

import ipaddress
import json
import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import psutil
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")
RERUN = str(Path(sys.executable).with_name("rerun"))


def _rerun_servers(root_pid: int) -> list[psutil.Process]:
    try:
        family = psutil.Process(root_pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for p in family:
        try:
            if "--serve-web" in p.cmdline():
                out.append(p)
        except psutil.Error:
            pass
    return out


def _listening(process: psutil.Process) -> list:
    sockets = []
    for p in [process, *process.children(recursive=True)]:
        sockets += [c for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    return sockets


@pytest.mark.realtime
def test_live_serve_run_prints_the_url_listens_on_loopback_only_and_ends_its_server(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(tmp_path), "--live", "serve"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    servers, sockets, page = [], [], None
    deadline = time.monotonic() + 60
    try:
        while proc.poll() is None and time.monotonic() < deadline and len(sockets) < 2:
            servers = _rerun_servers(proc.pid)
            for server in servers:
                try:
                    sockets = _listening(server)
                except psutil.Error:
                    sockets = []
            time.sleep(0.1)
        assert servers and sockets, "no rerun server listening while the run ran"
        web_ports = {c.laddr.port for c in sockets}
        for port in web_ports:  # both the gRPC proxy and the web viewer answer, on 127.0.0.1
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read(200) or page
            except Exception:
                pass
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    for c in sockets:
        assert ipaddress.ip_address(c.laddr.ip).is_loopback, c
    assert len(sockets) >= 2  # gRPC and the web viewer's HTTP
    assert page and b"<" in page  # the web viewer's page
    url = re.search(r"rt-target run: live view: (http://127\.0\.0\.1:(\d+)/"
                    r"\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A(\d+)%2Fproxy)", err)
    assert url, err
    assert {int(url.group(2)), int(url.group(3))} == {c.laddr.port for c in sockets}
    time.sleep(0.2)
    for server in servers:
        assert not server.is_running() or server.status() == psutil.STATUS_ZOMBIE, "the rerun server outlived the run"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["recording"]["messages"]["/plant/tick"] == 6000
    log = (tmp_path / "recorder.log").read_text()
    assert "[live]" in log and "Traceback" not in log


def test_layout_decimates_the_plant_keeps_tet_peaks_and_marks_misses(tmp_path):
    import rerun as rr

    from plant_node.task import PlantTask
    from rt_target.recording.live import RerunLayout, view_decimation

    rec = rr.RecordingStream("rt_target_test", recording_id="layout")
    rrd = tmp_path / "layout.rrd"
    rec.save(str(rrd))
    periods = {"plant": 1_000_000, "mpc": 10_000_000, "dmdc": 100_000_000}
    layout = RerunLayout(rec, 0.001, periods, "plant", PlantTask)
    n = 250
    ticks = np.arange(n)
    phase = np.where(ticks < 120, 0, 1).astype(np.int8)
    state = np.zeros((n, 16))
    state[:, 1] = np.deg2rad(ticks * 0.1)  # p, deg/s = tick / 10
    release = 7_000_000 + ticks * 1_000_000
    start = release + 1_000
    end = start + 40_000
    end[37] = start[37] + 900_000  # a 900 us spike inside the window of ticks 30..39
    end[201] = release[201] + 1_500_000  # a miss
    for a, b in ((0, 95), (95, 250)):  # two record batches, the first ending mid-window
        layout.clock_rows({"step": ticks[a:b], "phase": phase[a:b], "state": state[a:b],
                           "measurement": np.zeros((b - a, 6)), "command": np.zeros((b - a, 2)),
                           "reference": np.zeros((b - a, 2))})  # fmt: skip
        layout.timing("plant", ticks[a:b], release[a:b], start[a:b], end[a:b])
    p_times = np.concatenate([t for t, _ in layout._buffers["outputs/p"]])
    p_values = np.concatenate([v for _, v in layout._buffers["outputs/p"]])
    assert np.allclose(p_times, np.arange(0, n, view_decimation(0.001)) * 0.001)
    assert np.allclose(p_values[:, 0], np.arange(0, n, view_decimation(0.001)) * 0.1)
    layout.finish()  # sends everything, with the last partial TET window
    assert layout._buffers == {}
    rec.flush()
    rec.disconnect()

    layout2 = RerunLayout(rr.RecordingStream("rt_target_test", recording_id="layout2"), 0.001, periods, "plant", PlantTask)
    layout2.timing("plant", ticks, release, start, end)
    fraction = np.concatenate([v for _, v in layout2._buffers["timing/plant/fraction"]])
    assert fraction.shape == (n // view_decimation(0.001), 3)  # 25 complete windows: TET, response, the period
    layout2.timing("plant", ticks[:5] + n, release[:5], start[:5], end[:5])
    assert sum(v.shape[0] for _, v in layout2._buffers["timing/plant/fraction"]) == 25  # a partial one waits
    # the peak of each window, as log10 of the fraction of the 1 ms period
    tet, response, period = fraction.T
    assert tet[3] == pytest.approx(np.log10(0.9)) and tet[0] == pytest.approx(np.log10(0.04))
    assert response[20] == pytest.approx(np.log10(1.5))  # tick 201's, in 200..209
    assert np.all(period == 0.0)
    misses = layout2._buffers["timing/plant/misses"]
    assert np.allclose(np.concatenate([t for t, _ in misses]), [0.201])
    assert np.concatenate([v for _, v in misses])[0, 0] == pytest.approx(np.log10(1.5))  # where it ended: above 0
    ms = 1_000_000
    layout2.timing("mpc", np.arange(4), [0, 10 * ms, 20 * ms, 30 * ms], [ms, 11 * ms, 21 * ms, 31 * ms],
                   [3 * ms, 13 * ms, 23 * ms, 33 * ms], [True, False, True, True])  # fmt: skip
    misses = layout2._buffers["timing/mpc/misses"]
    assert np.allclose(np.concatenate([t for t, _ in misses]), [0.01])  # the skipped step, on the period line
    assert np.concatenate([v for _, v in misses])[0, 0] == 0.0
    fraction = np.concatenate([v for _, v in layout2._buffers["timing/mpc/fraction"]])
    assert fraction.shape == (3, 3)  # the steps that ran
    assert np.allclose(fraction[:, 0], np.log10(0.2)) and np.allclose(fraction[:, 1], np.log10(0.3))
    verify = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_auto_mode_serves_without_a_display(monkeypatch):
    from rt_target.recording import live

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not live.has_display()
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert live.has_display()
    with pytest.raises(ValueError, match="must be one of auto, spawn, serve"):
        live.start_viewer("browser")


def test_the_view_shows_bank_angle_and_yaw_rate_and_each_tasks_response_time():
    from plant_node.tick_messages import LIVE_SERIES, live_values

    assert {"outputs/phi", "outputs/r"} <= set(LIVE_SERIES)
    n = 3
    rows = {"state": np.tile(np.r_[0.01, 0.1, 0.2, 0.3, np.zeros(12)], (n, 1)), "measurement": np.zeros((n, 6)),
            "command": np.zeros((n, 2)), "reference": np.zeros((n, 2))}  # fmt: skip
    values = live_values(rows)
    assert np.allclose(values["outputs/phi"][:, 0], np.degrees(0.3)) and np.allclose(values["outputs/r"][:, 0], np.degrees(0.2))


def test_events_read_as_text_with_short_figures_not_python_dicts():
    from rt_target.recording.event_text import readable as _readable

    assert _readable(0.30000000000000004) == "0.3"
    assert _readable({"eig": [0.12345678901, -1.5], "ok": True}) == '{"eig": [0.1235, -1.5], "ok": true}'


def test_each_published_model_shows_its_eigenvalues_beside_the_true_ones(tmp_path):
    import rerun as rr

    from plant_node.linearize import true_discrete_model
    from plant_node.task import PlantTask
    from rt_target.recording.live import RerunLayout, continuous_eigenvalues

    rec = rr.RecordingStream("rt_target_test", recording_id="models")
    rec.save(str(tmp_path / "models.rrd"))
    layout = RerunLayout(rec, 0.001, {"plant": 1_000_000}, "plant", PlantTask)
    model = true_discrete_model(0.1)
    layout.model(3000, model.A, 0.1)
    t, points = layout._models[0]
    truth = continuous_eigenvalues(PlantTask.linearization().A)
    key = lambda a: sorted(map(tuple, np.round(a, 9)))  # noqa: E731
    assert t == pytest.approx(3.0) and key(points) == key(truth)  # the true model, mapped back: the true eigenvalues
    layout.flush(force=True)
    assert layout._models == []
    rec.flush()
    RerunLayout.blueprint(["plant"], PlantTask)  # the views build, framed or not
    RerunLayout.blueprint(["plant"], PlantTask, 70.0)


def _rows(rrd: Path) -> tuple[dict, dict]:
    """A Rerun file's (entity -> [(sim_time s, {component: value})] by time, entity ->
    {component: static value})."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows, static = {}, {}
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        columns = {n: batch.column(n).to_pylist() for n in names}
        entity = chunk.entity_path.lstrip("/")
        if chunk.is_static:
            static.setdefault(entity, {}).update({n: v[-1] for n, v in columns.items() if v[-1] is not None})
            continue
        # whole nanoseconds (the per-core timeline's edges are finer than a timedelta's microsecond)
        for i, t in enumerate(batch.column("sim_time").cast(pa.int64()).to_pylist()):
            rows.setdefault(entity, []).append((t / 1e9, {n: columns[n][i] for n in names
                                                                    if columns[n][i] is not None}))  # fmt: skip
    return {entity: sorted(r, key=lambda r: r[0]) for entity, r in rows.items()}, static


def _scalars(rows) -> tuple[np.ndarray, np.ndarray]:
    """(times, values): one column per series of the entity."""
    return np.array([t for t, _ in rows]), np.array([r["Scalars:scalars"] for _, r in rows])


def _tensor(value) -> np.ndarray:
    return np.array(value[0]["buffer"])


def _flight(layout, batches_of: dict) -> None:
    """Each task's timing in its batches, a send after each round of batches, then the end."""
    for round_ in zip(*batches_of.values()):
        for task, batch in zip(batches_of, round_):
            layout.timing(task, *batch)
        layout.flush(force=True)
    layout.finish()


def _timing_of(n, period_ns, tet_ns, response_ns, ran=None):
    steps = np.arange(n)
    release = 5_000_000 + steps * period_ns
    end = release + np.asarray(response_ns)
    return steps, release, end - np.asarray(tet_ns), end, np.ones(n, bool) if ran is None else ran


def _split(columns, at):
    return [tuple(c[:at] for c in columns), tuple(c[at:] for c in columns)]


PERIODS = {"plant": 1_000_000, "mpc": 10_000_000, "dmdc": 100_000_000}


def test_timing_reaches_rerun_as_fractions_of_the_period_on_a_log_axis_with_histograms(tmp_path):
    """What a Rerun file holds after the layout has sent a flight's timing: log10 of TET and
    response over the period, the period at 0, misses above it, and histograms that count
    every step that ran."""
    import rerun as rr

    from plant_node.task import PlantTask
    from rt_target.recording.live import HIST_CENTRES, HIST_EDGES, HIST_PER_DECADE, RerunLayout

    n_plant, n_mpc = 300, 20
    plant_tet = np.full(n_plant, 40_000)
    plant_tet[37] = 900_000
    plant_response = plant_tet + 2_000
    plant_response[201] = 1_500_000  # a miss
    mpc_tet = (np.arange(n_mpc) + 1) * 100_000  # 0.01 .. 0.2 of the period
    mpc_response = mpc_tet + 1_000_000
    mpc_response[[12, 13, 17]] = 12_000_000  # misses: an episode of two steps, and one
    ran = np.ones(n_mpc, bool)
    ran[5] = False  # skipped
    plant = _timing_of(n_plant, PERIODS["plant"], plant_tet, plant_response)
    mpc = _timing_of(n_mpc, PERIODS["mpc"], mpc_tet, mpc_response, ran)
    rrd = tmp_path / "timing.rrd"
    rec = rr.RecordingStream("rt_target_test", recording_id="timing")
    rec.save(str(rrd))
    layout = RerunLayout(rec, 0.001, {"plant": PERIODS["plant"], "mpc": PERIODS["mpc"]}, "plant", PlantTask)
    _flight(layout, {"plant": _split(plant, 95), "mpc": _split(mpc, 13)})
    rec.flush()
    rec.disconnect()
    rows, static = _rows(rrd)

    t, fraction = _scalars(rows["timing/mpc/fraction"])
    assert np.allclose(t, np.flatnonzero(ran) * 0.01)
    assert np.allclose(fraction[:, 0], np.log10(mpc_tet[ran] / 10e6))  # every step's TET / period, log10
    assert np.allclose(fraction[:, 1], np.log10(mpc_response[ran] / 10e6))
    assert np.all(fraction[:, 2] == 0.0)  # the period, a line through the flight
    assert static["timing/mpc/fraction"]["SeriesLines:names"][2] == "period"
    t, y = _scalars(rows["timing/mpc/misses"])
    assert np.allclose(t, [0.05, 0.12, 0.13, 0.17])
    assert y[0, 0] == 0.0 and np.allclose(y[1:], np.log10(1.2))  # the skipped step on the period line, the others above
    assert not any(e.startswith("timing/mpc/misses_") for e in rows)  # nobody said whose

    t, fraction = _scalars(rows["timing/plant/fraction"])
    tet, response = fraction[:, 0], fraction[:, 1]
    assert tet.size == n_plant // 10 and np.allclose(t, np.arange(0, n_plant, 10) * 0.001)  # max per 10 ticks
    assert tet[3] == pytest.approx(np.log10(0.9)) and np.allclose(np.delete(tet, 3), np.log10(0.04))
    assert response[20] == pytest.approx(np.log10(1.5)) and response.max() == response[20]
    t, y = _scalars(rows["timing/plant/misses"])
    assert np.allclose(t, [0.201]) and y[0, 0] == pytest.approx(np.log10(1.5))

    for task, tets, responses in (("plant", plant_tet, plant_response), ("mpc", mpc_tet[ran], mpc_response[ran])):
        period = PERIODS[task]
        for name, values, side in (("tet", tets, -1), ("response", responses, 1)):
            heights = _tensor(rows[f"timing/{task}/histogram/{name}"][-1][1]["BarChart:values"])
            counts = np.rint(10**heights - 1).astype(int)
            assert counts.sum() == values.size, (task, name)  # every step that ran, once
            # bins (low, high]: a step at exactly 0.1 of its period counts in the bin up to -1
            k = np.searchsorted(HIST_EDGES, np.log10(values / period), side="left") - 1
            assert np.array_equal(counts, np.bincount(k, minlength=counts.size)), (task, name)
            abscissa = _tensor(static[f"timing/{task}/histogram/{name}"]["BarChart:abscissa"])
            assert np.all(np.sign(abscissa - HIST_CENTRES) == side)  # TET left, response right in each bin
            assert np.all(np.abs(abscissa - HIST_CENTRES) < 0.5 / HIST_PER_DECADE)
        assert _tensor(static[f"timing/{task}/histogram/period"]["BarChart:abscissa"]).tolist() == [0.0]
        marker = _tensor(rows[f"timing/{task}/histogram/period"][-1][1]["BarChart:values"])[0]
        assert marker == np.ceil(np.log10(1 + max(counts)))  # as tall as the next power of ten of the tallest bin
    over = _tensor(rows["timing/plant/histogram/response"][-1][1]["BarChart:values"])
    assert sum(np.rint(10 ** over[HIST_CENTRES > 0] - 1)) == 1  # one step above its period: the miss
    sent = [t for t, _ in rows["timing/mpc/histogram/tet"]]
    assert sent == pytest.approx([0.12, 0.19])  # the first send, then at the end (HIST_EVERY_S apart)


def test_histogram_bins_are_closed_above_so_a_step_ending_at_its_deadline_is_no_miss():
    from rt_target.recording.live import HIST_BINS, HIST_EDGES, histogram_bins

    k = histogram_bins([1.0, 1.0001, 0.0, 1e-9, 1e9])
    assert HIST_EDGES[k[0] + 1] == 0.0 and HIST_EDGES[k[1]] == 0.0  # below the period, and the bin above it
    assert list(k[2:]) == [0, 0, HIST_BINS - 1]  # outside the range: the end bins


def test_misses_are_told_ours_or_the_machines_by_their_episode_across_batches(tmp_path):
    import rerun as rr

    from plant_node.task import PlantTask
    from rt_target.recording.live import RerunLayout

    n = 20
    tet = np.full(n, 100_000)
    response = tet + 1_000_000
    response[[12, 13, 17]] = 12_000_000
    ran = np.ones(n, bool)
    ran[5] = False
    mpc = _timing_of(n, PERIODS["mpc"], tet, response, ran)
    rrd = tmp_path / "attributed.rrd"
    rec = rr.RecordingStream("rt_target_test", recording_id="attributed")
    rec.save(str(rrd))
    # the episode from step 12 is ours; the step 13 that continues it comes in the next batch
    layout = RerunLayout(rec, 0.001, {"plant": 1_000_000, "mpc": PERIODS["mpc"]}, "plant", PlantTask,
                         attribution={"mpc": [12]})  # fmt: skip
    _flight(layout, {"mpc": _split(mpc, 13)})
    rec.flush()
    rec.disconnect()
    rows, static = _rows(rrd)
    t, y = _scalars(rows["timing/mpc/misses_ours"])
    assert np.allclose(t, [0.12, 0.13]) and np.allclose(y, np.log10(1.2))
    t, y = _scalars(rows["timing/mpc/misses_machine"])
    assert np.allclose(t, [0.05, 0.17]) and np.allclose(y[:, 0], [0.0, np.log10(1.2)])
    assert "timing/mpc/misses" not in rows and "timing/mpc/misses" not in static
    assert static["timing/mpc/misses_ours"]["SeriesPoints:names"] == ["deadline miss: ours"]


def test_replay_reads_whose_each_miss_was_from_the_summary_beside_the_recording(tmp_path, capsys):
    from types import SimpleNamespace

    from rt_target.recording.messages import TaskTiming
    from rt_target.recording.attribution import miss_attribution, miss_episode_firsts

    n = 20
    response = np.full(n, 1_000_000)
    response[[12, 13, 17]] = 12_000_000
    ran = np.ones(n, bool)
    ran[5] = False
    steps, release, start, end, ran = _timing_of(n, PERIODS["mpc"], np.full(n, 100_000), response, ran)
    release, start, end = release.copy(), start.copy(), end.copy()
    release[5] = start[5] = end[5] = 0  # a skipped step logs nothing
    log = TaskTiming("mpc", PERIODS["mpc"], release, release, start, end, ran, 10)
    assert miss_episode_firsts(log).tolist() == [5, 12, 17]
    loaded = SimpleNamespace(path=tmp_path / "run.mcap", run={"run_id": "abc"})
    assert miss_attribution(loaded, {"mpc": log}, "replay") == ({}, [])  # no summary: nothing said

    def summary(**told):
        beside = {"miss_episodes": 3, "machine": 2, "ours": 1, "ours_first_steps": [17], **told}
        (tmp_path / "summary.json").write_text(json.dumps({"run_id": "abc", "cyclictest": {"during": {
            "cpus": {}, "tasks": {"mpc": beside}}}}))  # fmt: skip

    summary()
    attribution, events = miss_attribution(loaded, {"mpc": log}, "replay")
    assert attribution == {"mpc": [17]}
    assert events == [{"node": "mpc", "kind": "misses_attributed", "episodes": 3, "machine": 2, "ours": 1,
                       "from": "summary.json, cyclictest beside"}]  # fmt: skip
    summary(miss_episodes=4, machine=3)  # a gap in the recording, say: the episodes differ
    assert miss_attribution(loaded, {"mpc": log}, "replay")[0] == {}
    assert "the recording has 3 miss episodes, summary.json attributes 4" in capsys.readouterr().err
    summary(ours=2)  # the summary's list was cut short
    assert miss_attribution(loaded, {"mpc": log}, "replay")[0] == {}
    summary()
    assert miss_attribution(SimpleNamespace(path=loaded.path, run={"run_id": "other"}), {"mpc": log}, "replay")[0] == {}
    assert "misses shown unattributed" in capsys.readouterr().err


def test_the_timing_views_build_with_their_histograms_and_say_whose_misses_are_whose():
    from plant_node.task import PlantTask
    from rt_target.recording.live import RerunLayout

    def views(container):
        for item in getattr(container, "contents", []):
            if hasattr(item, "origin"):
                yield item
            yield from views(item)

    for attributed in (False, True):
        blueprint = RerunLayout.blueprint(list(PERIODS), PlantTask, 70.0, PERIODS, attributed=attributed)
        by_origin = {str(v.origin): v for v in views(blueprint.root_container)}
        for task, period in PERIODS.items():
            series, bars = by_origin[f"timing/{task}"], by_origin[f"timing/{task}/histogram"]
            assert type(series).__name__ == "TimeSeriesView" and type(bars).__name__ == "BarChartView"
            assert "- $origin/histogram/**" in series.contents  # the bar charts have their own view
            assert f"/ period ({period / 1e3:g} us, at 0" in series.name and "period at 0" in bars.name
            assert ("ours red, the machine's grey" in series.name) == attributed


def test_histograms_are_sent_once_a_second_of_flight_and_at_the_end(tmp_path):
    import rerun as rr

    from plant_node.task import PlantTask
    from rt_target.recording.live import HIST_EVERY_S, RerunLayout

    rec = rr.RecordingStream("rt_target_test", recording_id="cadence")
    rrd = tmp_path / "cadence.rrd"
    rec.save(str(rrd))
    layout = RerunLayout(rec, 0.001, {"plant": 1_000_000, "mpc": PERIODS["mpc"]}, "plant", PlantTask)
    n = 350  # 3.5 s of the 100 Hz task, sent every 100 ms
    mpc = _timing_of(n, PERIODS["mpc"], np.full(n, 100_000), np.full(n, 200_000))
    _flight(layout, {"mpc": [tuple(c[a:a + 10] for c in mpc) for a in range(0, n, 10)]})
    rec.flush()
    rec.disconnect()
    rows, _ = _rows(rrd)
    sent = [t for t, _ in rows["timing/mpc/histogram/tet"]]
    assert HIST_EVERY_S == 1.0 and sent == pytest.approx([0.09, 1.09, 2.09, 3.09, 3.49])
    assert [t for t, _ in rows["timing/mpc/histogram/period"]] == pytest.approx([0.09, 1.09])  # 10 steps, then over 100


def test_the_view_samples_the_clock_task_every_10_ms_of_flight_whatever_its_rate():
    from rt_target.recording.live import view_decimation

    assert [view_decimation(1 / hz) for hz in (1000, 2000, 5000, 10_000, 50)] == [10, 20, 50, 100, 1]

