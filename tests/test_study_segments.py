"""The segmented lockstep the study runs on: resumed or replayed, it equals the lockstep."""

from pathlib import Path

import numpy as np
import pytest

from dmdc_node.task import DmdcTask
from mpc_node.task import MpcTask
from plant_node.task import PlantTask
from rt_target.sim.lockstep import simulate
from rt_target.config.scenario import load_scenario
from rt_target.sim.segments import SegmentedLockstep, build_trace, with_plant_state

SHORT = Path(__file__).parent / "scenarios" / "short.toml"


@pytest.fixture(scope="module")
def short_medium():
    return load_scenario(SHORT).with_run_options(noise_case="medium", seed=3)


def tasks(scenario, controller):
    if controller == "classic":
        return SegmentedLockstep(scenario, PlantTask(scenario, "classic"))
    return SegmentedLockstep(scenario, PlantTask(scenario, "mpc"), DmdcTask(scenario), MpcTask(scenario))


@pytest.mark.parametrize("controller", ["mpc", "classic"])
def test_segments_with_a_checkpoint_between_equal_one_lockstep_run(short_medium, controller):
    reference = simulate(short_medium, controller)
    run = tasks(short_medium, controller)
    first = run.advance(run.start(), 3_517)  # mid-frame, mid-MPC-period
    second = run.advance(first.checkpoint, short_medium.total_ticks)
    trace = build_trace(short_medium.plant_dt_s, first.records, second.records)
    np.testing.assert_array_equal(trace.plant_state, reference.trace.plant_state)
    np.testing.assert_array_equal(trace.command, reference.trace.command)
    assert [c.command for c in second.checkpoint.mpc_commands] == [c.command for c in reference.mpc_commands]


def test_a_replayed_prefix_then_the_control_phase_equals_one_lockstep_run(short_medium):
    """The study's shortcut: the open-loop plant once, each method's tasks replay it."""
    reference = simulate(short_medium, "mpc")
    start = short_medium.control_start_tick - short_medium.mpc_period_ticks
    plant_only = SegmentedLockstep(short_medium, PlantTask(short_medium, "classic"))
    prefix = plant_only.advance(plant_only.start(), start)
    run = tasks(short_medium, "mpc")
    replayed = run.advance(run.start(), start, replay=prefix.records)
    assert replayed.checkpoint.plant is None
    resumed = with_plant_state(replayed.checkpoint, prefix.checkpoint.plant)
    first = run.advance(resumed, short_medium.total_ticks)
    again = run.advance(resumed, short_medium.total_ticks)  # a checkpoint resumes any number of times
    for segment in (first, again):
        trace = build_trace(short_medium.plant_dt_s, prefix.records, segment.records)
        np.testing.assert_array_equal(trace.plant_state, reference.trace.plant_state)
    assert run.dmdc_task.report(first.checkpoint.dmdc)["mode_error_pct"] == reference.identification["mode_error_pct"]


def test_a_replay_into_the_control_phase_is_refused(short_medium):
    run = tasks(short_medium, "mpc")
    with pytest.raises(ValueError, match="valid only before the control phase"):
        run.advance(run.start(), short_medium.control_start_tick + 1, replay=[])


def test_watch_stops_a_segment_early(short_medium):
    run = tasks(short_medium, "classic")
    segment = run.advance(run.start(), short_medium.total_ticks, watch=lambda r: "late" if r.tick >= 1_000 else None)
    assert segment.stopped_early == "late" and segment.checkpoint.tick == 1_001
