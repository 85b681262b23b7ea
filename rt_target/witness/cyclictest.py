"""cyclictest (Debian package rt-tests) on a CPU: the wake-up latency floor this machine
gives a C program, to set beside our own loops' figures.

Run verbose (`-v`: every wake-up's latency), so that its figures come from the same
computation as ours: percentiles, wake-ups later than one period, and episodes (late
wake-ups in a row count once: one stall of the machine, several periods long).
"""

from __future__ import annotations

import shutil
import signal
import subprocess

import numpy as np

from rt_target.runtime.loop import episodes, missed_steps
from rt_target.runtime.realtime import dies_with_us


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


class CyclictestBeside:
    """cyclictest on one CPU for the whole run, one priority step above all of ours there.

    Higher priority so that it sees only what the machine does to that CPU (a vCPU stall,
    an interrupt storm) and never our threads: a long step of ours cannot delay it. Each
    wake-up later than `spike_us` is kept with its CLOCK_MONOTONIC time (`--spike`), so
    every miss can be set beside what cyclictest suffered at the same moment. It costs
    the tasks a few microseconds of preemption per millisecond.

    It keeps wake-ups from `spike_us` (100 us) late, finer than the stall that excuses a
    miss (STALL_US), so that each miss left ours can be shown beside the nearest smaller
    delay the machine caused too.
    """

    def __init__(self, cpu: int, priority: int, interval_us: int = 200, spike_us: int = 100,
                 phase_us: int | None = None):  # fmt: skip
        """`phase_us`: wake at that offset past each whole second (and so past each whole
        multiple of the interval, where it divides a second); None: whenever it started."""
        self.cpu, self.priority, self.interval_us, self.spike_us = cpu, priority, interval_us, spike_us
        self.phase_us = phase_us
        self.process: subprocess.Popen | None = None
        self.reason: str | None = None
        self.command: str | None = None

    def start(self) -> None:
        exe = shutil.which("cyclictest")
        if exe is None:
            self.reason = "cyclictest not found (apt-get install rt-tests)"
            return
        cmd = [exe, "-m", "-q", "-p", str(self.priority), "-i", str(self.interval_us), "-a", str(self.cpu),
               "-t", "1", f"--spike={self.spike_us}", "--spike-nodes=1000000"]  # fmt: skip
        if self.phase_us is not None:
            cmd.append(f"--secaligned={self.phase_us}")
        self.command = " ".join(cmd)
        # SIGINT if we die: cyclictest then exits as it does when stopped (never left running).
        self.process = subprocess.Popen(dies_with_us(cmd, "INT"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True)  # fmt: skip

    def stop(self) -> dict:
        """Stop it (SIGINT: cyclictest then prints its spikes) and return what it saw."""
        if self.process is None:
            return {"available": False, "reason": self.reason or "not started"}
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            out, err = self.process.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            out, err = self.process.communicate()
        samples, max_us = parse_quiet_summary(out)
        if samples is None:
            reason = (err.strip().splitlines() or [f"exit status {self.process.returncode}"])[-1]
            return {"available": False, "reason": reason, "command": self.command}
        spikes = parse_spikes(out)
        return {
            "available": True, "command": self.command, "priority": self.priority, "interval_us": self.interval_us,
            "phase_us": self.phase_us,
            "spike_us": self.spike_us, "samples": samples, "max_us": max_us,
            "spike_end_ns": spikes[:, 0].tolist(), "spike_latency_us": spikes[:, 1].tolist(),
        }  # fmt: skip


def parse_spikes(text: str) -> np.ndarray:
    """(CLOCK_MONOTONIC wake-up time in ns, latency in us) of each `T: 0 Spike: L: TS: t_us` line."""
    rows = []
    for line in text.splitlines():
        if "Spike:" in line and "TS:" in line:
            latency = line.split("Spike:")[1].split(":")[0]
            rows.append((int(line.split("TS:")[1]) * 1000, int(latency)))
    return np.asarray(rows, dtype=np.int64).reshape(-1, 2)


def parse_quiet_summary(text: str) -> tuple[int | None, float | None]:
    """Cycles and max latency from the `T: 0 (pid) P:.. I:.. C: n Min: .. Max: m` line."""
    for line in text.splitlines():
        if " C:" in line and "Max:" in line:
            cycles = int(line.split(" C:")[1].split()[0])
            return cycles, float(line.split("Max:")[1].split()[0])
    return None, None


# A wake-up of cyclictest this late is a stall of the machine, the bar for calling a miss at
# the same time the machine's: the one every soak so far was judged by, kept so they compare.
STALL_US = 200


def attribute_misses(release_ns, end_ns, ran, period_ns: int, beside: dict, stall_us: int = STALL_US) -> dict:
    """Set each miss episode of a task beside cyclictest's stalls on the task's CPU.

    A miss episode (consecutive missed steps) spans from its first step's release to its
    last step's end. cyclictest, waking every `interval_us`, reports a stall that covers
    one of its wake-ups as a wake-up late by L >= `stall_us` at time t: the CPU was taken
    from at most one interval before t - L until t. An episode that overlaps such a window
    is the machine's; one that overlaps none is ours to remove, and its time is listed.
    `chance_of_a_false_excuse` says how often a miss would be the machine's by coincidence.
    """
    missed, release_ns = missed_steps(release_ns, end_ns, ran, period_ns)
    end_ns = np.asarray(end_ns)
    runs = np.split(missed, np.flatnonzero(np.diff(missed) > 1) + 1) if missed.size else []
    latency_us = np.asarray(beside["spike_latency_us"], dtype=np.int64)
    stall_end = np.asarray(beside["spike_end_ns"], dtype=np.int64)
    stalls = latency_us >= stall_us  # the witness keeps smaller delays too
    latency_us, stall_end = latency_us[stalls], stall_end[stalls]
    stall_start = stall_end - (latency_us + int(beside["interval_us"])) * 1000
    order = np.argsort(stall_end)
    stall_start, stall_end, latency_us = stall_start[order], stall_end[order], latency_us[order]
    # Earliest start among the stalls ending at or after each one: an episode overlaps a
    # stall iff some stall ending after the episode began started before it finished.
    earliest_start_after = np.minimum.accumulate(stall_start[::-1])[::-1]
    ours, ours_first_steps = [], []
    for steps in runs:
        first, last = steps[0], steps[-1]
        begin, finish = release_ns[first], max(end_ns[last], release_ns[last] + period_ns)
        i = np.searchsorted(stall_end, begin)
        if i == stall_end.size or earliest_start_after[i] > finish:
            ours.append(round(float(first * period_ns / 1e9), 3))
            ours_first_steps.append(int(first))
    if release_ns.size:
        during = (stall_end >= release_ns[0]) & (stall_end <= release_ns[-1] + period_ns)
        span_ns = release_ns[-1] + period_ns - release_ns[0]
    else:
        during = np.zeros(stall_end.size, dtype=bool)
        span_ns = 0
    # How often a one-period miss would be credited to the machine by coincidence alone:
    # the share of the loop's time within one period before a stall window's end.
    covered = _union_length(stall_start[during] - period_ns, stall_end[during])
    return {
        "miss_episodes": len(runs),
        "machine": len(runs) - len(ours),
        "ours": len(ours),
        "ours_at_s": ours[:1000],
        "ours_first_steps": ours_first_steps[:1000],
        "stall_us": stall_us,
        "cyclictest_spikes": int(np.count_nonzero(during)),
        "cyclictest_later_than_1ms": int(np.count_nonzero(during & (latency_us > 1000))),
        "chance_of_a_false_excuse": round(covered / span_ns, 4) if span_ns else None,
    }


def _union_length(starts: np.ndarray, ends: np.ndarray) -> int:
    """Total length covered by intervals [start, end] that may overlap."""
    order = np.argsort(starts)
    total, reach = 0, None
    for start, end in zip(starts[order].tolist(), ends[order].tolist()):
        if reach is None or start > reach:
            total += end - start
            reach = end
        elif end > reach:
            total += end - reach
            reach = end
    return total
