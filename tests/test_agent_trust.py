"""An agent trusts nobody it cannot check: on loopback, an intruder (as an unprivileged
user, standing in for the network) that reaches an agent's port runs no code there and
writes nothing outside its work directory, and a flood of junk connections costs the
flooder, not the agent."""

import json
import os
import pwd
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rt_target.transport.sessions import _free_loopback_port

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
INTRUDER = ROOT / "tools" / "agent_intruder.py"
NOBODY = "nobody"


def as_nobody(argv: list[str]) -> list[str]:
    entry = pwd.getpwnam(NOBODY)
    return ["setpriv", f"--reuid={entry.pw_uid}", f"--regid={entry.pw_gid}", "--clear-groups", *argv]


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="running the intruder as another user needs root")


class Agent:
    """`rt-target agent` on 127.0.0.1, as the test's own user (root where the test is)."""

    def __init__(self, tmp_path: Path, *args: str):
        self.port = _free_loopback_port()
        self.work = tmp_path / "agent-runs"
        self.process = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "agent", "--name", "b", "--listen",
                                         f"127.0.0.1:{self.port}", "--work", str(self.work), *args],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)  # fmt: skip
        line = self.process.stdout.readline()
        assert '"serving": true' in line, self.process.stderr.read()

    def fds(self) -> int:
        return len(os.listdir(f"/proc/{self.process.pid}/fd"))

    def stop(self) -> str:
        self.process.terminate()
        try:
            _, err = self.process.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            _, err = self.process.communicate()
        return err


def intrude(agent: Agent, *args, user=as_nobody, scheme="tcp") -> dict:
    argv = [sys.executable, str(INTRUDER), "--connect", f"{scheme}/127.0.0.1:{agent.port}", "--host", "b", *map(str, args)]
    proc = subprocess.run(user(argv), capture_output=True, text=True, timeout=120, cwd="/")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def agent_key(tmp_path: Path) -> Path:
    from rt_target.transport.agent_auth import write_agent_key

    return write_agent_key(tmp_path / "agent.key")  # 0600, the test's own: the intruder cannot read it


def insider(argv: list[str]) -> list[str]:
    return argv  # the test's own user, who may read the key


@needs_root
def test_an_intruder_at_an_insecure_agents_port_runs_no_code_there(tmp_path):
    mark = tmp_path / "mark"
    os.chmod(tmp_path, 0o777)  # the intruder's module would write here as whoever imports it
    agent = Agent(tmp_path, "--insecure", "--agent-key", str(agent_key(tmp_path)))
    try:
        got = intrude(agent, "--code", mark)
        time.sleep(3.0)  # a node the agent started would have imported the module by now
    finally:
        err = agent.stop()
    assert not mark.exists(), f"the intruder's code ran on the agent as uid {mark.read_text()}"
    assert got["hello"] is not None and "error" in got["launch"], got
    assert "refused" in got["launch"]["error"] and "\n" not in got["launch"]["error"], got
    assert not list(agent.work.glob("*/run.json"))  # nothing was started
    assert "refused a launch" in err


@needs_root
def test_a_run_id_that_climbs_out_of_the_work_directory_writes_nothing_outside_it(tmp_path):
    key = agent_key(tmp_path)
    agent = Agent(tmp_path, "--insecure", "--agent-key", str(key))
    try:
        got = intrude(agent, "--run-id", "../escaped", "--key", key, user=insider)  # even from one with the key
    finally:
        agent.stop()
    assert not (tmp_path / "escaped").exists()
    assert "run_id '../escaped'" in got["launch"]["error"], got
    assert not list(agent.work.iterdir()) if agent.work.exists() else True


def test_an_insecure_agent_without_a_key_is_refused_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "agent", "--name", "b", "--listen", "127.0.0.1:7999",
                           "--insecure", "--work", str(tmp_path)], capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "--insecure needs --agent-key" in proc.stderr


def test_the_launch_of_a_launcher_with_another_key_is_refused(tmp_path):
    from rt_target.transport.agent_auth import write_agent_key

    agent = Agent(tmp_path, "--insecure", "--agent-key", str(agent_key(tmp_path)))
    try:
        got = intrude(agent, "--code", tmp_path / "mark", "--key", write_agent_key(tmp_path / "other.key"), user=insider)
        time.sleep(1.0)
    finally:
        agent.stop()
    assert got["hello"] is None  # the agent's answer is sealed with its key: this launcher cannot even read it
    assert not (tmp_path / "mark").exists()


@pytest.mark.parametrize("accept", [False, True])
def test_code_from_the_wire_is_imported_only_with_accept_code(tmp_path, accept):
    key = agent_key(tmp_path)
    mark = tmp_path / "mark"
    agent = Agent(tmp_path, "--insecure", "--agent-key", str(key), *(["--accept-code"] if accept else []))
    try:
        got = intrude(agent, "--code", mark, "--key", key, user=insider)  # a launcher with the key
        deadline = time.monotonic() + 30.0
        while accept and not mark.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        agent.stop()
    if accept:
        assert got["launch"].get("ok") and mark.exists(), got
        return
    error = got["launch"]["error"]
    assert "tasks.evil.factory = 'evil.py:Evil'" in error and "--accept-code" in error and "\n" not in error, error
    assert not mark.exists()
    assert not list(agent.work.glob("*/run.json"))


