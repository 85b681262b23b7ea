"""cyclictest (Debian package rt-tests) on a CPU: the wake-up latency floor this machine
gives a C program, to set beside our own loops' figures."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np

HISTOGRAM_US = 20_000


def run_cyclictest(cpu: int, seconds: float, interval_us: int = 1000, priority: int = 80) -> dict:
    """{'available': False, ...} when cyclictest is not installed or cannot run."""
    exe = shutil.which("cyclictest")
    if exe is None:
        return {"available": False, "reason": "cyclictest not found (apt-get install rt-tests)"}
    loops = max(1, int(seconds * 1e6 / interval_us))
    cmd = [exe, "-m", "-q", "-p", str(priority), "-i", str(interval_us), "-l", str(loops),
           "-a", str(cpu), "-t", "1", "-h", str(HISTOGRAM_US)]  # fmt: skip
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds * 3 + 30)
    except subprocess.TimeoutExpired:
        return {"available": False, "reason": "cyclictest did not finish"}
    if proc.returncode != 0:
        return {"available": False, "reason": proc.stderr.strip().splitlines()[-1:] or "failed"}
    return {"available": True, "command": " ".join(cmd), **parse_histogram(proc.stdout, interval_us)}


def parse_histogram(text: str, interval_us: int) -> dict:
    counts = np.zeros(HISTOGRAM_US, dtype=np.int64)
    overflows = 0
    maximum = None
    for line in text.splitlines():
        if line.startswith("# Histogram Overflows:"):
            overflows = int(line.split(":")[1].split()[0])
        elif line.startswith("# Max Latencies:"):
            maximum = int(line.split(":")[1].split()[0])
        elif line and not line.startswith("#"):
            parts = line.split()
            if len(parts) >= 2 and parts[0].isdigit():
                bucket = int(parts[0])
                if bucket < HISTOGRAM_US:
                    counts[bucket] = int(parts[1])
    total = int(counts.sum()) + overflows
    cumulative = np.cumsum(counts)

    def percentile(q: float):
        if total == 0:
            return None
        rank = q / 100.0 * total
        index = int(np.searchsorted(cumulative, rank))
        return float(index) if index < HISTOGRAM_US else float(maximum or HISTOGRAM_US)

    return {
        "interval_us": interval_us,
        "samples": total,
        "latency_us": {"p50": percentile(50), "p99": percentile(99), "p999": percentile(99.9), "max": maximum},
        "later_than_period": int(counts[interval_us:].sum()) + overflows,
    }
