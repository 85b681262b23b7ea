"""What ran, and where: the target's version and commit, the machine and the library
versions, for a recording's metadata, summary.json and `rt-target --version`.

The commit: a checkout's is git's, asked at run time; an installed wheel has no .git, so
its build writes the commit it was built from into the package (`BUILD_COMMIT`, by
setup.py, which runs this file's `write_build_commit`). Only the standard library here:
the build loads this file on its own.
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]
BUILD_COMMIT = Path(__file__).resolve().parents[1] / "BUILD_COMMIT"  # beside rt_target's __init__, once built


def version() -> str:
    try:
        return metadata.version("rt-target")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def dependencies() -> tuple[str, ...]:
    """The distributions rt-target depends on (pyproject.toml's [project] dependencies, no extras)."""
    try:
        required = [r for r in metadata.requires("rt-target") or [] if "extra ==" not in r]
    except metadata.PackageNotFoundError:
        import tomllib

        required = tomllib.loads((REPOSITORY / "pyproject.toml").read_text())["project"]["dependencies"]
    return tuple(re.match(r"[A-Za-z0-9._-]+", r).group(0) for r in required)


def checkout_commit(root: Path) -> str | None:
    """The commit of the git checkout at `root`, with "-dirty" when files differ from it;
    None when `root` is no checkout (or git cannot say)."""
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5)  # fmt: skip
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()  # fmt: skip
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head.stdout.strip() + ("-dirty" if dirty else "")


def _built_commit(path: Path) -> str | None:
    try:
        return path.read_text().strip() or None
    except OSError:
        return None


def git_commit() -> str | None:
    """The commit this code is: its checkout's, else the one its build wrote in; None if neither."""
    return checkout_commit(REPOSITORY) or _built_commit(BUILD_COMMIT)


def write_build_commit(package_dir: Path, source_root: Path) -> str | None:
    """At build time: the source's commit (its checkout's, or the one an sdist carries in
    its rt_target package's BUILD_COMMIT) written into the built package at `package_dir`."""
    commit = checkout_commit(source_root) or _built_commit(source_root / "rt_target" / BUILD_COMMIT.name)
    if commit:
        package_dir.mkdir(parents=True, exist_ok=True)
        (package_dir / BUILD_COMMIT.name).write_text(commit + "\n")
    return commit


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
    packages = package_versions(dependencies())
    return {"rt_target": version(), "commit": git_commit(), "python": platform.python_version(),
            "kernel": platform.release(), "machine": platform.machine(), "cpu": cpu_model(),
            "cpus": os.cpu_count(), "packages": packages}  # fmt: skip


def one_line() -> str:
    p = provenance()
    commit = f", commit {p['commit'][:12]}{'-dirty' if p['commit'].endswith('-dirty') else ''}" if p["commit"] else ""
    libs = ", ".join(f"{k} {v}" for k, v in p["packages"].items() if v)
    return f"rt-target {p['rt_target']}{commit} (Python {p['python']}, Linux {p['kernel']}; {libs})"