def test_a_sealed_launch_counts_once(tmp_path):
    """A recorded launch sent again (its challenge taken) is refused."""
    import zenoh

    from rt_target.runtime.remote import AgentClient
    from rt_target.transport.agent_auth import load_agent_key
    from rt_target.transport.sessions import session_config

    key = agent_key(tmp_path)
    agent = Agent(tmp_path, "--insecure", "--agent-key", str(key))
    session = zenoh.open(session_config([], [f"tcp/127.0.0.1:{agent.port}"], lowlatency=False))
    sent = []
    try:
        client = AgentClient(session, "b", load_agent_key(key))
        real_get = session.get
        recording = type("S", (), {"get": lambda self, k, payload, timeout: (sent.append((k, payload)),
                                                                             real_get(k, payload=payload, timeout=timeout))[1]})()  # fmt: skip
        client.session = recording
        deadline = time.monotonic() + 10
        while client.hello() is None and time.monotonic() < deadline:
            pass
        from agent_intruder import launch_request

        first = client.launch(launch_request("b", "", "c0ffee00", None, "mpc_node.task:MpcTask"))
        key_expr, payload = [(k, p) for k, p in sent if k.endswith("/launch")][-1]
        again = [r.ok.payload.to_bytes() for r in real_get(key_expr, payload=payload, timeout=10) if r.ok is not None]
    finally:
        session.close()
        agent.stop()
    assert first and "other code" in first["error"], first  # taken, and refused for its fingerprint
    assert again and b"challenge is not one this agent issued" in again[0], again


@pytest.mark.parametrize("mode", ["churn", "hold"])
def test_a_flood_of_junk_connections_at_an_agents_tls_port_costs_the_agent_nothing(tmp_path, mode):
    """churn: each connection sends junk and closes (the issue's flood); hold: each stays
    open and silent, from the launcher's own address, so only a handshake's speed tells them apart."""
    from tcp_flood import flood

    from rt_target.transport.tls import make_run_ca

    tls = make_run_ca(tmp_path / "tls", {"a": ["127.0.0.1"], "b": ["127.0.0.1"]})
    agent = Agent(tmp_path, "--tls", str(tls))
    try:
        def hello() -> float | None:
            got = intrude(agent, "--hello-only", "--tls", tls, "--seconds", "5", user=lambda argv: argv, scheme="tls")
            return got["hello"]

        assert hello() is not None
        baseline = agent.fds()
        result = {}
        flooder = threading.Thread(target=lambda: result.update(flood("127.0.0.1", agent.port, 3.0, mode)))
        flooder.start()
        time.sleep(1.0)
        during = hello()  # a launcher that connects during the flood
        flooder.join()
        after = hello()  # and right after it
        deadline = time.monotonic() + 15.0
        while agent.fds() > baseline and time.monotonic() < deadline:
            time.sleep(0.2)
        fds = agent.fds()
    finally:
        agent.stop()
    assert result["connections"] + result["timed_out"] > 500, result  # it was a flood
    assert during is not None and after is not None, (during, after)
    assert fds <= baseline, (fds, baseline)  # every junk connection's descriptor closed again


def test_the_launcher_refuses_in_one_line_a_scenario_whose_code_the_agent_does_not_import(tmp_path):
    from rt_target.transport.tls import make_run_ca

    tls = make_run_ca(tmp_path / "tls", {"a": ["127.0.0.1"], "b": ["127.0.0.1"]})
    agent = Agent(tmp_path, "--tls", str(tls))
    placement = tmp_path / "placement.toml"
    placement.write_text(f"""
[hosts.a]
address = "127.0.0.1"
[hosts.b]
address = "127.0.0.1"
agent = "127.0.0.1:{agent.port}"
[tasks.mpc]
host = "b"
""")
    try:
        proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", "tests/scenarios/short.toml",
                               "--scenario", "examples/plain_dmd/scenario.toml", "--scenario", str(placement),
                               "--tls", str(tls), "--out", str(tmp_path / "run")],
                              capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    finally:
        agent.stop()
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert proc.returncode == 2 and len(errors) == 1, proc.stderr
    assert "tasks.plain_dmd.factory" in errors[0] and "host b's agent does not import it" in errors[0], errors
    assert "--allow-module" in errors[0] and "--accept-code" in errors[0]
    assert not agent.work.exists() or not list(agent.work.iterdir())  # nothing reached the agent's work directory


@pytest.mark.realtime
def test_a_run_split_over_two_hosts_in_the_clear_flies_with_every_message_to_its_agent_sealed(tmp_path):
    """On loopback, hosts a and b both 127.0.0.1, hosts.insecure = true: the launcher and the
    agent hold the same key, and the run (launch, start lines, keepalives, status, files)
    goes through with every message sealed with the run's key."""
    from rt_target.transport.sessions import _free_loopback_port as free

    key = agent_key(tmp_path)
    agent = Agent(tmp_path, "--insecure", "--agent-key", str(key))
    placement = tmp_path / "placement.toml"
    placement.write_text(f"""
[hosts]
insecure = true
[hosts.a]
address = "127.0.0.1"
ports = {free()}
[hosts.b]
address = "127.0.0.1"
agent = "127.0.0.1:{agent.port}"
ports = {free()}
[tasks.mpc]
host = "b"
[tasks.dmdc]
host = "b"
""")
    out = tmp_path / "run"
    try:
        proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", "tests/scenarios/short.toml",
                               "--scenario", str(placement), "--agent-key", str(key), "--out", str(out)],
                              capture_output=True, text=True, timeout=300, cwd=ROOT)  # fmt: skip
    finally:
        agent.stop()
    from realrun import ended_well

    assert ended_well(proc.returncode, out), proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hosts"]["hosts"]["b"]["agent"] == "ok" and summary["failure"] is None
    assert (out / "mpc.npz").stat().st_size > 0 and (out / "dmdc.npz").stat().st_size > 0  # brought back, sealed
    assert "in the clear" in proc.stderr and "agent key" in proc.stderr
