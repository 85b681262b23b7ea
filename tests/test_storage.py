"""A full disk: one line, a non-zero exit, the summary kept, nothing left in /dev/shm. The
disk is a small tmpfs the test mounts (as root) and unmounts again."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.realtime,
    pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("mount"), reason="needs root to mount a small tmpfs"),
]

SHORT = str(Path(__file__).parent / "scenarios" / "short.toml")


@pytest.fixture
def small_disk(tmp_path):
    mountpoint = tmp_path / "disk"
    mountpoint.mkdir()
    mounted = []

    def mount(size: str) -> Path:
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(mountpoint)], check=True)
        mounted.append(True)
        return mountpoint

    yield mount
    if mounted:
        subprocess.run(["umount", "-l", str(mountpoint)], check=False)


def fill(directory: Path) -> None:
    with open(directory / "filler", "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        except OSError:
            pass


def shm_entries() -> set:
    return {p for p in os.listdir("/dev/shm") if p.startswith("rt-")}


def run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "rt_target.cli", "run", *args], capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip


def test_a_disk_full_before_the_start_is_one_line_and_leaks_nothing(small_disk):
    disk = small_disk("256k")
    fill(disk)
    before = shm_entries()
    proc = run("--scenario", SHORT, "--out", str(disk / "run"))
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0] and "Traceback" not in proc.stderr
    assert shm_entries() == before


def test_a_disk_that_fills_during_the_run_keeps_the_summary_says_so_and_exits_1(small_disk):
    disk = small_disk("2m")  # the short run's recording and logs take about 3 MB
    before = shm_entries()
    proc = run("--scenario", SHORT, "--out", str(disk / "run"))
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    summary = json.loads((disk / "run" / "summary.json").read_text())  # valid JSON, whole
    problems = [t.get("log_error") for t in summary["transfers"].values() if t.get("log_error")]
    recording_error = (summary.get("recording") or {}).get("error")
    assert problems or recording_error, summary["transfers"]
    assert "No space left on device" in proc.stderr or "disk" in proc.stderr
    assert shm_entries() == before
