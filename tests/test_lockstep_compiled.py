"""The lockstep engine flying the plant's compiled tick in batches is the engine stepping
`PlantTask.step` tick by tick, bit for bit.

Every array of the trace is compared as bytes (with its dtype and shape), and the tasks'
outputs, reports, events and the plant's final state field by field, floats by their bit
patterns: the default scenario with the MPC, a noisy one, the plant's supervision
reverting, a departure, the margins' actuator offset from a checkpoint, and the fallback
where the compiled tick is not built. The real run's plant (plant_node/realtime.py) flies
the lockstep MPC's commands to the same bytes, as `rt-target run` compares them.
"""

import dataclasses
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from plant_node import compiled_tick as compiled_tick_module
from plant_node.plant import Plant
from plant_node.task import ActuatorInputOffset, PlantTask
from rt_target.config.scenario import load_scenario
from rt_target.core.signals import MpcCommand
from rt_target.core.task import Input
from rt_target.reports.summary import lockstep_comparison
from rt_target.sim.engine import Engine, simulate

pytestmark = pytest.mark.skipif(compiled_tick_module.CompiledTick is None, reason="compiled plant tick not built")

SHORT = Path(__file__).parent / "scenarios" / "short.toml"


def differences(a, b, where="") -> list[str]:
    """Where a and b differ: arrays by dtype, shape and bytes, floats by bit pattern."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        same = a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        return [] if same else [f"{where}: arrays differ"]
    if isinstance(a, float) and isinstance(b, float):
        return [] if struct.pack("<d", a) == struct.pack("<d", b) else [f"{where}: {a!r} != {b!r}"]
    if dataclasses.is_dataclass(a) and type(a) is type(b):
        return [d for f in dataclasses.fields(a) for d in differences(getattr(a, f.name), getattr(b, f.name),
                                                                        f"{where}.{f.name}")]  # fmt: skip
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{where}: keys {sorted(map(str, a))} != {sorted(map(str, b))}"]
        return [d for key in a for d in differences(a[key], b[key], f"{where}[{key!r}]")]
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def fly_both(scenario, end_tick=None, **kwargs):
    """(the batched run, the tick-by-tick run) of a scenario."""
    batched = simulate(scenario, end_tick=end_tick, **kwargs)
    by_tick = simulate(scenario, end_tick=end_tick, batch_clock=False, **kwargs)
    assert batched.clock_ticks == "batches"
    assert by_tick.clock_ticks.startswith("tick by tick")
    return batched, by_tick


def assert_same_run(batched, by_tick):
    assert len(batched.trace) == len(by_tick.trace) > 0
    trace_fields = [f.name for f in dataclasses.fields(by_tick.trace)]
    assert not differences(batched.trace, by_tick.trace, "trace"), f"trace fields {trace_fields}"
    for name in ("outputs", "reports", "events", "clock_state"):
        found = differences(getattr(batched, name), getattr(by_tick, name), name)
        assert not found, found[:5]


def test_the_default_scenario_flies_the_same_bytes_in_batches():
    scenario = load_scenario()
    batched, by_tick = fly_both(scenario)
    assert_same_run(batched, by_tick)
    # The flight is the whole one: every phase, the DMDc's model, the MPC's commands flown.
    assert len(batched.trace) == scenario.total_ticks and set(np.unique(batched.trace.phase)) == {0, 1, 2}
    assert batched.model_updates and len(batched.commands) == 2001
    assert batched.reports[batched.clock]["supervision"]["reversions"] == []


def test_a_noisy_flight_flies_the_same_bytes_in_batches():
    scenario = load_scenario().with_run_options(noise_case="high", seed=5)
    batched, by_tick = fly_both(scenario, end_tick=56_000)  # 6 s of the MPC flying the first roll
    assert_same_run(batched, by_tick)
    trace = batched.trace
    assert np.std(trace.measurement[:, 1] - trace.x[:, 1]) > 0.01  # the noise is really there
    assert np.count_nonzero(trace.phase == 2) == 6_000 and batched.commands


@pytest.mark.parametrize("reversion", ["classic", "hold"])
def test_a_reversion_flies_the_same_bytes_in_batches(tmp_path, reversion):
    """No excitation: no model, every MPC command missing, the plant's supervision reverts
    (to the classical law, or holding the last command) after five of them."""
    layer, mode = tmp_path / "silent.toml", tmp_path / "mode.toml"
    layer.write_text(SHORT.read_text().replace("amplitude_deg = 2.5", "amplitude_deg = 0.0")
                     .replace("amplitude_deg = 6.0", "amplitude_deg = 0.0"))  # fmt: skip
    mode.write_text(f'[control]\nreversion = "{reversion}"\n')
    scenario = load_scenario([str(layer), str(mode)])
    assert scenario.supervision.reversion == reversion
    batched, by_tick = fly_both(scenario)
    assert_same_run(batched, by_tick)
    supervision = batched.reports[batched.clock]["supervision"]
    assert supervision["reversions"][0][0] == scenario.control_start_tick + 4 * scenario.period_ticks("mpc")


class FlakyController:
    """In the MPC's place: small valid commands, and commands no actuator can fly (NaN)
    from 4.6 s to 4.8 s of the short scenario's control phase."""

    inputs = {"sample": Input("sample", "trigger"), "model": Input("model", "latest", optional=True)}
    outputs = {"command": "command"}
    config_table = None

    def __init__(self, scenario, entry):
        self.name, self.period_ticks, self.tick_s = entry.name, entry.period_ticks, scenario.tick_s

    def initial_state(self):
        return 0

    def step(self, state, inputs):
        release, sample = inputs["release"], inputs["sample"]
        t_s = release.effective_tick * self.tick_s
        command = (math.nan, 0.0) if 4.6 <= t_s < 4.8 else (0.02 * math.sin(t_s), -0.5 * sample.y[2])
        return state + 1, {"command": MpcCommand(release.step, release.effective_tick, command)}

    def report(self, state):
        return {"steps": state}


