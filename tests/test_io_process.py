"""The clock task's I/O process (rt_target/runtime/clock_io.py) sends, from the plant's
record columns, the very samples and frames the plant's step produced (what the lockstep
engine hands the MPC and the DMDc), and hands the plant each command at its tick through
the command slots (rt_target/runtime/command_slots.py)."""

import numpy as np

from plant_node.realtime import PlantLog
from plant_node.task import PlantTask
from rt_target.config.scenario import load_scenario
from rt_target.core.rate_transition import MeasurementFrame, RateTransition
from rt_target.core.signals import MpcSample
from rt_target.runtime.records import clock_columns
from rt_target.runtime.shared_columns import SharedColumns


def test_samples_and_frames_read_from_the_columns_equal_the_plants_own():
    scenario = load_scenario().with_run_options("mpc", "high", 7)  # noise: every row differs
    n_ticks = 1250  # frames of a whole DMDc period and of tick 0 alone; past the training start
    task = PlantTask(scenario)
    shared = SharedColumns(clock_columns(PlantTask), n_ticks)
    log = PlantLog(shared.columns)
    mpc = RateTransition(scenario.period_ticks("mpc"))
    dmdc_period = scenario.period_ticks("dmdc")
    frames = MeasurementFrame(dmdc_period, 6)
    state, compared_samples, compared_frames = task.initial_state(), 0, 0
    for k in range(n_ticks):
        command = (0.01 * np.sin(k / 50), -0.02) if k % 10 == 0 and k > 0 else None
        state, record = task.fly(state, command)
        log.add(record)
        if mpc.is_release(k):
            expected = MpcSample(k, record.phase, record.measurement.states, record.command, record.p_com,
                                 record.beta_com)  # fmt: skip
            got = PlantTask.output_from_columns("sample", shared.columns, k, mpc.period_ticks)
            assert got == expected, k  # equal floats: bit for bit
            assert all(type(v) is float for v in (*got.y, *got.applied_command, got.p_com, got.beta_com))
            compared_samples += 1
        frame = frames.push(k, record.measurement)
        if frame is not None:
            got = PlantTask.output_from_columns("frame", shared.columns, k, dmdc_period)
            assert got.tick == k and got.phase == record.phase
            assert got.rows.shape == frame.shape and np.array_equal(got.rows, frame), k
            compared_frames += 1
    assert (compared_samples, compared_frames) == (125, 13)


def test_a_command_is_taken_at_its_effective_tick_only_once_its_slot_is_full(tmp_path):
    from rt_target.runtime.command_slots import CommandSlots

    writer = CommandSlots(tmp_path / "plant.commands", 5, 10, create=True)
    reader = CommandSlots(tmp_path / "plant.commands", 5, 10)
    assert [reader.take(t) for t in (0, 10, 20, 50)] == [None] * 4  # empty slots, and no slot for 0 or 50
    assert writer.write(20, (0.25, -0.5), now_ns=123)
    assert reader.take(20) == (0.25, -0.5) and reader.take(10) is None and reader.take(30) is None
    assert not writer.write(25, (1.0, 1.0), now_ns=1) and not writer.write(60, (1.0, 1.0), now_ns=1)  # no such slot
    assert reader.take(25) is None
    assert reader.written_ns().tolist() == [0, 123, 0, 0, 0]


def test_a_missing_command_is_held_counted_and_never_applied_when_it_lands_late(tmp_path):
    from rt_target.runtime.command_slots import CommandIntake, CommandSlots

    slots = CommandSlots(tmp_path / "plant.commands", 10, 10, create=True)
    intake = CommandIntake(slots, period_ticks=10, needed_from=20)
    assert intake.at(10) == (None, []) and intake.missing == []  # before the control phase: no miss
    slots.write(20, (0.1, 0.2), now_ns=1)
    assert intake.at(20) == ((0.1, 0.2), [])
    assert intake.at(25) == (None, [])  # not an effective tick
    assert intake.at(30) == (None, []) and intake.missing == [30]  # none in its slot: a miss
    slots.write(30, (9.0, 9.0), now_ns=2)  # lands after its tick
    slots.write(40, (0.3, 0.4), now_ns=3)
    assert intake.at(40) == ((0.3, 0.4), [30])  # counted late once, and not applied
    assert intake.at(50) == (None, []) and (intake.missing, intake.late) == ([30, 50], [30])
