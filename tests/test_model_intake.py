"""Which reader step takes a slower task's latest output (the MPC's model update), and when it counts as late."""

from types import SimpleNamespace

from rt_target.core.rate_transition import LatestInput


def update(effective_tick):
    return SimpleNamespace(effective_tick=effective_tick)


def test_an_update_on_time_is_taken_by_the_step_at_its_effective_tick():
    intake = LatestInput()
    assert intake.take(3090) == (None, False)
    u = update(3100)
    intake.offer(u)
    assert intake.take(3100) == (u, False)
    assert intake.take(3110) == (None, False)  # taken once


def test_an_update_is_not_taken_before_its_effective_tick():
    intake = LatestInput()
    u = update(3100)
    intake.offer(u)  # arrived early
    assert intake.take(3090) == (None, False)
    assert intake.pending == (u,)
    assert intake.take(3100) == (u, False)
    assert intake.pending == ()


def test_a_step_without_its_sample_leaves_the_update_to_the_next_step_and_it_is_not_late():
    intake = LatestInput()
    intake.take(3090)
    u = update(3100)
    intake.offer(u)  # step 310 has no sample: it does not call take
    assert intake.take(3110) == (u, False)


def test_an_update_arriving_after_its_step_went_by_is_taken_and_counted_late():
    intake = LatestInput()
    intake.take(3090)
    assert intake.take(3100) == (None, False)  # step 310 ran, the update was not there
    u = update(3100)
    intake.offer(u)
    assert intake.take(3110) == (u, True)


def test_the_newest_of_several_due_updates_wins():
    intake = LatestInput()
    old, new = update(3100), update(3200)
    intake.offer(old)
    intake.offer(new)
    assert intake.take(3200) == (new, False)
    assert intake.take(3210) == (None, False)  # the superseded one is gone too


def test_a_due_update_waits_while_a_newer_one_is_not_yet_due():
    intake = LatestInput()
    due, later = update(3100), update(3200)
    intake.offer(due)
    intake.offer(later)
    assert intake.take(3100) == (due, False)
    assert intake.take(3190) == (None, False)
    assert intake.take(3200) == (later, False)
