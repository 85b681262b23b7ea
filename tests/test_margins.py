"""Robustness margins: the search, the instability verdict on loops with an analytic margin,
and the gain/delay insertion at the actuator input."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from plant_node.task import ActuatorInputOffset, PlantTask
from rt_target.config.scenario import load_scenario
from rt_target.apps.study.margins import StabilityCriterion, Verdict, first_loss_of_stability, gain_db, gain_factor

SHORT = Path(__file__).parent / "scenarios" / "short.toml"


def verdict(unstable: bool) -> Verdict:
    return Verdict(unstable, "test", 0.0, 0.0)


def test_the_search_bisects_the_first_unstable_step():
    margin = first_loss_of_stability(lambda x: verdict(x > 7.3), (2.0, 4.0, 6.0, 8.0, 10.0), 0.125)
    assert margin.stable <= 7.3 < margin.unstable and margin.unstable - margin.stable <= 0.125
    assert margin.runs == 4 + 4  # four steps, then 2 -> 1 -> 0.5 -> 0.25 -> 0.125


def test_the_first_loss_of_stability_wins_over_later_edges():
    """Rate limits make islands of instability: the margin is the first one met."""
    island = lambda x: verdict(5.0 < x < 6.5 or x > 9.0)  # noqa: E731
    margin = first_loss_of_stability(island, (2.0, 4.0, 6.0, 8.0, 10.0), 0.125)
    assert 4.875 <= margin.stable <= 5.0 < margin.unstable


def test_integer_bisection_ends_on_neighbours():
    margin = first_loss_of_stability(lambda d: verdict(d >= 157), tuple(range(50, 1001, 50)), 1, integer=True)
    assert (margin.stable, margin.unstable) == (156, 157)


def test_stable_everywhere_is_reported_beyond_the_limit():
    margin = first_loss_of_stability(lambda x: verdict(False), (2.0, 4.0), 0.125)
    assert margin.beyond_limit and margin.stable == 4.0


def test_gain_units():
    assert gain_db(gain_factor(8.13)) == pytest.approx(8.13)
    assert gain_db(0.0) == -math.inf and gain_factor(20.0) == pytest.approx(10.0)


# ---------------------------------------------------------------- analytic loops

DT = 0.001
CRITERION = StabilityCriterion({"y": 1.0}, tail_start_s=11.0)


def third_order_loop(gain: float, delay_ticks: int = 0, t_end_s: float = 20.0):
    """y = G(s) u, G = 1 / (s (s+1) (s+2)), u = k (r - y) with k = 1 and a gain/delay in
    front of the plant; r: a unit pulse over 0-1 s. Linear gain margin: k_max = 6 (15.56 dB)."""
    x = np.zeros(3)  # y, y', y''
    line = [0.0] * delay_ticks
    out = np.empty(int(t_end_s / DT))
    for k in range(out.size):
        r = 1.0 if k * DT < 1.0 else 0.0
        line.append(gain * (r - x[0]))
        u = line.pop(0)
        dx = np.array([x[1], x[2], u - 3 * x[2] - 2 * x[1]])
        x = x + DT * dx
        out[k] = x[0]
    return np.arange(out.size) * DT, {"y": out}


def integrator_loop(delay_ticks: int, k: float = 5.0, t_end_s: float = 20.0):
    """y' = k (r - y(t - tau)): stable iff tau < pi / (2 k) = 0.314 s for k = 5."""
    y = 0.0
    history = [0.0] * delay_ticks
    out = np.empty(int(t_end_s / DT))
    for i in range(out.size):
        r = 1.0 if i * DT < 1.0 else 0.0
        history.append(r - y)
        y += DT * k * history.pop(0)
        out[i] = y
    return np.arange(out.size) * DT, {"y": out}


def test_bisection_finds_the_analytic_gain_margin():
    t, nominal = third_order_loop(1.0)
    reference = CRITERION.verdict(t, nominal)
    assert not reference.unstable

    def run(db):
        return CRITERION.verdict(*third_order_loop(gain_factor(db)), nominal=reference)

    margin = first_loss_of_stability(run, (4.0, 8.0, 12.0, 16.0, 20.0), 0.125)
    # 15.56 dB analytic. The verdict asks for a decay of 0.01/s, which this loop's poles
    # reach 0.32 dB below the critical gain (d sigma / d dB = 0.031/s there); the fitted
    # decay's scatter does the rest: found 15.125 dB, on the safe side as documented.
    assert 20 * math.log10(6.0) - 0.6 <= margin.stable <= 20 * math.log10(6.0)


