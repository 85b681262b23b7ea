"""The pilot's references: the folded roll table gives what a scan of every roll gives, bit for bit."""

import math
import random

from plant_node.references import References
from rt_target.config.scenario import RollCommand, load_scenario
from rt_target.apps.soak import soak_overlay


def scanned(rolls, beta_com_deg, control_start_s, t_s):
    """The definition: every roll active at t_s, summed in the scenario's order."""
    if t_s < control_start_s:
        return 0.0, 0.0
    active = sum(r.p_com_dps for r in rolls if r.start_s <= t_s < r.start_s + r.duration_s)
    return math.radians(active), math.radians(beta_com_deg)


def test_overlapping_rolls_match_the_scan_at_every_edge_and_between():
    rng = random.Random(7)
    rolls = [RollCommand(round(rng.uniform(50, 70), 3), round(rng.uniform(0.1, 3), 3), rng.uniform(-40, 40))
             for _ in range(30)]  # fmt: skip
    references = References(rolls, 1.5, 50.0)
    edges = sorted({r.start_s for r in rolls} | {r.start_s + r.duration_s for r in rolls})
    times = [t + d for t in edges for d in (-1e-9, 0.0, 1e-9)] + [k * 0.001 for k in range(49_000, 72_000)]
    mismatches = [t for t in times if references.at(t) != scanned(rolls, 1.5, 50.0, t)]
    assert not mismatches, f"{len(mismatches)} times differ, first {mismatches[:3]}"
    assert any(references.at(t)[0] != 0.0 for t in times)  # the rolls are there at all


def test_no_rolls_and_times_before_the_first_roll_give_zero():
    assert References([], 0.0, 50.0).at(60.0) == (0.0, 0.0)
    references = References([RollCommand(55.0, 1.0, 30.0)], 2.0, 50.0)
    assert references.at(49.999) == (0.0, 0.0)
    assert references.at(52.0) == (0.0, math.radians(2.0))
    assert references.at(55.0) == (math.radians(30.0), math.radians(2.0))
    assert references.at(56.0) == (0.0, math.radians(2.0))


def test_a_thirty_minute_soaks_rolls_match_the_scan_tick_by_tick(tmp_path):
    base = load_scenario()
    layer = tmp_path / "soak.toml"
    layer.write_text(soak_overlay(base, 1800.0))
    scenario = load_scenario([str(layer)])
    assert len(scenario.rolls) > 300
    references = References(scenario.rolls, scenario.beta_com_deg, scenario.phases.validation_end_s)
    # Every tick around each roll's edges, where a lookup could slip by one, and a stride between.
    edges = {round(t / scenario.tick_s) for r in scenario.rolls for t in (r.start_s, r.start_s + r.duration_s)}
    ticks = sorted(set(range(0, 1_800_000, 101)) | {e + d for e in edges for d in range(-2, 3) if e + d >= 0})
    for k in ticks:
        t_s = k * scenario.tick_s
        assert references.at(t_s) == scanned(scenario.rolls, scenario.beta_com_deg,
                                              scenario.phases.validation_end_s, t_s), t_s  # fmt: skip
