"""Which MPC step takes a model update, and when it counts as late."""

from types import SimpleNamespace

from mpc_node.model_intake import ModelIntake


def update(effective_tick):
    return SimpleNamespace(effective_tick=effective_tick)


def test_an_update_on_time_is_taken_by_the_step_at_its_effective_tick():
    intake = ModelIntake()
    assert intake.take(3090) == (None, False)
    u = update(3100)
    intake.offer([u])
    assert intake.take(3100) == (u, False)
    assert intake.take(3110) == (None, False)  # taken once


def test_a_step_without_its_sample_leaves_the_update_to_the_next_step_and_it_is_not_late():
    intake = ModelIntake()
    intake.take(3090)
    u = update(3100)
    intake.offer([u])  # step 310 has no sample: it does not call take
    intake.offer([])
    assert intake.take(3110) == (u, False)


def test_an_update_arriving_after_its_step_went_by_is_taken_and_counted_late():
    intake = ModelIntake()
    intake.take(3090)
    intake.offer([])
    assert intake.take(3100) == (None, False)  # step 310 ran, the update was not there
    u = update(3100)
    intake.offer([u])
    assert intake.take(3110) == (u, True)


def test_the_newest_of_several_due_updates_wins():
    intake = ModelIntake()
    old, new = update(3100), update(3200)
    intake.offer([old, new])
    assert intake.take(3200) == (new, False)
