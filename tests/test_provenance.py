"""rt-target --version, and what a run records of where it ran."""

import platform
import sys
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


def test_the_package_list_is_the_projects_own_dependencies():
    import re
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = [re.match(r"[A-Za-z0-9._-]+", d).group(0) for d in declared]
    assert list(provenance.provenance.__wrapped__()["packages"]) == names


def _source_tree(tmp_path: Path) -> tuple[Path, str]:
    """The checkout's files as they are now, committed in a repository of their own."""
    src = tmp_path / "src"
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                           capture_output=True, text=True, check=True).stdout.split("\0")  # fmt: skip
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            (src / name).write_bytes((ROOT / name).read_bytes())
    env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t",
           "HOME": str(tmp_path), "PATH": "/usr/bin:/bin"}  # fmt: skip
    for args in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "the tree"]):
        subprocess.run(["git", "-C", str(src), *args], check=True, env=env, capture_output=True)
    head = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
    return src, head.stdout.strip()


def _commit_of_wheel(wheel: Path, tmp_path: Path) -> str:
    """What the package unpacked from `wheel`, outside any checkout, says its commit is."""
    import zipfile

    site = tmp_path / f"site-{wheel.stem}"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from rt_target.reports import provenance; "
            "assert provenance.__file__.startswith(sys.argv[1]), provenance.__file__; print(provenance.git_commit())")
    proc = subprocess.run([sys.executable, "-c", code, str(site)], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_a_wheel_names_the_commit_it_was_built_from_directly_or_through_an_sdist(tmp_path):
    """An installed wheel has no .git to ask at run time: the build writes the commit in."""
    src, head = _source_tree(tmp_path)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    wheel_dir = tmp_path / "wheel"
    proc = subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheel_dir), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _commit_of_wheel(next(wheel_dir.glob("*.whl")), tmp_path) == head
    # Through an sdist (as `python -m build` does): the sdist carries the commit to its wheel.
    backend = tmp_path / "backend"
    proc = subprocess.run([*pip, "install", "--target", str(backend), "setuptools>=77"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sdist_dir = tmp_path / "sdist"
    build = f"import sys; sys.path.insert(0, {str(backend)!r}); from setuptools import build_meta; build_meta.build_sdist({str(sdist_dir)!r})"
    proc = subprocess.run([sys.executable, "-c", build], cwd=src, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    from_sdist = tmp_path / "from-sdist"
    proc = subprocess.run([*pip, "wheel", "--no-deps", "-w", str(from_sdist), str(next(sdist_dir.glob("*.tar.gz")))],
                          capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _commit_of_wheel(next(from_sdist.glob("*.whl")), tmp_path) == head
