"""rt-target --version, and what a run records of where it ran."""

import platform
import subprocess
from pathlib import Path

import numpy as np

from inprocess import cli
from rt_target.reports import provenance

ROOT = Path(__file__).resolve().parent.parent


def test_version_names_the_release_the_commit_and_the_libraries():
    proc = cli("--version")
    assert proc.returncode == 0
    line = proc.stdout.strip()
    assert line.startswith(f"rt-target {provenance.version()}") and "\n" not in line
    assert f"Python {platform.python_version()}" in line and f"numpy {np.__version__}" in line
    if (ROOT / ".git").exists():
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
        assert f"commit {head.strip()[:12]}" in line


def test_provenance_outside_git_says_so_and_still_names_the_machine(monkeypatch, tmp_path):
    monkeypatch.setattr(provenance, "REPOSITORY", tmp_path)
    assert provenance.git_commit() is None
    p = provenance.provenance.__wrapped__()
    assert p["commit"] is None and p["kernel"] == platform.release() and p["cpus"] >= 1
