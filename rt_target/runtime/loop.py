"""The fixed-rate loop of a real-time task, and the timing it measures.

Releases are absolute: step j is due at t0 + offset + j * period on CLOCK_MONOTONIC,
with one t0 shared by every task of a run, so no error accumulates. Per step we record:
- release latency: wake-up - release (the jitter cyclictest measures);
- TET: end of the step's work - its start (sleep and waits for input excluded);
- input wait: start of work - wake-up, for a task that had to wait for its input;
- a deadline miss: a step that has not finished by its next release;
- where its time went: the thread's CPU time over the work, its context switches
  (voluntary: it blocked, say on a lock; involuntary: something outranked it) and its page
  faults, so a long step tells whether it ran long on the CPU or waited off it.

Overrun policies (what happens after a step that ran past its next release):
- "catch_up": the next step starts at once, late, and steps continue until they are back
  in phase. The plant uses it: every plant tick is 1 ms of simulated time and must run.
- "skip": releases that have already passed entirely are dropped (counted as skipped
  and as misses) and the loop resumes at the current period, keeping its phase, as
  ros2_control's controller manager does. The MPC uses it: a command computed for a
  tick that is already gone is worthless.
"""

from __future__ import annotations

import resource
import time

import numpy as np

from rt_target.runtime.realtime import sleep_until_ns

POLICIES = ("catch_up", "skip")
TIMES = ("release_ns", "wake_ns", "start_ns", "end_ns")
# Per step, for telling why a step ran long (not part of the recorded timing messages).
ACCOUNTING = ("cpu_ns", "voluntary_switches", "involuntary_switches", "page_faults")


class TimingLog:
    """Preallocated per-step timing, cheap to write from a 1 kHz loop."""

    def __init__(self, n_steps: int, period_ns: int, columns: dict[str, np.ndarray] | None = None):
        """`columns`: arrays of n_steps int64 to write the times into (a shared record), else new ones."""
        self.period_ns = period_ns
        columns = columns or {name: np.zeros(n_steps, dtype=np.int64) for name in TIMES}
        self.release_ns, self.wake_ns, self.start_ns, self.end_ns = (columns[name] for name in TIMES)
        self.ran = np.zeros(n_steps, dtype=bool)
        # The thread's CPU time from wake-up to the end of the step; its context switches and
        # page faults from the end of the step before to the end of this one (the sleep is one
        # voluntary switch).
        # Those the recording keeps (records.ACCOUNT_COLUMNS) go into the shared record when it has them.
        self.cpu_ns = columns.get("cpu_ns", np.zeros(n_steps, dtype=np.int64))
        self.voluntary_switches = np.zeros(n_steps, dtype=np.int32)
        self.involuntary_switches = columns.get("involuntary_switches", np.zeros(n_steps, dtype=np.int32))
        self.page_faults = np.zeros(n_steps, dtype=np.int32)
        self.steps_run = 0

    def record(self, step: int, release_ns: int, wake_ns: int, start_ns: int, end_ns: int) -> None:
        self.release_ns[step] = release_ns
        self.wake_ns[step] = wake_ns
        self.start_ns[step] = start_ns
        self.end_ns[step] = end_ns
        self.ran[step] = True
        self.steps_run += 1

    def account(self, step: int, cpu_ns: int, voluntary_switches: int, involuntary_switches: int,
                page_faults: int) -> None:  # fmt: skip
        self.cpu_ns[step] = cpu_ns
        self.voluntary_switches[step] = voluntary_switches
        self.involuntary_switches[step] = involuntary_switches
        self.page_faults[step] = page_faults

    def arrays(self) -> dict[str, np.ndarray]:
        n = int(np.flatnonzero(self.ran)[-1]) + 1 if self.ran.any() else 0
        return {
            "release_ns": self.release_ns[:n],
            "wake_ns": self.wake_ns[:n],
            "start_ns": self.start_ns[:n],
            "end_ns": self.end_ns[:n],
            "ran": self.ran[:n],
            "period_ns": np.int64(self.period_ns),
            **{name: getattr(self, name)[:n] for name in ACCOUNTING},
        }


def timing_stats(release_ns, wake_ns, start_ns, end_ns, ran, period_ns) -> dict:
    """Per-task figures from a timing log (microseconds)."""
    ran = np.asarray(ran, dtype=bool)
    tet_us = (end_ns[ran] - start_ns[ran]) / 1e3
    latency_us = (wake_ns[ran] - release_ns[ran]) / 1e3
    wait_us = (start_ns[ran] - wake_ns[ran]) / 1e3
    late = end_ns[ran] > release_ns[ran] + period_ns
    skipped = int(np.count_nonzero(~ran))
    missed_steps = np.flatnonzero(~ran | (end_ns > release_ns + period_ns))
    late_wakes = np.flatnonzero(ran & (wake_ns - release_ns > period_ns))

    def pct(values):
        if values.size == 0:
            return {"min": None, "p50": None, "p99": None, "p999": None, "max": None}
        q = np.percentile(values, [50, 99, 99.9])
        return {"min": float(values.min()), "p50": float(q[0]), "p99": float(q[1]), "p999": float(q[2]), "max": float(values.max())}

    return {
        "rate_hz": 1e9 / period_ns,
        "steps": int(ran.sum()),
        "skipped": skipped,
        "misses": int(late.sum()) + skipped,
        "tet_us": pct(tet_us),
        "latency_us": pct(latency_us),
        "input_wait_us": pct(wait_us),
        "tet_over_period_max": float(tet_us.max() * 1e3 / period_ns) if tet_us.size else None,
        "miss_steps": [int(i) for i in np.flatnonzero(ran)[late][:1000]],
        # Comparable with cyclictest: wake-ups later than a period, and episodes (misses
        # or late wake-ups in consecutive steps count once: one stall, several periods).
        "miss_episodes": episodes(missed_steps),
        "late_wakeups": int(late_wakes.size),
        "late_wakeup_episodes": episodes(late_wakes),
    }


