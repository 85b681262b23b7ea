"""The environment of a process the runtime starts (a node, a re-run node, a benchmark's child)."""

from __future__ import annotations

import os
from pathlib import Path

from rt_target.config.code_policy import BUILTIN_PACKAGES

REPOSITORY = Path(__file__).resolve().parents[2]  # where rt_target and the task packages are


def child_env(**extra: str) -> dict[str, str]:
    """This process's environment, with the repository on PYTHONPATH (the child imports the
    same code, installed or not) and one BLAS thread: the matrices are small, and idle BLAS
    worker threads spin."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPOSITORY) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    env.update(extra)
    return env


PACKAGES = BUILTIN_PACKAGES  # the code both hosts must share is what an agent imports unasked


def json_lines(stream):
    """The JSON objects a node prints on its stdout, one a line; anything else is skipped."""
    import json

    for line in stream:
        line = line.strip()
        if line.startswith("{"):
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                continue


LAUNCHER_PID_ENV = "RT_TARGET_LAUNCHER_PID"  # set for the nodes a launcher (or an agent) spawns


def spawn_node(config_path: str, name: str, role: str, log_path: Path):
    """One node of a run as a process in its own session, its stdin and stdout the
    handshake's lines, its stderr its log. It dies with this process, its parent
    (LAUNCHER_PID_ENV: rt_target.runtime.node)."""
    import subprocess

    env = child_env(**{LAUNCHER_PID_ENV: str(os.getpid())})
    return subprocess.Popen(node_command(config_path, name, role), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=open(log_path, "w"), text=True, start_new_session=True, env=env)  # fmt: skip


def node_command(config_path: str, name: str, role: str) -> list[str]:
    """The command that runs one node of a run (the recorder, or a runtime node)."""
    import sys

    if role == "recorder":
        return [sys.executable, "-m", "rt_target.recording", "--config", config_path]
    return [sys.executable, "-m", "rt_target.runtime", "--config", config_path, "--node", name]


def code_fingerprint() -> str:
    """A digest of the runtime's and the tasks' source: two hosts of one run must run the
    same code (a real run equals the lockstep simulation only then)."""
    import hashlib

    digest = hashlib.blake2b(digest_size=16)
    for package in PACKAGES:
        for path in sorted((REPOSITORY / package).rglob("*")):
            if path.suffix in (".py", ".c", ".toml") and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(REPOSITORY)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()
