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


@needs_root
def test_an_intruder_at_an_insecure_agents_port_runs_no_code_there(tmp_path):
    mark = tmp_path / "mark"
    os.chmod(tmp_path, 0o777)  # the intruder's module would write here as whoever imports it
    agent = Agent(tmp_path, "--insecure")
    try:
        got = intrude(agent, "--code", mark)
        time.sleep(3.0)  # a node the agent started would have imported the module by now
    finally:
        agent.stop()
    assert not mark.exists(), f"the intruder's code ran on the agent as uid {mark.read_text()}"
    assert got["launch"] and "error" in got["launch"], got
    assert not list(agent.work.glob("*/run.json"))  # nothing was started


@needs_root
def test_a_run_id_that_climbs_out_of_the_work_directory_writes_nothing_outside_it(tmp_path):
    agent = Agent(tmp_path, "--insecure")
    try:
        got = intrude(agent, "--run-id", "../escaped")
    finally:
        agent.stop()
    assert not (tmp_path / "escaped").exists()
    assert got["launch"] and "error" in got["launch"], got


def test_a_flood_of_junk_connections_at_an_agents_tls_port_costs_the_agent_nothing(tmp_path):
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
        flooder = threading.Thread(target=lambda: result.update(flood("127.0.0.1", agent.port, 3.0, "churn")))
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
    assert result["connections"] > 500, result  # it was a flood
    assert during is not None and after is not None, (during, after)
    assert fds <= baseline, (fds, baseline)  # every junk connection's descriptor closed again