def test_bisection_finds_the_analytic_delay_margin():
    t, nominal = integrator_loop(0)
    reference = CRITERION.verdict(t, nominal)

    def run(ticks):
        return CRITERION.verdict(*integrator_loop(int(ticks)), nominal=reference)

    margin = first_loss_of_stability(run, tuple(range(50, 1001, 50)), 1, integer=True)
    assert math.pi / 10 - 0.004 <= margin.stable * DT <= math.pi / 10  # 0.314 s analytic, found 0.312 s


def test_the_verdict_tells_decay_from_a_sustained_oscillation():
    t = np.arange(0, 20, DT)
    decaying = {"y": np.exp(-0.3 * t) * np.sin(3 * t)}
    sustained = {"y": np.sin(3 * t)}
    growing = {"y": np.exp(0.05 * t) * np.sin(3 * t)}
    assert not CRITERION.verdict(t, decaying).unstable
    assert CRITERION.verdict(t, sustained).unstable
    assert CRITERION.verdict(t, growing).unstable
    assert CRITERION.verdict(t, {"y": np.full_like(t, np.nan)}).unstable
    noise = {"y": 0.05 * np.random.default_rng(0).standard_normal(t.size)}
    assert not CRITERION.verdict(t, noise).unstable  # a reference run's jitter is not an oscillation
    assert CRITERION.verdict(t, noise, nominal=CRITERION.verdict(t, {"y": 0.001 * noise["y"]})).unstable
    with pytest.raises(ValueError, match="too short"):
        StabilityCriterion({"y": 1.0}, tail_start_s=18.5).verdict(t, sustained)


# ---------------------------------------------------------------- the insertion point

@pytest.fixture(scope="module")
def short():
    return load_scenario(SHORT)


def deflections(scenario, offset=None, ticks=2_500):
    task = PlantTask(scenario, actuator_offset=offset, controller="classic")
    state = task.initial_state()
    da, dr, commands = [], [], []
    for _ in range(ticks):
        state, record = task.fly(state)
        da.append(record.state[4])
        dr.append(record.state[6])
        commands.append(record.command)
    return np.array(da), np.array(dr), np.array(commands)


def test_a_gain_at_the_aileron_input_is_a_scaled_aileron_command(short):
    """Open loop (training sweeps): doubling the aileron's input is the same as doubling the
    aileron sweep; the recorded command stays the controller's; the rudder is untouched."""
    da, dr, cmd = deflections(short, ActuatorInputOffset((2.0, 1.0), (0, 0), from_tick=0))
    doubled = short.with_overrides(sweeps=tuple(replace(s, amplitude_deg=2 * s.amplitude_deg) if s.surface == "da" else s
                                                for s in short.sweeps))  # fmt: skip
    da2, _, _ = deflections(doubled)
    da1, dr1, cmd1 = deflections(short)
    np.testing.assert_allclose(da, da2, atol=1e-12)
    np.testing.assert_array_equal(dr, dr1)
    np.testing.assert_array_equal(cmd, cmd1)


def test_a_delay_at_the_rudder_input_shifts_the_rudder_by_whole_ticks(short):
    _, dr, _ = deflections(short, ActuatorInputOffset((1.0, 1.0), (0, 37), from_tick=0))
    _, dr1, _ = deflections(short)
    np.testing.assert_array_equal(dr[37:], dr1[:-37])


def test_the_offset_acts_only_from_its_tick(short):
    da, _, _ = deflections(short, ActuatorInputOffset((3.0, 1.0), (0, 0), from_tick=1_000))
    da1, _, _ = deflections(short)
    np.testing.assert_array_equal(da[:1_001], da1[:1_001])  # the deflection at tick 1000 is x_1000, before it acts
    assert not np.allclose(da[1_100:], da1[1_100:])


@pytest.mark.parametrize(
    "kwargs, message",
    [({"gain": (-1.0, 1.0)}, "gain = \\(-1.0, 1.0\\)"), ({"delay_ticks": (0, 1.5)}, "delay_ticks = \\(0, 1.5\\)")],
)
def test_bad_offsets_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ActuatorInputOffset(**kwargs)


def test_the_aircraft_margin_runs_judge_a_nominal_and_a_large_gain(short):
    """The study's margin runs on the short scenario's classical law: the loop as designed
    settles; ten times the aileron gain does not."""
    from rt_target.apps.study.margin_runs import MarginRuns
    from rt_target.apps.study.seed_run import case_tasks, prefix, resume_point

    engine = case_tasks(short, "classic")
    runs = MarginRuns(short, "classic", engine, resume_point(engine, prefix(short)))
    assert not runs.nominal.unstable
    assert runs.run(runs.offset(0, gain=10.0)).unstable
    assert not runs.run(runs.offset(0, gain=1.25)).unstable
