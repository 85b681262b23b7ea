"""What ran, and where: the target's version and commit, the machine and the library
versions, for a recording's metadata, summary.json and `rt-target --version`."""

from __future__ import annotations

import os
import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]
DEPENDENCIES = ("numpy", "scipy", "clarabel", "eclipse-zenoh", "mcap", "rerun-sdk", "matplotlib")


def version() -> str:
    try:
        return metadata.version("rt-target")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def git_commit() -> str | None:
    """The checkout's commit, with "-dirty" when files differ from it; None outside git."""
    if not (REPOSITORY / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(REPOSITORY), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5)  # fmt: skip
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(REPOSITORY), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()  # fmt: skip
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head.stdout.strip() + ("-dirty" if dirty else "")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def package_versions(names) -> dict[str, str | None]:
    """Each installed distribution's version, None for one that is not installed."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@lru_cache(maxsize=1)
def provenance() -> dict:
    packages = package_versions(DEPENDENCIES)
    return {"rt_target": version(), "commit": git_commit(), "python": platform.python_version(),
            "kernel": platform.release(), "machine": platform.machine(), "cpu": cpu_model(),
            "cpus": os.cpu_count(), "packages": packages}  # fmt: skip


def one_line() -> str:
    p = provenance()
    commit = f", commit {p['commit'][:12]}{'-dirty' if p['commit'].endswith('-dirty') else ''}" if p["commit"] else ""
    libs = ", ".join(f"{k} {v}" for k, v in p["packages"].items() if v)
    return f"rt-target {p['rt_target']}{commit} (Python {p['python']}, Linux {p['kernel']}; {libs})"
