"""The plant's outbox sends, from the plant's record columns, the very samples and frames
the plant's step produced: what the lockstep simulator hands the MPC and the DMDc."""

import numpy as np

from plant_node.node import PlantLog
from plant_node.outbox import frame_of, sample_of
from plant_node.task import PlantTask
from rt_target.rate_transition import MeasurementFrame, RateTransition
from rt_target.recording.shared_columns import SharedColumns
from rt_target.scenario import load_scenario
from rt_target.signals import MpcSample


def test_samples_and_frames_read_from_the_columns_equal_the_plants_own():
    scenario = load_scenario().with_run_options("mpc", "high", 7)  # noise: every row differs
    n_ticks = 1250  # frames of a whole DMDc period and of tick 0 alone; past the training start
    task = PlantTask(scenario)
    shared = SharedColumns("plant", n_ticks)
    log = PlantLog(shared.columns)
    mpc = RateTransition(scenario.mpc_period_ticks)
    frames = MeasurementFrame(scenario.dmdc_period_ticks, 6)
    state, compared_samples, compared_frames = task.initial_state(), 0, 0
    for k in range(n_ticks):
        command = (0.01 * np.sin(k / 50), -0.02) if k % 10 == 0 and k > 0 else None
        state, record = task.step(state, command)
        log.add(record)
        if mpc.is_release(k):
            expected = MpcSample(k, record.phase, record.measurement.states, record.command, record.p_com,
                                 record.beta_com)  # fmt: skip
            got = sample_of(shared.columns, k)
            assert got == expected, k  # equal floats: bit for bit
            assert all(type(v) is float for v in (*got.y, *got.applied_command, got.p_com, got.beta_com))
            compared_samples += 1
        frame = frames.push(k, record.measurement)
        if frame is not None:
            got = frame_of(shared.columns, k, scenario.dmdc_period_ticks)
            assert got.tick == k and got.phase == record.phase
            assert got.rows.shape == frame.shape and np.array_equal(got.rows, frame), k
            compared_frames += 1
    assert (compared_samples, compared_frames) == (125, 13)
