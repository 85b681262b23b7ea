"""What an agent checks before it runs anything, one rule at a time: the seal of every
message (rt_target.transport.agent_auth), which task modules it imports
(rt_target.config.code_policy), and every name and path of a launch
(rt_target.runtime.launch_checks)."""

import copy
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from rt_target.config.bundle import unpack
from rt_target.config.code_policy import layer_factories, refusal, refused_factories
from rt_target.config.code_policy import CodePolicy
from rt_target.runtime.launch_checks import LaunchRefused, check_launch
from rt_target.transport.agent_auth import (AgentAuthError, SequenceWindow, load_agent_key, run_key, seal, unseal,
                                            write_agent_key)  # fmt: skip

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from agent_intruder import launch_request  # noqa: E402

KEY = bytes(range(32))


def test_a_sealed_message_opens_only_with_its_key_and_purpose_and_unaltered():
    data = seal(KEY, "control r1", 7, b'{"node": "mpc"}')
    assert unseal(KEY, "control r1", data) == (7, b'{"node": "mpc"}')
    for key, purpose, altered in [(bytes(32), "control r1", data), (KEY, "file r1", data), (KEY, "control r2", data),
                                  (KEY, "control r1", data[:-1] + b"!"), (KEY, "control r1", data[:5] + b"\x09" + data[6:])]:  # fmt: skip
        with pytest.raises(AgentAuthError):
            unseal(key, purpose, altered)
    with pytest.raises(AgentAuthError):
        unseal(None, "control r1", b'{"node": "mpc"}')  # not sealed at all
    assert unseal(None, "x", seal(None, "x", 1, b"b")) == (1, b"b")  # over TLS alone: only the form


def test_each_run_has_its_own_key():
    assert run_key(KEY, "c1", "r1") != run_key(KEY, "c2", "r1") != run_key(KEY, "c1", "r2")
    assert run_key(None, "c1", "r1") is None


def test_a_sequence_number_is_taken_once_in_any_order():
    window = SequenceWindow(size=8)
    assert [window.take(s) for s in (3, 1, 2, 3, 1)] == [True, True, True, False, False]
    assert window.take(100) and not window.take(92) and window.take(93)


def test_an_agent_key_file_is_made_private_never_overwritten_and_checked(tmp_path):
    path = write_agent_key(tmp_path / "k")
    assert os.stat(path).st_mode & 0o777 == 0o600 and len(load_agent_key(path)) == 32
    with pytest.raises(AgentAuthError, match="never overwritten"):
        write_agent_key(path)
    os.chmod(path, 0o644)
    with pytest.raises(AgentAuthError, match="readable by others"):
        load_agent_key(path)
    bad = tmp_path / "bad"
    bad.write_text("not a key")
    os.chmod(bad, 0o600)
    with pytest.raises(AgentAuthError, match="not an agent key"):
        load_agent_key(bad)


def test_only_builtin_or_allowed_modules_pass_unless_code_is_accepted():
    factories = {"tasks.mpc.factory": "mpc_node.task:MpcTask", "tasks.x.factory": "my_tasks.lqr:Lqr",
                 "tasks.y.factory": "/abs/y.py:Y", "tasks.z.factory": "z.py:Z",
                 "tasks.m.factory": "rt_target.runtime.__main__:X"}  # fmt: skip
    assert set(refused_factories(factories, (), False)) == {"tasks.x.factory", "tasks.y.factory", "tasks.z.factory",
                                                            "tasks.m.factory"}  # fmt: skip
    assert set(refused_factories(factories, ("my_tasks.lqr",), False)) == {"tasks.y.factory", "tasks.z.factory",
                                                                           "tasks.m.factory"}  # fmt: skip
    assert refused_factories(factories, (), True) == {}
    line = refusal({"tasks.z.factory": "z.py:Z"}, (), False, "b")
    assert "tasks.z.factory = 'z.py:Z'" in line and "host b" in line and "\n" not in line


def test_every_factory_of_the_laid_layers_is_found_without_importing_it():
    found = layer_factories(['[tasks.own]\nfactory = "own.py:Own"\nrate_hz = 10\n', '[tasks.dmdc]\nenabled = false\n'])
    assert found["tasks.own.factory"] == "own.py:Own" and found["tasks.dmdc.factory"] == "dmdc_node.task:DmdcTask"
    assert found["tasks.claw.factory"] == "plant_node.claw:ClassicalLawTask"  # disabled ones too: loading imports them


def check(request, hosted=(), policy=CodePolicy()):
    check_launch(request, "b", set(hosted), True, policy)


def good_request() -> dict:
    request = launch_request("b", "f", "a1b2c3d4", None, "mpc_node.task:MpcTask")
    request["credentials"] = {"secret": "AAAA", "zenoh-users": "AAAA"}
    return request


def bad(request, change):
    request = copy.deepcopy(request)
    change(request)
    return request


