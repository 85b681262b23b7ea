"""The compiled plant tick (plant_node/compiled_tick.py) flies what PlantTask.fly flies, bit for bit.

The real-time plant and the lockstep engine run the compiled tick where it is built, and
PlantTask.step is its definition: every row either writes must be the same bytes (a -0.0
where Python has 0.0 counts as a difference), or a run would depend on which code flew it.
"""

import dataclasses
import random

import numpy as np
import pytest

from plant_node import compiled_tick as compiled_tick_module
from plant_node.compiled_tick import COLUMNS, compiled_tick_for
from plant_node.plant import Plant
from plant_node.realtime import PlantLog
from plant_node.task import ActuatorInputOffset, PlantTask
from rt_target.config.scenario import load_scenario
from rt_target.runtime.records import clock_columns
from rt_target.runtime.shared_columns import SharedColumns

pytestmark = pytest.mark.skipif(compiled_tick_module.CompiledTick is None, reason="compiled plant tick not built")


def plant_columns(n_ticks):
    """The plant's shared columns for `n_ticks` ticks, in private memory."""
    return SharedColumns(clock_columns(PlantTask), n_ticks).columns


def mpc_commands(scenario, seed):
    """A command at most MPC ticks of the control phase, some beyond the surfaces' stops; none at the others."""
    rnd = random.Random(seed)
    return {k: (rnd.uniform(-0.6, 0.6), rnd.uniform(-0.6, 0.6))
            for k in range(scenario.control_start_tick, scenario.total_ticks, scenario.period_ticks("mpc"))
            if rnd.random() < 0.8}  # fmt: skip


def fly_both(scenario, controller, commands, n_ticks=None, offset=None):
    n_ticks = n_ticks or scenario.total_ticks
    task = PlantTask(scenario, controller=controller, actuator_offset=offset)
    python_columns = plant_columns(n_ticks)
    log, state = PlantLog(python_columns), task.initial_state()
    for k in range(n_ticks):
        state, record = task.fly(state, commands.get(k))
        log.add(record)
    compiled_columns = plant_columns(n_ticks)
    # As the real-time plant drives it (plant_node/realtime.py, PlantTicker): its supervision
    # decides, at the MPC's effective ticks, which command flies and whether the classical law does.
    ticker = PlantTask(scenario, controller=controller, actuator_offset=offset).realtime_ticker(compiled_columns, n_ticks)
    assert ticker.compiled is not None, ticker.not_applied
    for k in range(n_ticks):
        ticker.tick(k, {"command": commands.get(k)})
    assert ticker.supervision == state.supervision
    return python_columns, compiled_columns, state, ticker.compiled


@pytest.mark.parametrize("controller, noise", [("mpc", "clean"), ("mpc", "high"), ("classic", "medium")])
def test_a_whole_scenario_writes_the_same_bytes_as_the_python_tick(controller, noise):
    scenario = load_scenario()
    scenario = dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, case=noise))
    commands = mpc_commands(scenario, 5) if controller == "mpc" else {}
    python, compiled, state, tick = fly_both(scenario, controller, commands)
    differing = [name for name in COLUMNS if python[name].tobytes() != compiled[name].tobytes()]
    assert not differing, f"columns {differing} differ"
    end = (*state.plant, state.claw.p_error_integral, state.claw.beta_error_integral, *state.command)
    assert np.array(tick.state()).tobytes() == np.array(end).tobytes()
    assert tick.ticks == scenario.total_ticks
    # The flight is not trivial: every phase, and the surfaces moved.
    assert set(np.unique(compiled["phase"])) == {0, 1, 2}
    assert np.ptp(compiled["measurement"][:, 4]) > 0.01
    if controller == "mpc":  # commands beyond the stops were refused, and the plant reverted and came back
        sup = state.supervision
        assert sup.rejected > 0 and sup.reversions and sup.reengagements
        assert 0 < int(compiled["mpc_applied"].sum()) < len(commands)


def test_a_departure_is_flagged_at_the_same_tick_as_the_python_tick():
    scenario = load_scenario()
    scenario = scenario.with_config("plant", dataclasses.replace(scenario.config_of("plant"), k_p=8.0))  # diverges
    n_ticks = scenario.total_ticks
    task = PlantTask(scenario, controller="classic")
    state = task.initial_state()
    python_columns = plant_columns(n_ticks)
    log = PlantLog(python_columns)
    for k in range(n_ticks):
        state, record = task.fly(state)
        log.add(record)
        if state.departure is not None:
            break
    tick, _ = compiled_tick_for(PlantTask(scenario, controller="classic"), plant_columns(n_ticks), n_ticks)
    flagged = next(k for k in range(n_ticks) if tick.tick(k, None))
    assert state.departure is not None and flagged == state.departure[0] > scenario.control_start_tick


def test_a_soaks_rolls_and_a_short_run_write_the_same_bytes(tmp_path):
    from rt_target.apps.soak import soak_overlay

    layer = tmp_path / "soak.toml"
    layer.write_text(soak_overlay(load_scenario(), 200.0))
    scenario = load_scenario([str(layer)])
    python, compiled, _, _ = fly_both(scenario, "classic", {}, n_ticks=scenario.total_ticks - 1234)
    assert all(python[name].tobytes() == compiled[name].tobytes() for name in COLUMNS)
    assert np.count_nonzero(compiled["reference"][:, 0]) > 10_000


