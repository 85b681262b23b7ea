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
    from rt_target.recording.live import CLOCK_DECIMATION, RerunLayout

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
    assert np.allclose(p_times, np.arange(0, n, CLOCK_DECIMATION) * 0.001)
    assert np.allclose(p_values[:, 0], np.arange(0, n, CLOCK_DECIMATION) * 0.1)
    layout.finish()  # sends everything, with the last partial TET window
    assert layout._buffers == {}
    rec.flush()
    rec.disconnect()

    layout2 = RerunLayout(rr.RecordingStream("rt_target_test", recording_id="layout2"), 0.001, periods, "plant", PlantTask)
    layout2.timing("plant", ticks, release, start, end)
    tet = np.concatenate([v for _, v in layout2._buffers["timing/plant/tet"]])
    assert tet.shape == (n // CLOCK_DECIMATION, 1)  # 25 complete windows
    layout2.timing("plant", ticks[:5] + n, release[:5], start[:5], end[:5])
    assert sum(v.shape[0] for _, v in layout2._buffers["timing/plant/tet"]) == 25  # a partial one waits
    assert tet[3, 0] == pytest.approx(900.0) and tet[0, 0] == pytest.approx(40.0)  # the peak of each window
    misses = np.concatenate([t for t, _ in layout2._buffers["timing/plant/misses"]])
    assert np.allclose(misses, [0.201])
    layout2.timing("mpc", np.arange(4), [0, 10, 20, 30], [1, 11, 21, 31], [2, 12, 22, 32], [True, False, True, True])
    assert np.allclose(np.concatenate([t for t, _ in layout2._buffers["timing/mpc/misses"]]), [0.01])  # the skipped step
    response = np.concatenate([v for _, v in layout2._buffers["timing/mpc/response"]])
    assert response.shape == (3, 1) and np.allclose(response, 0.002)  # end - release of the steps that ran
    assert "timing/plant/response" not in layout2._buffers  # the clock task's: its TET peaks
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
    from rt_target.recording.live import _readable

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