def missed_steps(release_ns, end_ns, ran, period_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(the steps that missed: skipped, or ended after their next release; every step's
    release, a skipped one's, which logs none, derived: releases are t0 + k * period)."""
    release_ns, end_ns, ran = np.asarray(release_ns), np.asarray(end_ns), np.asarray(ran, dtype=bool)
    if ran.any():
        first_ran = int(np.argmax(ran))
        release_ns = release_ns[first_ran] + (np.arange(ran.size) - first_ran) * period_ns
    return np.flatnonzero(~ran | (end_ns > release_ns + period_ns)), release_ns


def episode_firsts(steps: np.ndarray) -> np.ndarray:
    """The first of each run of consecutive step indices in a sorted array."""
    steps = np.asarray(steps)
    return steps[np.r_[True, np.diff(steps) > 1]] if steps.size else steps


def episodes(steps: np.ndarray) -> int:
    """Runs of consecutive step indices in a sorted array."""
    steps = np.asarray(steps)
    return int(steps.size and 1 + np.count_nonzero(np.diff(steps) > 1))


def _thread_counts() -> tuple[int, int, int]:
    """This thread's (voluntary switches, involuntary switches, page faults) so far (0.35 us here)."""
    usage = resource.getrusage(resource.RUSAGE_THREAD)
    return usage.ru_nvcsw, usage.ru_nivcsw, usage.ru_minflt + usage.ru_majflt


class FixedRateLoop:
    def __init__(self, t0_ns: int, period_ns: int, n_steps: int, *, offset_ns: int = 0,
                 spin_ns: int = 0, policy: str = "catch_up", timing_columns: dict | None = None,
                 rehearse_ns: int = 0, rehearsal=None):  # fmt: skip
        if policy not in POLICIES:
            raise ValueError(f"overrun policy {policy!r}: must be one of {', '.join(POLICIES)}")
        self.t0_ns = t0_ns + offset_ns
        self.period_ns = period_ns
        self.n_steps = n_steps
        self.spin_ns = spin_ns
        # A step run `rehearse_ns` before each release (from the second on), its result the
        # caller's to drop: paced at 100 Hz on a shared VM, the MPC's step found its caches
        # cold and cost 5x what it does back to back (tools/mpc_step_cost.py --paced 10).
        self.rehearse_ns = rehearse_ns
        self.rehearsal = rehearsal
        self.rehearsals = 0  # run before their release
        self.rehearsals_late = 0  # still running at their release: the step after started late for it
        self.policy = policy
        self.log = TimingLog(n_steps, period_ns, timing_columns)
        self.stop_requested = False
        self._cpu_at_wake_ns = 0
        self._counts = _thread_counts()  # at the end of the step before; the loop runs in the thread that built it

    def release_of(self, step: int) -> int:
        return self.t0_ns + step * self.period_ns

    def wait_for(self, step: int) -> int:
        """Sleep until the release of `step`; returns the actual start time (ns)."""
        release = self.release_of(step)
        now = time.monotonic_ns()
        if self.rehearsal is not None and step > 0 and now < release:
            if now < release - self.rehearse_ns:
                sleep_until_ns(release - self.rehearse_ns)
            self.rehearsal()
            self.rehearsals += 1
            now = time.monotonic_ns()
            self.rehearsals_late += now >= release
        if now < release - self.spin_ns:
            sleep_until_ns(release - self.spin_ns)
        now = time.monotonic_ns()
        while now < release:  # the spin tail: wake-up from sleep is too coarse for 1 kHz
            now = time.monotonic_ns()
        return now

    def steps(self):
        """Yield (step, release_ns, wake_ns) until n_steps ran or stop was requested.
        The caller calls `finished(step, wake_ns)` after each step's work."""
        step = 0
        while step < self.n_steps and not self.stop_requested:
            start = self.wait_for(step)
            self._cpu_at_wake_ns = time.thread_time_ns()
            yield step, self.release_of(step), start
            step += 1
            if self.policy == "skip":
                now = time.monotonic_ns()
                current = (now - self.t0_ns) // self.period_ns
                if current > step:
                    step = min(int(current), self.n_steps)

    def finished(self, step: int, wake_ns: int, work_start_ns: int | None = None) -> int:
        """Record the step; `work_start_ns` is when its work began if it first waited for input."""
        end = time.monotonic_ns()
        cpu_ns = time.thread_time_ns() - self._cpu_at_wake_ns
        before, now = self._counts, _thread_counts()
        self._counts = now
        self.log.record(step, self.release_of(step), wake_ns, wake_ns if work_start_ns is None else work_start_ns, end)
        # Spelled out: a generator over the three costs 0.5 us a step, this 0.07.
        self.log.account(step, cpu_ns, now[0] - before[0], now[1] - before[1], now[2] - before[2])
        return end
