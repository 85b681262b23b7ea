"""The compiled plant step (plant_node/_plant_tick.c) computes what the Python step does, bit for bit.

Equality, not closeness: the lockstep simulator and the real-time plant both step with the
compiled code when it is built, and the Python step stays the readable reference and the
fallback where no compiler was found; either way a run must not depend on which ran.
"""

import math
import random

import pytest

from plant_node import plant as plant_module
from plant_node.aircraft import AircraftParams
from plant_node.plant import Plant, PlantParams
from plant_node.task import PlantTask
from rt_target.config.scenario import load_scenario

pytestmark = pytest.mark.skipif(plant_module.CompiledPlant is None, reason="compiled plant step not built")

POSITION_STOPS = (math.radians(25.0), math.radians(30.0))


def random_state(rnd: random.Random) -> tuple:
    x = [rnd.uniform(-1.0, 1.0) * rnd.choice((1e-4, 0.1, 1.0, 4.0)) for _ in range(16)]
    if rnd.random() < 0.4:  # on, beyond or just inside a position stop, with any rate
        for position, stop in ((4, POSITION_STOPS[0]), (6, POSITION_STOPS[1])):
            x[position] = rnd.choice((1, -1)) * rnd.choice((stop, stop * 1.01, math.nextafter(stop, 0.0)))
            x[position + 1] = rnd.uniform(-4.0, 4.0)
    if rnd.random() < 0.1:
        x[5] = rnd.choice((0.0, -0.0))
    return tuple(x)


@pytest.mark.parametrize("nonlinear", [True, False], ids=["nonlinear", "linear"])
def test_one_step_is_bit_for_bit_the_python_step(nonlinear):
    params = PlantParams(aircraft=AircraftParams(nonlinear=nonlinear))
    python, compiled = Plant(params, compiled=False), Plant(params, compiled=True)
    assert (python.implementation, compiled.implementation) == ("python", "compiled")
    rnd = random.Random(20261213)
    differing = []
    for _ in range(20_000):
        x = random_state(rnd)
        command = (rnd.uniform(-1.0, 1.0), rnd.uniform(-1.0, 1.0))  # beyond the stops too
        expected, got = python.step(x, command), compiled.step(x, command)
        if expected != got or [math.copysign(1, v) for v in expected] != [math.copysign(1, v) for v in got]:
            differing.append((x, command, expected, got))
    assert not differing, f"{len(differing)} of 20000 steps differ, first: {differing[0]}"


def test_a_whole_scenario_flown_by_either_step_is_the_same_flight():
    # Sweeps, pulses, the classical law's closed loop and the surfaces at their limits.
    scenario = load_scenario()
    tasks = [PlantTask(scenario, controller="classic") for _ in range(2)]
    tasks[0].plant = Plant(tasks[0].plant.params, compiled=False)
    assert [t.plant.implementation for t in tasks] == ["python", "compiled"]
    states = [t.initial_state() for t in tasks]
    saturated = 0
    for _ in range(scenario.total_ticks):
        states = [t.step(s)[0] for t, s in zip(tasks, states)]
        assert states[0].plant == states[1].plant, f"the flights part at tick {states[0].tick}"
        saturated += abs(states[1].plant[5]) == tasks[1].plant.aileron.params.rate_limit_rad_s
    assert saturated > 0, "the scenario never drove the aileron to its rate limit: the test lost its reach"


def test_other_sequences_are_accepted_and_wrong_ones_named():
    compiled = Plant(compiled=True)
    python = Plant(compiled=False)
    x = [0.01 * i for i in range(16)]
    assert compiled.step(x, (0.1, -0.1)) == python.step(tuple(x), (0.1, -0.1))
    with pytest.raises(ValueError, match="15 values, 16 expected"):
        compiled.step(x[:15], (0.0, 0.0))
    with pytest.raises(TypeError):
        compiled.step(x[:15] + ["beta"], (0.0, 0.0))


def test_asking_for_a_compiled_step_that_is_not_built_says_so(monkeypatch):
    monkeypatch.setattr(plant_module, "CompiledPlant", None)
    monkeypatch.setattr(plant_module, "COMPILED_STEP_MISSING", "No module named 'plant_node._plant_tick'")
    with pytest.raises(RuntimeError, match="not built.*_plant_tick.*C compiler"):
        Plant(compiled=True)
    assert Plant().implementation == "python"
