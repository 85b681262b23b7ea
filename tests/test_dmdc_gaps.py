"""The DMDc survives lost frames: it drops the pairs a gap touches, identifies from the rest,
reports what it dropped, and refuses only when too few remain."""

from dataclasses import replace

import numpy as np
import pytest

from dmdc_node.replay import frames
from dmdc_node.task import DmdcTask
from rt_target.config.scenario import load_scenario
from rt_target.core.signals import DmdcFrame


@pytest.fixture(scope="module")
def rows():
    from plant_node.open_loop import open_loop_rows

    return open_loop_rows(load_scenario())


def identify(scenario, rows, lose=(), corrupt=()):
    task = DmdcTask(scenario)
    state = task.initial_state()
    for frame in frames(rows, task.period_ticks):
        if frame.tick in lose:
            continue
        if frame.tick in corrupt:
            bad = frame.rows.copy()
            bad[3, 1] = np.nan
            frame = DmdcFrame(frame.tick, frame.phase, bad)
        state, _ = task.take_frame(state, frame)
    return task, task.report(state)


@pytest.mark.parametrize("regression", ["least_squares", "instrumental_variables"])
def test_one_lost_frame_drops_the_pairs_it_touches_and_the_model_barely_moves(rows, regression):
    scenario = load_scenario()
    scenario = scenario.with_config("dmdc", replace(scenario.config_of("dmdc"), regression=regression))
    _, whole = identify(scenario, rows)
    task, gapped = identify(scenario, rows, lose={12_000})
    assert "error" not in gapped, gapped.get("error")
    data = gapped["data"]
    assert data["lost_frames"] == 1 and data["refused_frames"] == 0
    # The lost interval and the next one (its start row was in the lost frame), then those the
    # conditioning filters' settling after their restart covers: 6 snapshots, so 7 pairs.
    settle_intervals = -(-(1 + task.settle_ticks) // task.period_ticks) - 1
    assert settle_intervals == 4
    assert data["training_pairs_dropped"] == 2 + settle_intervals + 1
    assert whole["data"]["training_pairs_dropped"] == 0
    for mode in ("dutch_roll", "roll"):
        assert abs(gapped["mode_error_pct"][mode] - whole["mode_error_pct"][mode]) < 1.0
    assert "data were lost" in gapped["validation_note"]


def test_a_frame_with_a_non_finite_value_is_a_gap_too(rows):
    _, report = identify(load_scenario(), rows, corrupt={8_000})
    assert "error" not in report
    assert report["data"]["refused_frames"] == 1 and "non-finite" in report["data"]["first_problem"]


def test_it_refuses_only_when_too_few_pairs_remain(rows):
    scenario = load_scenario()
    # every other frame lost: no two consecutive intervals survive the filters' settling
    lose = set(range(0, scenario.training_end_tick + 1, 2 * scenario.period_ticks("dmdc")))
    _, report = identify(scenario, rows, lose=lose)
    assert report["error"].startswith("no model published")
    assert "lost" in report["error"] and report["data"]["lost_frames"] == len(lose) - 1 + 1


def test_lost_frames_after_discovery_do_not_stop_the_adaptive_model(rows):
    scenario = load_scenario()
    scenario = scenario.with_config("dmdc", replace(scenario.config_of("dmdc"), adaptive=True))
    task = DmdcTask(scenario)
    state = task.initial_state()
    published = []
    for frame in frames(rows, task.period_ticks):
        if frame.tick in (30_000, 41_000):
            continue
        state, update = task.take_frame(state, frame)
        if update is not None:
            published.append(update.effective_tick)
    assert len(published) >= 20 and published[-1] > 45_000  # kept republishing across both gaps
    assert state.lost_frames == 2
