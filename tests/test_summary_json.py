"""summary.json is always valid JSON, and a NaN flight is never reported "bit for bit"."""

import json
import math

import numpy as np
import pytest

from plant_node.task import PlantTask
from plant_node.trace import Trace
from rt_target.config.scenario import load_scenario
from rt_target.core.json_files import dumps, finite, write_atomic
from rt_target.reports.summary import lockstep_comparison
from rt_target.sim.engine import simulate


def test_non_finite_numbers_become_null_and_say_where_they_were():
    document = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": np.float64("nan"), "e": 2}
    text = dumps(document)
    parsed = json.loads(text)  # strict: NaN and Infinity are not JSON
    assert "NaN" not in text and "Infinity" not in text
    assert parsed["a"] is None and parsed["b"][1] is None and parsed["b"][2]["c"] is None and parsed["e"] == 2
    assert {n["key"] for n in parsed["nulls"]} == {"a", "b[1]", "b[2].c", "d"}
    assert finite({"x": 1.0}) == {"x": 1.0}


def test_an_atomic_write_leaves_the_old_file_or_the_new_one(tmp_path):
    path = tmp_path / "summary.json"
    write_atomic(path, '{"old": 1}\n')

    class Unserialisable:
        pass

    with pytest.raises(TypeError):
        write_atomic(path, dumps({"new": Unserialisable()}))
    assert json.loads(path.read_text()) == {"old": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # no temporary file left


@pytest.fixture(scope="module")
def reference():
    scenario = load_scenario()
    return scenario, simulate(scenario, "classic", end_tick=3000).trace


def test_a_nan_state_is_a_difference_never_a_match(reference):
    scenario, trace = reference
    state = trace.plant_state.copy()
    state[2000:, :] = np.nan  # the real plant flew garbage from tick 2000
    nan_trace = Trace(trace.dt_s, trace.tick, trace.phase, state, trace.measurement, trace.command, trace.p_com,
                      trace.beta_com)  # fmt: skip
    result = lockstep_comparison(scenario, PlantTask, nan_trace)
    assert result["bit_identical"] is False and result["first_differing_tick"] == 2000
    assert result["lockstep_match"] == 0.0 and "non-finite" in result["lockstep_note"]
    json.loads(dumps(result))


def test_the_same_trace_is_bit_for_bit(reference):
    scenario, trace = reference
    assert lockstep_comparison(scenario, PlantTask, trace)["bit_identical"] is True
