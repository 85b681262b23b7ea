"""A run over two hosts made of namespaces (tools/netns_hosts.py), 5000 s apart on
CLOCK_MONOTONIC: the plant on one, the MPC and the DMDc on the other under `rt-target
agent`, over mutual TLS. It equals the lockstep simulation, it finds the offset that was
set, it rides out a cut link on the reversion mode, and it ends (naming the host) when the
agent dies. Skipped, with the reason, where namespaces cannot be made."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from realrun import ended_well

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from netns_hosts import Hosts, stop  # noqa: E402

SHORT = ROOT / "tests" / "scenarios" / "short.toml"
LONGER = ROOT / "tests" / "scenarios" / "longer_control.toml"
OFFSET_S = 5000
pytestmark = [pytest.mark.realtime, pytest.mark.skipif(Hosts.available() is not None, reason=str(Hosts.available()))]


def placement(path: Path, master, other, link_timeout_s: float = 5.0) -> Path:
    path.write_text(f"""
[hosts]
link_timeout_s = {link_timeout_s}
[hosts.a]
address = "{master.address}"
[hosts.b]
address = "{other.address}"
agent = "{other.address}:7447"
[tasks.mpc]
host = "b"
[tasks.dmdc]
host = "b"
""")
    return path


class Agent:
    def __init__(self, host, tls: Path, work: Path):
        self.process = host.popen([sys.executable, "-m", "rt_target.cli", "agent", "--name", "b", "--listen",
                                   f"{host.address}:7447", "--tls", str(tls), "--work", str(work)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
        line = self.process.stdout.readline()
        assert '"serving": true' in line, self.process.stderr.read()

    def stop(self):
        if self.process.poll() is None:
            stop(self.process)


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    from rt_target.transport.tls import make_run_ca

    with Hosts.make([0, OFFSET_S]) as made:
        master, other = made.hosts
        tls = make_run_ca(tmp_path_factory.mktemp("tls"), {"a": [master.address], "b": [other.address]})
        yield made, master, other, tls


def run_command(master, *args) -> list[str]:
    return master.command([sys.executable, "-m", "rt_target.cli", "run", *map(str, args)])


def launch(master, *args, timeout=240):
    return subprocess.run(run_command(master, *args), capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def start(master, *args) -> subprocess.Popen:
    return subprocess.Popen(run_command(master, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT)  # fmt: skip


def t0_s(out: Path, timeout_s: float = 60.0) -> float:
    """The run's start on the master's clock (the machine's: the master has no offset)."""
    deadline = time.monotonic() + timeout_s
    while not (out / "start.json").exists():
        assert time.monotonic() < deadline, "the run did not start"
        time.sleep(0.05)
    return json.loads((out / "start.json").read_text())["t0_ns"] / 1e9


def test_split_over_two_hosts_the_run_equals_the_lockstep_one_and_finds_the_offset(hosts, tmp_path):
    made, master, other, tls = hosts
    agent = Agent(other, tls, tmp_path / "agent")
    try:
        out = tmp_path / "run"
        proc = launch(master, "--scenario", SHORT, "--scenario", placement(tmp_path / "split.toml", master, other),
                      "--tls", tls, "--out", out)  # fmt: skip
    finally:
        agent.stop()
    assert ended_well(proc.returncode, out), proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    b = summary["hosts"]["hosts"]["b"]
    assert b["nodes"] == ["mpc", "dmdc"] and b["agent"] == "ok" and isinstance(b["time_sync"], str)
    found = b["clock_at_start"]
    assert abs(found["offset_ns"] - OFFSET_S * 1e9) <= found["uncertainty_ns"], found
    assert found["uncertainty_ns"] < 1e6  # within hosts.max_clock_uncertainty_us, or the run would have refused
    import numpy as np

    for node in ("mpc", "dmdc"):  # brought back from the other host, its stamps in master time
        with np.load(out / f"{node}.npz") as theirs, np.load(out / "plant.npz") as ours:
            assert abs(int(theirs["timing_release_ns"][0]) - int(ours["timing_release_ns"][0])) < 200e6
    if summary["control"]["missing_commands"] == 0 and summary["transfers"]["mpc"]["missing_samples"] == 0:
        assert summary["bit_identical"] and summary["lockstep_match"] == 0, summary["first_differing_tick"]
    # The recording has the other host's timing in master time: its releases lie within the run.
    from rt_target.recording.reader import read_recording

    _, messages = read_recording(out / "run.mcap")
    first = {task: messages[f"/{task}/timing"][0] for task in ("plant", "mpc")}
    assert abs(first["mpc"].data["release_ns"] - first["plant"].data["release_ns"]) < 20e6  # ms apart, not 5000 s
    assert abs(first["mpc"].log_time_ns - first["plant"].log_time_ns) < 20e6


def test_a_link_cut_for_two_seconds_in_the_control_phase_reverts_and_the_run_finishes(hosts, tmp_path):
    made, master, other, tls = hosts
    agent = Agent(other, tls, tmp_path / "agent")
    out = tmp_path / "run"
    try:
        run = start(master, "--scenario", SHORT, "--scenario", LONGER, "--scenario",
                    placement(tmp_path / "split.toml", master, other), "--tls", tls, "--out", out)  # fmt: skip
        time.sleep(max(0.0, t0_s(out) + 6.0 - time.monotonic()))  # 6 s: in the control phase (4-12 s)
        made.set_link(other, False)
        time.sleep(2.0)
        made.set_link(other, True)
        stdout, stderr = run.communicate(timeout=120)
    finally:
        made.set_link(other, True)
        agent.stop()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"] is None, summary["failure"]
    assert run.returncode in (0, 3), stderr[-3000:]
    control = summary["control"]
    assert control["reversions"], control  # the plant flew on the classical law meanwhile
    assert 6.0 <= control["reversions"][0]["t_s"] <= 8.5
    assert control["departure"] is None  # within its limits
    assert control["missing_commands"] > 100  # 2 s of 100 Hz commands, and the link's return
    events = [e for e in summary["events"] if e.get("event") == "start"]
    assert events, "the launcher's events are in the summary"
    from rt_target.recording.reader import read_recording

    kinds = {m.data["kind"] for m in read_recording(out / "run.mcap")[1].get("/events", [])}
    assert "reversion" in kinds, kinds


def test_a_dead_agent_ends_the_run_naming_its_host(hosts, tmp_path):
    made, master, other, tls = hosts
    agent = Agent(other, tls, tmp_path / "agent")
    out = tmp_path / "run"
    try:
        run = start(master, "--scenario", SHORT, "--scenario", placement(tmp_path / "split.toml", master, other, 2.0),
                    "--tls", tls, "--out", out)  # fmt: skip
        time.sleep(max(0.0, t0_s(out) + 2.0 - time.monotonic()))
        os.killpg(agent.process.pid, signal.SIGKILL)  # the agent, and with it its nodes (they die with it)
        began = time.monotonic()
        stdout, stderr = run.communicate(timeout=60)
        took = time.monotonic() - began
    finally:
        agent.stop()
    assert run.returncode not in (0, 3)
    summary = json.loads((out / "summary.json").read_text())
    assert "host b" in summary["failure"], summary["failure"]
    assert took < 20.0  # the link timeout (2 s) and the stop, not a hang
    assert any(e.get("event") == "node_failed" and e.get("host") == "b" for e in summary["events"])


def test_an_agent_does_not_answer_a_launcher_of_another_ca(hosts, tmp_path):
    from rt_target.transport.tls import make_run_ca

    made, master, other, tls = hosts
    foreign = make_run_ca(tmp_path / "foreign", {"a": [master.address], "b": [other.address]})
    agent = Agent(other, tls, tmp_path / "agent")
    try:
        proc = launch(master, "--scenario", SHORT, "--scenario", placement(tmp_path / "split.toml", master, other),
                      "--tls", foreign, "--out", tmp_path / "run", timeout=60)  # fmt: skip
    finally:
        agent.stop()
    assert proc.returncode == 1
    assert "host b: no agent answers" in proc.stderr, proc.stderr
    assert not list((tmp_path / "agent").glob("*/run.json"))  # nothing was started there


def test_a_flood_of_junk_connections_at_the_agents_port_while_the_launcher_connects_costs_the_run_nothing(hosts, tmp_path):
    """The issue's flood (3 s of junk TCP connections at the agent's TLS port, no
    credentials) from the launcher's own host, as the launcher reaches the agent: the run
    flies, and the agent's descriptors come back to what they were."""
    made, master, other, tls = hosts
    agent = Agent(other, tls, tmp_path / "agent")
    pid = agent_pid(agent)
    intruder = master.command([sys.executable, str(ROOT / "tools" / "agent_intruder.py"), "--connect",
                               f"tls/{other.address}:7447", "--host", "b", "--hello-only", "--tls", str(tls)])  # fmt: skip
    out = tmp_path / "run"
    try:
        assert json.loads(subprocess.run(intruder, capture_output=True, text=True, timeout=60).stdout)["hello"]
        baseline = len(os.listdir(f"/proc/{pid}/fd"))
        flood = subprocess.Popen(master.command([sys.executable, str(ROOT / "tools" / "tcp_flood.py"),
                                                 f"{other.address}:7447", "--seconds", "3", "--mode", "churn"]),
                                 stdout=subprocess.PIPE, text=True)  # fmt: skip
        proc = launch(master, "--scenario", SHORT, "--scenario", placement(tmp_path / "split.toml", master, other),
                      "--tls", tls, "--out", out)  # fmt: skip
        flooded = json.loads(flood.communicate(timeout=60)[0])
        deadline = time.monotonic() + 20.0
        while len(os.listdir(f"/proc/{pid}/fd")) > baseline and time.monotonic() < deadline:
            time.sleep(0.2)
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    finally:
        agent.stop()
    assert flooded["connections"] + flooded["timed_out"] > 500, flooded
    assert ended_well(proc.returncode, out), proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hosts"]["hosts"]["b"]["agent"] == "ok"
    assert fds <= baseline, (fds, baseline)


def agent_pid(agent: Agent) -> int:
    """The agent's own process inside `ip netns exec` (and unshare, with an offset)."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        found = subprocess.run(["pgrep", "-f", "-g", str(agent.process.pid), "rt_target.cli agent"], capture_output=True,
                               text=True).stdout.split()  # fmt: skip
        found = [int(p) for p in found if int(p) != agent.process.pid] or [int(p) for p in found]
        if found:
            return max(found)
        time.sleep(0.1)
    raise AssertionError("the agent's process was not found")