@pytest.mark.parametrize("change, says", [
    (lambda r: r.update(run_id="../escaped"), "run_id '../escaped'"),
    (lambda r: r.update(run_id="/tmp/x"), "run_id '/tmp/x'"),
    (lambda r: r.update(run_id="a/b"), "run_id 'a/b'"),
    (lambda r: r.update(run_id="**"), "run_id '**'"),
    (lambda r: r.update(run_id=""), "run_id ''"),
    (lambda r: r["config"].update(run_id="other"), "its config is not the run's"),
    (lambda r: r.update(credentials={"../../etc/cron.d/x": "AAAA"}), "credentials must be the files"),
    (lambda r: r["config"]["nodes"].update({"../x": r["config"]["nodes"]["evil"]}), "node '../x'"),
    (lambda r: r.update(nodes=["plant"]), "node 'plant': not a node the run puts on host b"),
    (lambda r: r["config"]["node_hosts"].update(evil="a"), "not a node the run puts on host b"),
    (lambda r: r["config"]["nodes"]["evil"].update(role="recorder"), "only task nodes run on another host"),
    (lambda r: r["config"].update(public_endpoints={"evil": "tcp/0.0.0.0:7450"}), "must be tls/ADDRESS:PORT"),
    (lambda r: r.update(stall_s=float("nan")), "stall_s = nan"),
    (lambda r: r.update(scenario=[{"name": "../../x.toml", "text": "", "builtin": False}]), "scenario layer '../../x.toml'"),
    (lambda r: r.update(scenario=[{"name": "/etc/passwd", "builtin": True}]), "scenario layer '/etc/passwd'"),
    (lambda r: r["scenario"][0].update(text='[tasks.evil]\nfactory = "os:system"\n'), "tasks.evil.factory = 'os:system'"),
])  # fmt: skip
def test_a_launch_with_a_bad_name_or_path_is_refused_in_one_line_before_anything_is_written(tmp_path, change, says):
    check(good_request())  # the request as the launcher makes it passes
    with pytest.raises(LaunchRefused) as refused:
        check(bad(good_request(), change))
    assert says in str(refused.value) and "\n" not in str(refused.value), str(refused.value)
    assert not list(tmp_path.iterdir())


def test_a_run_id_already_hosted_is_refused(tmp_path):
    with pytest.raises(LaunchRefused, match="already runs"):
        check(good_request(), hosted={"a1b2c3d4"})


def test_the_carried_task_files_are_written_only_with_accept_code_and_only_inside_their_layer(tmp_path):
    layers = [{"name": "s.toml", "text": "", "builtin": False, "modules": {"task.py": "x = 1\n"}}]
    unpack(layers, tmp_path / "a", accept_code=False)
    assert not (tmp_path / "a" / "layer1" / "task.py").exists() and (tmp_path / "a" / "layer1" / "s.toml").exists()
    unpack(layers, tmp_path / "b", accept_code=True)
    assert (tmp_path / "b" / "layer1" / "task.py").read_text() == "x = 1\n"
    for module in ("../up.py", "/abs.py", "a/../../up.py", "notpython.sh"):
        with pytest.raises(ValueError, match="must be a .py file inside its layer's folder"):
            unpack([{**layers[0], "modules": {module: ""}}], tmp_path / "c", accept_code=True)
    assert not (tmp_path / "up.py").exists() and not (tmp_path / "c" / "up.py").exists()


class FakeSession:
    """Enough of a zenoh session for the clock exchange's two sides, wired to each other."""

    def __init__(self):
        self.subscribers, self.sent = {}, []

    def declare_subscriber(self, key, callback):
        self.subscribers[key] = callback
        return SimpleNamespace(undeclare=lambda: None)

    def declare_publisher(self, key, express=False):
        return SimpleNamespace(put=lambda data: self.sent.append((key, bytes(data))), undeclare=lambda: None)

    def deliver(self, key, data):
        self.subscribers[key](SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: data)))


def test_with_an_agent_key_only_the_agents_pong_to_our_own_ping_counts():
    from rt_target.transport.clock_sync import PONG, ClockProbe, ClockServer

    ours, theirs = FakeSession(), FakeSession()
    probe = ClockProbe(ours, "rt-agent/b/clock", secret=KEY)
    server = ClockServer(theirs, "rt-agent/b/clock", secret=KEY)
    probe.ping(0.0)
    (_, ping), = ours.sent
    theirs.deliver("rt-agent/b/clock/ping", ping)
    theirs.deliver("rt-agent/b/clock/ping", PONG.pack(0, 1, 2, 3)[:16])  # an unsealed ping: not answered
    (_, pong), = theirs.sent
    ours.deliver("rt-agent/b/clock/pong", PONG.pack(0, probe.sent[0], 10**12, 10**12))  # a forger's, unsealed
    assert probe.samples == {}
    ours.deliver("rt-agent/b/clock/pong", pong)
    assert list(probe.samples) == [0]
    probe.samples.clear()
    probe.sent[0] += 1  # a later ping of the same number: the recorded pong is a replay
    ours.deliver("rt-agent/b/clock/pong", pong)
    assert probe.samples == {} and server.answered == 1
