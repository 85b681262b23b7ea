"""The engine in segments, as the study runs it: resumed or replayed, it equals one lockstep run."""

from pathlib import Path

import numpy as np
import pytest

from rt_target.config.scenario import load_scenario
from rt_target.sim.engine import Engine, simulate

SHORT = Path(__file__).parent / "scenarios" / "short.toml"


@pytest.fixture(scope="module")
def short_medium():
    return load_scenario(SHORT).with_run_options(noise_case="medium", seed=3)


def engine(scenario, controller, batch_clock=True):
    """The classical law alone (the plant only), or the graph's MPC and DMDc flying it; the
    plant in batches of compiled ticks where built, or tick by tick."""
    return Engine(scenario.with_run_options(controller=controller), batch_clock=batch_clock)


def test_the_classic_engine_runs_the_plant_alone_and_the_mpc_one_all_three(short_medium):
    assert set(engine(short_medium, "classic").tasks) == {"plant"}
    assert set(engine(short_medium, "mpc").tasks) == {"plant", "mpc", "dmdc"}


@pytest.mark.parametrize("batch_clock", [True, False])
@pytest.mark.parametrize("controller", ["mpc", "classic"])
def test_segments_with_a_checkpoint_between_equal_one_lockstep_run(short_medium, controller, batch_clock):
    reference = simulate(short_medium, controller, batch_clock=False)
    run = engine(short_medium, controller, batch_clock)
    first = run.advance(run.start(), 3_517)  # mid-frame, mid-MPC-period
    second = run.advance(first.checkpoint, short_medium.total_ticks)
    result = run.result(second.checkpoint, first.records + second.records, 0.0)
    np.testing.assert_array_equal(result.trace.plant_state, reference.trace.plant_state)
    np.testing.assert_array_equal(result.trace.command, reference.trace.command)
    assert [c.command for c in result.commands] == [c.command for c in reference.commands]
    assert (len(result.commands) > 0) == (controller == "mpc")


@pytest.mark.parametrize("prefix_batched, run_batched", [(True, True), (False, False), (True, False), (False, True)])
def test_a_replayed_prefix_then_the_control_phase_equals_one_lockstep_run(short_medium, prefix_batched, run_batched):
    """The study's shortcut: the open-loop plant once, each method's tasks replay it (the
    rows of its batches, or its records)."""
    reference = simulate(short_medium, "mpc", batch_clock=False)
    start = short_medium.control_start_tick - short_medium.period_ticks("mpc")
    plant_only = engine(short_medium, "classic", prefix_batched)
    prefix = plant_only.advance(plant_only.start(), start)
    run = engine(short_medium, "mpc", run_batched)
    replayed = run.advance(run.start(), start, replay=prefix.records)
    assert replayed.checkpoint.states["plant"] is None
    resumed = replayed.checkpoint.with_states(plant=prefix.checkpoint.states["plant"])
    first = run.advance(resumed, short_medium.total_ticks)
    again = run.advance(resumed, short_medium.total_ticks)  # a checkpoint resumes any number of times
    for segment in (first, again):
        trace = run.clock.trace(list(prefix.records) + list(segment.records))
        np.testing.assert_array_equal(trace.plant_state, reference.trace.plant_state)
        assert trace.command.tobytes() == reference.trace.command.tobytes()
    dmdc = run.tasks["dmdc"]
    assert dmdc.report(first.checkpoint.states["dmdc"])["mode_error_pct"] == reference.identification["mode_error_pct"]


def test_a_replay_into_the_control_phase_is_refused(short_medium):
    run = engine(short_medium, "mpc")
    with pytest.raises(ValueError, match="valid only before the control phase"):
        run.advance(run.start(), short_medium.control_start_tick + 1, replay=[])


@pytest.mark.parametrize("batch_clock", [True, False])
def test_watch_stops_a_segment_early(short_medium, batch_clock):
    run = engine(short_medium, "classic", batch_clock)
    segment = run.advance(run.start(), short_medium.total_ticks, watch=lambda r: "late" if r.tick >= 1_000 else None)
    assert segment.stopped_early == "late" and segment.checkpoint.tick == 1_001 and len(segment.records) == 1_001
