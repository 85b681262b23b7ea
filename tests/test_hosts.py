"""Hosts made of namespaces (tools/netns_hosts.py): each its own addresses and its own
CLOCK_MONOTONIC; the clock exchange across them finds the offset that was set, within the
bound it states. Skipped, with the reason, where namespaces cannot be made."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from netns_hosts import Hosts  # noqa: E402

pytestmark = pytest.mark.skipif(Hosts.available() is not None, reason=str(Hosts.available()))
OFFSET_S = 5000  # far more than any stall: a run that assumed one clock would be 83 minutes off


def clock_sync(host, *args) -> list[str]:
    return host.command([sys.executable, "-m", "rt_target.transport.clock_sync", *args])


def test_each_host_has_its_own_clock_and_only_the_hosts_see_each_other():
    with Hosts.make([0, OFFSET_S]) as hosts:
        a, b = hosts.hosts
        read = "import time; print(time.monotonic())"
        ta = float(subprocess.run(a.command([sys.executable, "-c", read]), capture_output=True, text=True, check=True).stdout)
        tb = float(subprocess.run(b.command([sys.executable, "-c", read]), capture_output=True, text=True, check=True).stdout)
        assert tb - ta == pytest.approx(OFFSET_S, abs=5.0)
        ours = subprocess.run(["ip", "-o", "addr"], capture_output=True, text=True).stdout
        assert a.address not in ours and b.address not in ours  # nothing outside the namespaces
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert hosts.run_id not in names  # removed again


def test_the_clock_exchange_finds_the_offset_set_between_two_hosts_within_its_bound(tmp_path):
    from rt_target.transport.tls import make_run_ca

    with Hosts.make([0, OFFSET_S]) as hosts:
        master, other = hosts.hosts
        pki = make_run_ca(tmp_path / "tls", {"master": [master.address], "other": [other.address]})
        locator = f"tls/{master.address}:7447"  # off the host: TLS, both ends the run's certificates
        server = subprocess.Popen(clock_sync(master, "serve", "--listen", locator, "--tls", str(pki), "--node", "master"),
                                  stdout=subprocess.PIPE, text=True)  # fmt: skip
        try:
            assert "serving" in server.stdout.readline()
            proc = subprocess.run(clock_sync(other, "measure", "--connect", locator, "--round-trips", "100",
                                             "--tls", str(pki), "--node", "other"),
                                  capture_output=True, text=True, timeout=60)  # fmt: skip
        finally:
            server.terminate()
            server.wait(timeout=10)
        assert proc.returncode == 0, proc.stderr
        found = json.loads(proc.stdout)
        true_offset_ns = -OFFSET_S * 1e9  # the master's clock minus the other's
        assert abs(found["offset_ns"] - true_offset_ns) <= found["uncertainty_ns"], found
        assert found["uncertainty_ns"] < 5e6  # a few milliseconds at most, even on a loaded machine
        assert found["round_trips"] >= 50
