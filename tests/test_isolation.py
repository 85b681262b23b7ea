"""What a run exposes: only loopback listeners, and no way in for a wrong-version message."""

import json
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from realrun import ended_well
import zenoh

from rt_target.transport.credentials import Credentials
from rt_target.transport.sessions import session_config
from rt_target.transport.wire import HEADER, SCHEMA_VERSION, KIND_COMMAND

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")
pytestmark = pytest.mark.realtime


def start(out: Path, *args):
    proc = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(out), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "run.mcap").exists():
        time.sleep(0.1)
    time.sleep(1.0)  # the loops are running
    return proc, json.loads((out / "pids.json").read_text())


def inet_listeners(pids: dict) -> list:
    found = []
    for pid in pids.values():
        try:
            for conn in psutil.Process(pid).net_connections(kind="inet"):
                if conn.status == psutil.CONN_LISTEN or (conn.type == 2 and not conn.raddr):  # TCP listen, UDP bound
                    found.append(conn.laddr.ip)
        except psutil.NoSuchProcess:
            pass
    return found


@pytest.mark.parametrize("transport", ["unix", "tcp"])
def test_a_running_run_listens_on_loopback_only(tmp_path, transport):
    proc, pids = start(tmp_path, "--transport", transport)
    try:
        addresses = inet_listeners(pids)
    finally:
        proc.communicate(timeout=120)
    assert ended_well(proc.returncode, tmp_path)
    assert all(ip in ("127.0.0.1", "::1") for ip in addresses), addresses
    if transport == "tcp":
        assert addresses, "the TCP transport should listen (on loopback)"
    else:
        assert not addresses, "the unix-socket transport opens no network listener at all"


def test_messages_with_a_wrong_schema_version_are_dropped_counted_and_never_applied(tmp_path):
    proc, _ = start(tmp_path)
    config = json.loads((tmp_path / "run.json").read_text())
    # Commands reach the plant through its I/O process, which receives them: intrude there,
    # with the transport's credentials (tests/test_security.py: without them nothing gets in).
    credentials = Credentials.load(config["private_dir"])
    intruder = zenoh.open(session_config([f"unixsock-stream/{config['private_dir']}/intruder.sock"],
                                         [config["endpoints"]["plant_io"]], credentials.zenoh_auth("recorder")))  # fmt: skip
    try:
        publisher = intruder.declare_publisher(f"rt/{config['run_id']}/mpc/command")
        deadline = time.monotonic() + 10
        while not publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        for tick in range(4000, 6000, 10):  # would-be commands for the control phase, full deflection
            payload = HEADER.pack(SCHEMA_VERSION + 1, KIND_COMMAND, tick, 0) + b"\x00" * 41
            publisher.put(payload)
            time.sleep(0.002)
    finally:
        intruder.close()
    proc.communicate(timeout=120)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["transfers"]["plant_io"]["wire_errors"] > 0
    first_miss = summary["first_transfer_miss_tick"]
    assert first_miss is None or summary["first_differing_tick"] is None or summary["first_differing_tick"] > first_miss
    if first_miss is None:
        assert summary["bit_identical"], "a dropped message must not change the flight"
