"""Nobody else on the host joins a run: not another user, not a process of the run's own user
without its credentials; and one that stole the transport's passwords still cannot speak
for a task (its messages fail the tag, are dropped and counted). tools/intruder.py is the
intruder: it connects, subscribes to `**` and publishes full-deflection commands."""

import json
import os
import pwd
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from realrun import ended_well

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
SHORT = str(ROOT / "tests" / "scenarios" / "short.toml")
INTRUDER = str(ROOT / "tools" / "intruder.py")
STRANGER = "rt-target-stranger"


def start_run(out: Path, transport: str = "unix"):
    proc = subprocess.Popen([sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--out", str(out),
                             "--transport", transport],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "start.json").exists():
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    return proc, json.loads((out / "run.json").read_text())


def intrude(config: dict, *args, as_user: tuple[int, int] | None = None, seconds: float = 3.0,
            node: str = "plant_io") -> dict:
    """The intruder against `node`'s listener (zenoh peers do not forward for each other:
    the commands' receiver is the plant's I/O process, the models' the MPC)."""
    command = [sys.executable, INTRUDER, "--connect", config["endpoints"][node], "--run-id", config["run_id"],
               "--seconds", str(seconds), *args]  # fmt: skip
    if as_user is not None:
        uid, gid = as_user
        command = ["setpriv", f"--reuid={uid}", f"--regid={gid}", "--clear-groups", *command]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=60, cwd="/")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def finish(proc, out: Path) -> str:
    stdout, err = proc.communicate(timeout=120)
    assert ended_well(proc.returncode, out), err[-2000:]
    return stdout


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def stranger():
    """An unprivileged local user, made for these tests and removed after them."""
    if os.geteuid() != 0 or not (shutil.which("useradd") and shutil.which("setpriv")):
        pytest.skip("needs root, useradd and setpriv to make and become an unprivileged user")
    subprocess.run(["userdel", STRANGER], capture_output=True)
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", STRANGER], check=True)
    entry = pwd.getpwnam(STRANGER)
    try:
        # The stranger runs the intruder from this checkout: a checkout under a 0700 directory
        # (mktemp -d) is not readable by another user, and then the test cannot run here.
        readable = subprocess.run(["setpriv", f"--reuid={entry.pw_uid}", f"--regid={entry.pw_gid}", "--clear-groups",
                                   sys.executable, "-c", f"open({INTRUDER!r}).close()"], capture_output=True)  # fmt: skip
        if readable.returncode != 0:
            pytest.skip(f"{ROOT} is not readable by another user (a 0700 directory above it); clone it where it is")
        yield entry.pw_uid, entry.pw_gid
    finally:
        subprocess.run(["userdel", STRANGER], capture_output=True)


def assert_untouched(summary: dict) -> None:
    assert summary["bit_identical"] and summary["control"]["ok"], summary.get("control")
    assert all(t.get("wire_errors", 0) == 0 for t in summary["transfers"].values()), "nothing of it reached a node"


def flew_only_its_own(summary: dict) -> None:
    """Nothing forged was flown: the flight is the lockstep one, or parts from it only at a
    transfer miss (a joined intruder's 1 kHz of forged messages costs the MPC's CPU time;
    on this VM a step then and again misses its deadline, and the plant holds or reverts,
    as it must). A forged value applied would part the flight with no miss before it."""
    if summary["bit_identical"]:
        assert summary["control"]["ok"], summary["control"]
        return
    first_miss = summary["first_transfer_miss_tick"]
    assert first_miss is not None and summary["first_differing_tick"] >= first_miss, summary
    assert all("missing" in why for why in summary["control"]["why"]), summary["control"]


@pytest.mark.parametrize("transport", ["unix", "tcp"])
def test_another_user_cannot_connect_subscribe_or_inject(tmp_path, transport, stranger):
    proc, config = start_run(tmp_path, transport)
    seen = intrude(config, as_user=stranger)
    finish(proc, tmp_path)
    assert seen["peers"] == 0
    assert all(key.endswith("/mpc/command") for key in seen["heard_keys"]), seen  # only its own puts, looped back
    assert_untouched(summary_of(tmp_path))


@pytest.mark.parametrize("transport", ["unix", "tcp"])
def test_the_runs_own_user_without_the_credentials_cannot_join(tmp_path, transport):
    proc, config = start_run(tmp_path, transport)
    seen = intrude(config)
    finish(proc, tmp_path)
    assert seen["peers"] == 0 and all(key.endswith("/mpc/command") for key in seen["heard_keys"]), seen
    assert_untouched(summary_of(tmp_path))


@pytest.mark.parametrize("forge", ["command", "model"])
def test_a_stolen_transport_password_without_the_message_secret_is_dropped_and_counted(tmp_path, forge):
    proc, config = start_run(tmp_path)
    users = Path(config["private_dir"]) / "zenoh-users"
    receiver = "plant_io" if forge == "command" else "mpc"
    seen = intrude(config, "--users", str(users), "--as", "recorder", "--forge", forge, seconds=4.0, node=receiver)
    finish(proc, tmp_path)
    assert seen["peers"] >= 1  # joined: the transport's password was enough for that
    summary = summary_of(tmp_path)
    forged = summary["transfers"][receiver]["forged_messages"]
    assert forged > 0 and forged == summary["transfers"][receiver]["wire_errors"]
    flew_only_its_own(summary)
    assert summary["transfers"]["mpc"]["models_applied"] == [[summary["transfers"]["mpc"]["models_applied"][0][0],
                                                              summary["identification"]["effective_tick"]]]


def test_no_world_readable_file_of_a_run_lets_a_process_join(tmp_path):
    proc, config = start_run(tmp_path)
    private = Path(config["private_dir"])
    modes = {p.name: p.stat().st_mode & 0o777 for p in private.iterdir() if p.is_file()}
    dir_mode = private.stat().st_mode & 0o777
    run_files = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir() if p.name in ("run.json", "start.json")}
    finish(proc, tmp_path)
    assert dir_mode == 0o700
    assert modes["secret"] == 0o600 and modes["zenoh-users"] == 0o600
    assert run_files == {"run.json": 0o600, "start.json": 0o600}
    assert not private.exists(), "the private directory is removed at the end"