def test_ticks_must_come_in_order_and_within_the_columns():
    scenario = load_scenario()
    tick, _ = compiled_tick_for(PlantTask(scenario), plant_columns(5), 5)
    tick.tick(0, None)
    with pytest.raises(ValueError, match="tick 2: the next tick is 1"):
        tick.tick(2, None)
    for k in range(1, 5):
        tick.tick(k, None)
    with pytest.raises(ValueError, match="tick 5: the next tick is 5, of 5"):
        tick.tick(5, None)
    with pytest.raises(ValueError, match="MPC command"):
        compiled_tick_for(PlantTask(scenario), plant_columns(5), 5)[0].tick(0, (1.0,))


def test_what_the_compiled_tick_does_not_fly_is_left_to_the_python_tick():
    task = PlantTask(load_scenario())
    task.plant = Plant(task.plant.params, compiled=False)
    tick, why = compiled_tick_for(task, plant_columns(10), 10)
    assert tick is None and "plant steps in Python" in why


@pytest.mark.parametrize("controller, offset", [
    ("classic", ActuatorInputOffset(gain=(3.2, 1.0), from_tick=50_000)),
    ("mpc", ActuatorInputOffset(gain=(1.0, 0.25), delay_ticks=(0, 137), from_tick=50_000)),
    ("classic", ActuatorInputOffset(gain=(0.5, 2.0), delay_ticks=(40, 3), from_tick=20_000)),
])  # fmt: skip
def test_an_actuator_input_offset_writes_the_same_bytes_as_the_python_tick(controller, offset):
    """The margins' gain and delay at an actuator's input (task.ActuatorInputOffset), the
    delay line filling from the first tick and delaying from `from_tick` on."""
    scenario = load_scenario()
    commands = mpc_commands(scenario, 7) if controller == "mpc" else {}
    python, compiled, state, tick = fly_both(scenario, controller, commands, offset=offset)
    differing = [name for name in COLUMNS if python[name].tobytes() != compiled[name].tobytes()]
    assert not differing, f"columns {differing} differ"
    assert tick.line() == state.offset_history and len(state.offset_history) == max(offset.delay_ticks) + 1
    end = (*state.plant, state.claw.p_error_integral, state.claw.beta_error_integral, *state.command)
    assert np.array(tick.state()).tobytes() == np.array(end).tobytes()


def test_batches_and_a_resumed_tick_fly_what_single_ticks_fly():
    """`run` (many ticks a call, the lockstep's batches) and a compiled tick started from a
    later state (a checkpoint) write what one call a tick writes, with a noisy measurement
    and a delay line carried over."""
    scenario = load_scenario()
    scenario = dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, case="high", seed=2))
    offset = ActuatorInputOffset(gain=(1.5, 1.0), delay_ticks=(25, 0), from_tick=49_000)
    n_ticks = 52_000
    task = PlantTask(scenario, controller="classic", actuator_offset=offset)
    single = plant_columns(n_ticks)
    tick, _ = compiled_tick_for(task, single, n_ticks)
    for k in range(n_ticks):
        tick.tick(k, None)
    batched = plant_columns(n_ticks)
    tick, _ = compiled_tick_for(task, batched, n_ticks)
    rnd, k = random.Random(3), 0
    while k < 48_500:
        stop = min(48_500, k + rnd.randint(1, 400))
        assert tick.run(k, stop, None) == (stop - k, False)
        k = stop
    # The state before tick 48 500 as the Python tick leaves it, resumed in columns from there on.
    state = task.initial_state()
    for k in range(48_500):
        state, _ = task.fly(state)
    resumed = {name: column[48_500:] for name, column in batched.items()}
    tick, _ = compiled_tick_for(task, resumed, n_ticks, state)
    assert tick.ticks == 48_500
    assert tick.run(48_500, n_ticks, None) == (n_ticks - 48_500, False)
    differing = [name for name in COLUMNS if single[name].tobytes() != batched[name].tobytes()]
    assert not differing, f"columns {differing} differ"
    with pytest.raises(ValueError, match="stop must be after k"):
        compiled_tick_for(task, plant_columns(10), 10)[0].run(0, 11, None)


def test_the_open_loop_table_holds_the_commands_of_every_tick(tmp_path):
    """Evaluated over each signal's window only, the very values `at` sums (-0.0 included)."""
    from rt_target.apps.soak import soak_overlay

    layer = tmp_path / "soak.toml"
    layer.write_text(soak_overlay(load_scenario(), 200.0))
    for scenario in (load_scenario(), load_scenario([str(layer)])):
        task = PlantTask(scenario)
        stop, dt_s = scenario.control_start_tick, scenario.tick_s
        table = task.open_loop.table(0, stop, dt_s)
        expected = np.array([task.open_loop.at(k * dt_s) for k in range(stop)], dtype=float)
        assert table.tobytes() == expected.tobytes()
        assert task.open_loop.table(1234, 5678, dt_s).tobytes() == expected[1234:5678].tobytes()
        assert np.count_nonzero(table) > stop // 2


def test_the_noise_table_holds_the_noise_of_every_tick():
    scenario = load_scenario()
    scenario = dataclasses.replace(scenario, noise=dataclasses.replace(scenario.noise, case="medium", seed=3))
    noise = PlantTask(scenario).plant.noise
    table = noise.table(3000)
    assert table.shape == (3000, 3)
    assert [tuple(row) for row in table.tolist()] == [noise.at_tick(k) for k in range(3000)]
    assert noise.table(3000, 1500).tobytes() == table[1500:].tobytes()
    assert noise.table(2048, 2048).shape == (0, 3)
