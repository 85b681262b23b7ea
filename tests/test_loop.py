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
    # The long step is the first from step 3 on that runs: a loaded machine may have made the
    # loop skip step 3 itself, and what must hold is judged from the log, not from a schedule.
    long = []

    def work_s(step):  # asked twice a step (run_loop): the same answer both times
        if step >= 3 and not long:
            long.append(step)
        return 0.007 if long and step == long[0] else 0.0

    loop = run_loop("skip", work_s)
    log = loop.log.arrays()
    period, t0 = loop.period_ns, loop.t0_ns
    (first,) = long
    # Every release whose period passed while the long step ran is dropped; the loop goes on
    # with the release in progress when it ended.
    in_progress = (int(log["end_ns"][first]) - t0) // period
    passed = np.arange(first + 1, min(in_progress, 20))
    assert passed.size >= 2  # 7 ms of work in 2 ms periods
    assert not log["ran"][passed].any()
    stats = timing_stats(log["release_ns"], log["wake_ns"], log["start_ns"], log["end_ns"], log["ran"], loop.period_ns)
    assert stats["skipped"] >= passed.size and stats["misses"] >= stats["skipped"]
    ran = np.flatnonzero(log["ran"])
    # Phase kept: every step that ran was released at t0 + k * period and woke no earlier.
    np.testing.assert_array_equal(log["release_ns"][ran], t0 + ran * period)
    assert np.all(log["wake_ns"][ran] >= log["release_ns"][ran])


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
    rehearsed = []  # (the step it rehearses for, when it started)
    upcoming = [0]  # the step whose release the loop waits for next

    def rehearsal():
        rehearsed.append((upcoming[0], time.monotonic_ns()))
        if len(rehearsed) == 5:
            time.sleep(0.002)  # runs past its release: counted, the step after starts late

    loop = FixedRateLoop(t0, period_ns, n, policy="catch_up", rehearse_ns=lead_ns, rehearsal=rehearsal)
    wakes = []
    for step, release, wake in loop.steps():
        wakes.append(wake)
        loop.finished(step, wake)
        upcoming[0] = step + 1
    releases = loop.t0_ns + np.arange(n) * period_ns
    # A loaded machine may wake the loop after a release (that step has no rehearsal) or
    # after its lead (that rehearsal starts late): what must hold is read from the record.
    steps = np.array([s for s, _ in rehearsed])
    started = np.array([t for _, t in rehearsed])
    assert loop.rehearsals == len(rehearsed) >= 5 and len(set(steps.tolist())) == steps.size
    assert np.all(steps >= 1)  # never before the first release
    assert np.all(started >= releases[steps] - lead_ns)  # never before its lead
    late_step = int(steps[4])  # its rehearsal slept past the release
    started_late = int(np.count_nonzero(started >= releases[steps]))
    assert loop.rehearsals_late >= max(1, started_late + (started[4] < releases[late_step]))
    assert loop.rehearsals_late <= loop.rehearsals
    assert wakes[late_step] > releases[late_step] + 300_000 and np.all(np.asarray(wakes) >= releases)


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
