"""Placing tasks on hosts: the [hosts] table and `host` keys, the endpoints each node
listens on and dials, the refusal of a clear link, and the scenario carried to an agent."""

import pytest

from inprocess import cli
from rt_target.config.bundle import bundle, unpack
from rt_target.config.scenario import load_scenario
from rt_target.core.config_reader import ScenarioError
from rt_target.runtime.launch import placement, plan_nodes
from rt_target.transport.sessions import Endpoints

HOSTS = """
[hosts.a]
address = "10.1.0.1"
[hosts.b]
address = "10.1.0.2"
agent = "10.1.0.2:7447"
ports = 7460
{extra}
[tasks.mpc]
host = "b"
[tasks.dmdc]
host = "b"
"""


def scenario(tmp_path, extra="", text=HOSTS):
    path = tmp_path / "split.toml"
    path.write_text(text.format(extra=extra))
    return load_scenario(str(path))


def plan(tmp_path, extra="", insecure=False):
    s = scenario(tmp_path, extra + ("\n[hosts]\ninsecure = true\n" if insecure else ""))
    nodes, _ = plan_nodes(s, realtime=False, record=True)
    return Endpoints.plan("/run", list(nodes), "unix", placement(s, list(nodes)), s.hosts)


def test_each_node_listens_off_the_host_only_for_a_later_node_of_another_host(tmp_path):
    e = plan(tmp_path)
    assert list(e.listen) == ["plant", "mpc", "dmdc", "recorder", "plant_io"]
    assert e.host == {"plant": "a", "mpc": "b", "dmdc": "b", "recorder": "a", "plant_io": "a"}
    # plant: mpc and dmdc (on b) connect to it; mpc, dmdc: the recorder and plant_io (on a).
    assert e.public == {"plant": "tls/10.1.0.1:7450", "mpc": "tls/10.1.0.2:7460", "dmdc": "tls/10.1.0.2:7461"}
    assert e.listen_for("plant") == ["unixsock-stream//run/plant.sock", "tls/10.1.0.1:7450"]
    assert e.listen_for("recorder") == ["unixsock-stream//run/recorder.sock"]  # nobody elsewhere dials it
    assert e.connect_for("dmdc") == ["tls/10.1.0.1:7450", "unixsock-stream//run/mpc.sock"]
    assert e.connect_for("plant_io") == ["unixsock-stream//run/plant.sock", "tls/10.1.0.2:7460", "tls/10.1.0.2:7461",
                                         "unixsock-stream//run/recorder.sock"]  # fmt: skip


def test_a_relay_is_dialled_where_the_host_says_and_insecure_means_tcp(tmp_path):
    e = plan(tmp_path, extra='reach = "10.1.0.9"', insecure=True)
    assert e.public["mpc"] == "tcp/10.1.0.2:7460"  # where it listens
    assert e.dial["mpc"] == "tcp/10.1.0.9:7460"  # where the others dial it
    assert e.connect_for("recorder")[1] == "tcp/10.1.0.9:7460"


def test_one_host_plans_as_before(tmp_path):
    s = load_scenario(None)
    nodes, _ = plan_nodes(s, realtime=False, record=True)
    e = Endpoints.plan("/run", list(nodes), "unix", placement(s, list(nodes)), s.hosts)
    assert s.hosts is None and e.public == {} and e.connect_for("mpc") == ["unixsock-stream//run/plant.sock"]


@pytest.mark.parametrize("text, message", [
    (HOSTS.replace('host = "b"', 'host = "c"', 1), "tasks.mpc.host = 'c': no such host (hosts: a, b)"),
    (HOSTS + '[tasks.plant]\nhost = "b"\n', "tasks.plant.host = 'b': the clock task runs on the launcher's host (a)"),
    (HOSTS.replace('[hosts.a]\naddress = "10.1.0.1"', '[hosts.a]\naddress = "10.1.0.1"\nagent = "10.1.0.1:1"'),
     "exactly one host has no agent (the launcher's); found 0"),
    (HOSTS.replace('agent = "10.1.0.2:7447"', 'agent = "10.1.0.2"'), "hosts.b.agent = '10.1.0.2': must be ADDRESS:PORT"),
    (HOSTS.replace("[hosts.a]", "[hosts.a]\nport = 1"), "unknown key"),
])  # fmt: skip
def test_a_bad_placement_is_one_line_naming_the_key(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=None) as info:
        scenario(tmp_path, text=text)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_host_key_without_a_hosts_table_is_refused(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[tasks.mpc]\nhost = "b"\n')
    with pytest.raises(ScenarioError, match="tasks.mpc.host = 'b': the scenario has no \\[hosts\\] table"):
        load_scenario(str(path))


def test_a_run_off_the_host_without_tls_is_refused_in_one_line(tmp_path):
    path = tmp_path / "split.toml"
    path.write_text(HOSTS.format(extra=""))
    proc = cli("run", "--scenario", path, "--out", tmp_path / "run", "--no-realtime")
    assert proc.returncode == 1
    line = proc.stderr.strip().splitlines()[-1]
    assert line == ("rt-target run: error: the scenario puts tasks on b: links off this host must be TLS; give --tls "
                    "DIR (the certificates `rt-target certs` made) or set hosts.insecure = true")  # fmt: skip


def test_the_scenario_goes_to_another_host_with_its_task_modules(tmp_path):
    from pathlib import Path

    lqr = str(Path(__file__).resolve().parent.parent / "examples" / "lqr" / "scenario.toml")
    layers = ["bank_to_bank", lqr]
    path = unpack(bundle(layers), tmp_path / "there")
    assert path[0] == "bank_to_bank" and Path(path[1]).is_file()
    here, there = load_scenario(layers), load_scenario(path)
    assert there.graph.names == here.graph.names and there.rolls == here.rolls
    assert there.graph.task_class("lqr").__name__ == here.graph.task_class("lqr").__name__
