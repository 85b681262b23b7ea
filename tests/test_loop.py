import time

import numpy as np
import pytest

from rt_target.runtime.loop import FixedRateLoop, timing_stats
from rt_target.runtime.mailbox import Mailbox


def run_loop(policy, work_s, n=20, period_ns=2_000_000):
    t0 = time.monotonic_ns() + 5_000_000
    loop = FixedRateLoop(t0, period_ns, n, spin_ns=200_000, policy=policy)
    for step, release, wake in loop.steps():
        if work_s(step):
            time.sleep(work_s(step))
        loop.finished(step, wake)
    return loop


def test_releases_are_absolute_and_do_not_drift():
    loop = run_loop("catch_up", lambda step: 0.0002, n=50)
    log = loop.log.arrays()
    expected = loop.t0_ns + np.arange(50) * loop.period_ns
    np.testing.assert_array_equal(log["release_ns"], expected)
    assert np.all(log["wake_ns"] >= log["release_ns"])  # never early


def test_catch_up_runs_every_step_and_counts_the_overrun():
    loop = run_loop("catch_up", lambda step: 0.007 if step == 3 else 0.0)
    log = loop.log.arrays()
    assert log["ran"].all() and loop.log.steps_run == 20
    stats = timing_stats(log["release_ns"], log["wake_ns"], log["start_ns"], log["end_ns"], log["ran"], loop.period_ns)
    assert 3 in stats["miss_steps"] and stats["misses"] >= 1 and stats["skipped"] == 0


def test_skip_drops_the_releases_that_passed_and_keeps_phase():
    loop = run_loop("skip", lambda step: 0.007 if step == 3 else 0.0)
    log = loop.log.arrays()
    assert not log["ran"][4:6].all()  # releases passed during the long step were skipped
    stats = timing_stats(log["release_ns"], log["wake_ns"], log["start_ns"], log["end_ns"], log["ran"], loop.period_ns)
    assert stats["skipped"] >= 2 and stats["misses"] >= stats["skipped"]
    ran = np.flatnonzero(log["ran"])
    assert ran[-1] == 19  # it still reaches the last step in phase


def _cpu_and_blocked_steps() -> list[str]:
    """One loop whose step 1 burns 2 ms of its thread's CPU time and step 2 sleeps 2 ms; what
    its log got wrong. The burn is counted in CPU time, not wall time, so that a machine that
    takes the CPU from it meanwhile (a loaded one) does not make it burn less; the period
    (20 ms) leaves room for it to take longer without overrunning into step 2's release."""

    def work(step):
        if step == 1:  # on the CPU for 2 ms of its own time
            end = time.thread_time_ns() + 2_000_000
            while time.thread_time_ns() < end:
                pass
        elif step == 2:  # off it for 2 ms, blocked
            time.sleep(0.002)

    t0 = time.monotonic_ns() + 5_000_000
    loop = FixedRateLoop(t0, 20_000_000, 4, spin_ns=200_000)
    for step, _release, wake in loop.steps():
        work(step)
        loop.finished(step, wake)
    log = loop.log.arrays()
    tet_ns = log["end_ns"] - log["start_ns"]
    wrong = []
    if not (log["cpu_ns"][1] >= 2_000_000 and tet_ns[1] >= log["cpu_ns"][1]):
        wrong.append(f"step 1: cpu {log['cpu_ns'][1]} ns of TET {tet_ns[1]} ns")
    if not (log["cpu_ns"][2] < 0.25 * tet_ns[2] and tet_ns[2] >= 2_000_000):
        wrong.append(f"step 2: cpu {log['cpu_ns'][2]} ns of TET {tet_ns[2]} ns")
    # Every step sleeps until its release (one voluntary switch); step 2 also slept in its work.
    switches = log["voluntary_switches"]
    if not (switches[2] >= 2 and switches[2] > switches[1]):
        wrong.append(f"voluntary switches: step 1 {switches[1]}, step 2 {switches[2]}")
    return wrong


def test_each_step_says_whether_it_ran_on_the_cpu_or_waited_off_it():
    # A busy machine can take the CPU from the burning step, so it gets three tries; a log
    # that mixed up CPU and waiting would be wrong in all three.
    attempts = [_cpu_and_blocked_steps() for _ in range(3)]
    assert any(not wrong for wrong in attempts), attempts


def test_a_rehearsal_runs_its_lead_before_each_release_but_the_first_and_is_counted_when_late():
    period_ns, lead_ns, n = 4_000_000, 1_500_000, 12
    t0 = time.monotonic_ns() + 5_000_000
    times = []

    def rehearsal():
        times.append(time.monotonic_ns())
        if len(times) == 5:
            time.sleep(0.002)  # runs past its release: counted, the step after starts late

    loop = FixedRateLoop(t0, period_ns, n, policy="catch_up", rehearse_ns=lead_ns, rehearsal=rehearsal)
    wakes = []
    for step, release, wake in loop.steps():
        wakes.append(wake)
        loop.finished(step, wake)
    releases = loop.t0_ns + np.arange(n) * period_ns
    assert loop.rehearsals == len(times) == n - 1 and loop.rehearsals_late == 1
    started = np.asarray(times)
    assert np.all(started >= releases[1:] - lead_ns)  # never before its lead
    assert np.all(started < releases[1:])
    assert wakes[5] > releases[5] + 300_000 and np.all(np.asarray(wakes) >= releases)


def test_unknown_policy_is_named():
    with pytest.raises(ValueError, match="'drop'"):
        FixedRateLoop(0, 1, 1, policy="drop")


class FakeSubscriber:
    def __init__(self, messages):
        self.messages = list(messages)

    def try_recv(self):
        return self.messages.pop(0) if self.messages else None


class Tagged:
    def __init__(self, tick):
        self.tick = tick


def test_mailbox_takes_the_wanted_tick_drops_stale_and_keeps_newer():
    box = Mailbox(FakeSubscriber([Tagged(10), Tagged(20), Tagged(30)]), lambda sample, kind: sample, 0)
    got = box.take(20, time.monotonic_ns())
    assert got.tick == 20 and box.stale == 1
    assert box.take(30, time.monotonic_ns()).tick == 30
    assert box.take(40, time.monotonic_ns() + 1_000_000) is None  # waited until its deadline
