"""Links off the host: refused in the clear, and over TLS only a peer with a certificate
of the run's own CA gets through (mutual TLS). On loopback addresses the test made."""

import json
import subprocess
import sys

import pytest

from rt_target.transport.sessions import _free_loopback_port
from rt_target.transport.tls import link_policy, make_run_ca, off_loopback

pytestmark = pytest.mark.skipif(subprocess.run(["which", "openssl"], capture_output=True).returncode != 0,
                                reason="openssl is not installed")  # fmt: skip


def test_only_links_past_the_host_count_as_off_loopback():
    assert not off_loopback("unixsock-stream//tmp/x/plant.sock")
    assert not off_loopback("tcp/127.0.0.1:7447") and not off_loopback("tcp/[::1]:7447")
    assert off_loopback("tcp/10.77.0.1:7447") and off_loopback("tls/10.77.0.1:7447") and off_loopback("tcp/host2:7447")


def test_a_link_off_the_host_in_the_clear_is_refused_in_one_line_unless_insecure():
    why = link_policy(["tcp/10.77.0.1:7447"])
    assert why and "tcp/10.77.0.1:7447" in why and "TLS" in why and "insecure = true" in why and "\n" not in why
    assert link_policy(["tcp/10.77.0.1:7447"], insecure=True) is None
    assert link_policy(["tls/10.77.0.1:7447", "unixsock-stream//tmp/a.sock", "tcp/127.0.0.1:1"]) is None


def clock_sync(*args, **kwargs):
    return [sys.executable, "-m", "rt_target.transport.clock_sync", *args]


def test_the_clock_exchange_refuses_the_clear_off_the_host():
    proc = subprocess.run(clock_sync("serve", "--listen", "tcp/10.77.0.1:7447"), capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "must be TLS" in proc.stderr


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    run = make_run_ca(tmp_path_factory.mktemp("run-ca"), {"master": ["127.0.0.1"], "other": ["127.0.0.1"]})
    stranger = make_run_ca(tmp_path_factory.mktemp("other-ca"), {"other": ["127.0.0.1"]})
    return run, stranger


def exchange(server_tls, client_tls, round_trips=20, link_timeout_s=10.0):
    locator = f"tls/127.0.0.1:{_free_loopback_port()}"
    server = subprocess.Popen(clock_sync("serve", "--listen", locator, "--tls", str(server_tls), "--node", "master"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "serving" in server.stdout.readline()
        args = ["measure", "--connect", locator, "--round-trips", str(round_trips), "--link-timeout", str(link_timeout_s)]
        if client_tls is not None:
            args += ["--tls", str(client_tls), "--node", "other"]
        return subprocess.run(clock_sync(*args), capture_output=True, text=True, timeout=120)
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_a_peer_with_the_runs_certificate_gets_through_over_mutual_tls(pki):
    run, _ = pki
    proc = exchange(run, run)
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout)
    assert found["round_trips"] >= 10 and abs(found["offset_ns"]) <= found["uncertainty_ns"]  # one clock: offset 0


@pytest.mark.parametrize("who", ["a certificate of another CA", "no certificate"])
def test_a_peer_without_the_runs_certificate_gets_nothing(pki, who):
    run, stranger = pki
    proc = exchange(run, stranger if who == "a certificate of another CA" else None, round_trips=3, link_timeout_s=2.0)
    assert proc.returncode != 0 and "pings answered" in proc.stderr, (proc.stdout, proc.stderr)


def test_a_missing_certificate_names_the_command_that_makes_it(tmp_path):
    from inprocess import cli

    work = tmp_path / "work"
    proc = cli("agent", "--name", "b", "--listen", "127.0.0.1:7499", "--tls", tmp_path, "--work", work)
    assert proc.returncode == 2, proc.stderr
    assert not work.exists()  # nothing served, no work directory left behind
    assert f"{tmp_path / 'b.pem'}: missing" in proc.stderr and "`rt-target certs" in proc.stderr, proc.stderr
    assert "make_run_ca" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