def test_commands_rejected_reverted_from_and_handed_back_fly_the_same_bytes():
    scenario = load_scenario(str(SHORT))
    flaky = {"mpc": FlakyController(scenario, scenario.graph["mpc"])}
    batched, by_tick = fly_both(scenario, tasks=flaky)
    assert_same_run(batched, by_tick)
    supervision = batched.reports[batched.clock]["supervision"]
    assert supervision["rejected"] == 20
    (reverted, _), = supervision["reversions"]
    assert 4_600 < reverted < supervision["reengagements"][0] < 4_900


def test_a_controller_at_the_clock_rate_flies_the_same_bytes():
    """The classical law as a task of its own (`--controller claw`, 1 kHz): a batch a tick."""
    batched, by_tick = fly_both(load_scenario(str(SHORT)), controller="claw")
    assert_same_run(batched, by_tick)
    assert len(batched.commands) > 1000


def test_a_departure_ends_both_at_the_same_tick(tmp_path):
    layer = tmp_path / "diverge.toml"
    layer.write_text("[claw]\nk_p = 8.0\n")
    scenario = load_scenario(str(layer))
    batched, by_tick = fly_both(scenario, controller="classic")
    assert_same_run(batched, by_tick)
    departure = batched.reports[batched.clock]["departure"]
    assert departure and len(batched.trace) == departure[0] + 1 < scenario.total_ticks


def test_the_margins_runs_fly_the_same_bytes_in_batches():
    """As the study's margins run them (rt_target/apps/study/margin_runs.py): from a
    checkpoint of the MPC's case, a plant with a gain and a delay at its actuators' inputs
    put in its place, a watch every 100 ticks; resumed twice, once each way."""
    scenario = load_scenario(str(SHORT)).with_run_options(noise_case="medium", seed=4)
    start = scenario.control_start_tick - scenario.period_ticks("mpc")
    case = Engine(scenario)
    checkpoint = case.advance(case.start(), start).checkpoint
    offset = ActuatorInputOffset((2.0, 1.0), (0, 60), scenario.control_start_tick)
    watched = []

    def watch(record):
        watched.append(record)
        return "departed" if abs(record.state[1]) > math.radians(400) else None

    segments = []
    for batch_clock in (True, False):
        plant = PlantTask(scenario, actuator_offset=offset)
        run = Engine(scenario, {**case.tasks, case.clock_name: plant}, batch_clock)
        segments.append(run.advance(checkpoint, scenario.total_ticks, watch=watch))
        assert run.clock_ticks == ("batches" if batch_clock else "tick by tick: batches off (batch_clock=False)")
    batched, by_tick = segments
    assert not differences(plant.trace(batched.records), plant.trace(by_tick.records), "trace")
    assert not differences(batched.checkpoint, by_tick.checkpoint, "checkpoint")
    assert not differences(watched[: len(watched) // 2], watched[len(watched) // 2 :], "watched records")
    assert len(batched.checkpoint.states[case.clock_name].offset_history) == 61


def test_where_the_compiled_tick_is_not_built_the_python_tick_flies(monkeypatch):
    scenario = load_scenario(str(SHORT))
    batched = simulate(scenario)
    monkeypatch.setattr(compiled_tick_module, "CompiledTick", None)
    fallback = simulate(scenario)
    assert fallback.clock_ticks.startswith("tick by tick: not built")
    assert_same_run(batched, fallback)
    class OlderBuild:  # a compiled tick from before the batches: one tick a call
        pass

    monkeypatch.setattr(compiled_tick_module, "CompiledTick", OlderBuild)
    stale = simulate(scenario)
    assert "older plant_node/_plant_tick.c" in stale.clock_ticks
    assert_same_run(batched, stale)
    monkeypatch.undo()
    engine = Engine(scenario)
    engine.clock.plant = Plant(engine.clock.plant.params, compiled=False)
    python_step = engine.run()
    assert python_step.clock_ticks == "tick by tick: the plant steps in Python"
    assert_same_run(batched, python_step)


def test_the_real_plant_flying_the_lockstep_commands_is_bit_for_bit_the_lockstep_run():
    """The real-time plant's own tick (plant_node/realtime.py, one compiled call a tick into
    the shared columns), given the lockstep MPC's commands at their effective ticks, as a
    real run without a miss gets them: `rt-target run`'s comparison finds them identical."""
    from rt_target.runtime.records import clock_columns
    from rt_target.runtime.shared_columns import SharedColumns

    scenario = load_scenario(str(SHORT))
    reference = simulate(scenario)
    commands = {c.effective_tick: c.command for c in reference.commands}
    columns = SharedColumns(clock_columns(PlantTask), scenario.total_ticks).columns
    ticker = PlantTask(scenario).realtime_ticker(columns, scenario.total_ticks)
    assert ticker.compiled is not None
    for k in range(scenario.total_ticks):
        ticker.tick(k, {"command": commands.get(k)})
    trace = PlantTask.trace_from_columns(columns, scenario.tick_s)
    assert lockstep_comparison(scenario, PlantTask, trace)["bit_identical"] is True
    assert not differences(trace, reference.trace, "trace")
