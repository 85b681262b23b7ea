"""The user-space link (tools/link_proxy.py): the delay it adds is seen end to end, over
mutual TLS through it, and the clock exchange's bound still holds the true offset."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rt_target.transport.sessions import _free_loopback_port
from rt_target.transport.tls import make_run_ca

ROOT = Path(__file__).resolve().parent.parent
CLOCK_SYNC = [sys.executable, "-m", "rt_target.transport.clock_sync"]


def round_trips(pki, connect_port, listen_port, n=40):
    server = subprocess.Popen(CLOCK_SYNC + ["serve", "--listen", f"tls/127.0.0.1:{listen_port}", "--tls", str(pki),
                                            "--node", "master"], stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "serving" in server.stdout.readline()
        proc = subprocess.run(CLOCK_SYNC + ["measure", "--connect", f"tls/127.0.0.1:{connect_port}", "--round-trips",
                                            str(n), "--tls", str(pki), "--node", "other"],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
    finally:
        server.terminate()
        server.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.skipif(subprocess.run(["which", "openssl"], capture_output=True).returncode != 0, reason="no openssl")
def test_the_delay_the_link_adds_is_seen_end_to_end_and_the_bound_still_holds(tmp_path):
    pki = make_run_ca(tmp_path / "pki", {"master": ["127.0.0.1"], "other": ["127.0.0.1"]})
    direct_port = _free_loopback_port()
    direct = round_trips(pki, direct_port, direct_port)
    server_port, proxy_port = _free_loopback_port(), _free_loopback_port()
    proxy = subprocess.Popen([sys.executable, str(ROOT / "tools" / "link_proxy.py"), "--listen", f"127.0.0.1:{proxy_port}",
                              "--target", f"127.0.0.1:{server_port}", "--delay-ms", "3"],
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert "listening" in proxy.stdout.readline()
        delayed = round_trips(pki, proxy_port, server_port)
    finally:
        proxy.terminate()
        counts = json.loads(proxy.stdout.readline())
        proxy.wait(timeout=10)
    assert counts["chunks"] > 0 and counts["lost"] == 0
    # 3 ms each way: the quickest round trip is at least 6 ms longer than the direct one's.
    assert delayed["best_delay_ns"] >= direct["best_delay_ns"] + 5.5e6
    assert abs(delayed["offset_ns"]) <= delayed["uncertainty_ns"]  # one clock: the true offset is 0
