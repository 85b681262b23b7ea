"""cyclictest (Debian package rt-tests) on a CPU: the wake-up latency floor this machine
gives a C program, to set beside our own loops' figures.

Run verbose (`-v`: every wake-up's latency), so that its figures come from the same
computation as ours: percentiles, wake-ups later than one period, and episodes (late
wake-ups in a row count once: one stall of the machine, several periods long).
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np

from rt_target.loop import episodes


def run_cyclictest(cpu: int, seconds: float, interval_us: int = 1000, priority: int = 80) -> dict:
    """{'available': False, 'reason': ...} when cyclictest is not installed or cannot run."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"available": False, "reason": "cyclictest not found (apt-get install rt-tests)"}
    loops = max(1, int(seconds * 1e6 / interval_us))
    cmd = [exe, "-m", "-q", "-v", "-p", str(priority), "-i", str(interval_us), "-l", str(loops),
           "-a", str(cpu), "-t", "1"]  # fmt: skip
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds * 3 + 30)
    except subprocess.TimeoutExpired:
        return {"available": False, "reason": "cyclictest did not finish"}
    if proc.returncode != 0:
        return {"available": False, "reason": (proc.stderr.strip().splitlines() or ["failed"])[-1]}
    return {"available": True, "command": " ".join(cmd), **summarize(parse_verbose(proc.stdout), interval_us)}


def parse_verbose(text: str) -> np.ndarray:
    """Latencies (us) of the `thread: index: latency` lines of `cyclictest -v`, in order."""
    values = []
    for line in text.splitlines():
        parts = line.replace(":", " ").split()
        if len(parts) == 3 and all(p.isdigit() for p in parts):
            values.append(int(parts[2]))
    return np.asarray(values, dtype=float)


def summarize(latency_us: np.ndarray, interval_us: int) -> dict:
    late = np.flatnonzero(latency_us > interval_us)
    q = np.percentile(latency_us, [50, 99, 99.9]) if latency_us.size else [None] * 3
    return {
        "interval_us": interval_us,
        "samples": int(latency_us.size),
        "latency_us": {"p50": float(q[0]), "p99": float(q[1]), "p999": float(q[2]),
                       "max": float(latency_us.max()) if latency_us.size else None},  # fmt: skip
        "later_than_period": int(late.size),
        "late_episodes": episodes(late),
    }
