"""cyclictest beside the plant: its output read right, and each plant miss told the
machine's (cyclictest stalled then too) or ours (it did not)."""

import numpy as np
import pytest

from rt_target.witness.cyclictest import attribute_misses, parse_quiet_summary, parse_spikes

PERIOD_NS = 1_000_000

QUIET_OUTPUT = """# /dev/cpu_dma_latency set to 0us
T: 0 ( 4242) P:81 I:1000 C:  30000 Min:      3 Act:    9 Avg:   21 Max:    7123

T: 0 Spike:    7123: TS:   1000012345
T: 0 Spike:     301: TS:   1000500000
spikes = 2

"""


def plant_timing(n_steps, missed_steps, t0_ns=1_000_000_000_000):
    release = t0_ns + np.arange(n_steps, dtype=np.int64) * PERIOD_NS
    end = release + 30_000
    end[missed_steps] = release[missed_steps] + PERIOD_NS + 200_000
    return release, end, np.ones(n_steps, dtype=bool)


def test_spikes_and_summary_are_read_from_cyclictest_output():
    spikes = parse_spikes(QUIET_OUTPUT)
    assert spikes.tolist() == [[1000012345000, 7123], [1000500000000, 301]]
    assert parse_quiet_summary(QUIET_OUTPUT) == (30000, 7123.0)
    assert parse_quiet_summary("cyclictest: no permission") == (None, None)


def test_a_miss_during_a_cyclictest_stall_is_the_machines_and_one_without_is_ours():
    t0 = 1_000_000_000_000
    release, end, ran = plant_timing(10_000, [1000, 1001, 1002, 6000])
    # cyclictest woke 5 ms late right after steps 1000..1002: the CPU was gone for them too.
    stall_end = t0 + 1003 * PERIOD_NS + 500_000
    beside = {"interval_us": 1000, "spike_end_ns": [stall_end, t0 + 3000 * PERIOD_NS], "spike_latency_us": [5000, 1200]}
    found = attribute_misses(release, end, ran, PERIOD_NS, beside)
    assert found["miss_episodes"] == 2
    assert found["machine"] == 1
    assert found["ours"] == 1 and found["ours_at_s"] == [6.0]
    assert found["cyclictest_spikes"] == 2 and found["cyclictest_later_than_1ms"] == 2


def test_a_stall_far_from_a_miss_does_not_excuse_it():
    t0 = 1_000_000_000_000
    release, end, ran = plant_timing(10_000, [5000])
    for gap_ms in (1, 50):  # a stall that ended before the missed step was released
        beside = {"interval_us": 1000, "spike_end_ns": [t0 + (5000 - gap_ms) * PERIOD_NS - 1], "spike_latency_us": [800]}
        assert attribute_misses(release, end, ran, PERIOD_NS, beside)["ours"] == 1
    none = attribute_misses(release, end, ran, PERIOD_NS, {"interval_us": 1000, "spike_end_ns": [], "spike_latency_us": []})
    assert none["ours"] == 1 and none["machine"] == 0


def test_a_stall_that_began_up_to_one_interval_before_its_first_late_wake_up_counts():
    t0 = 1_000_000_000_000
    release, end, ran = plant_timing(10_000, [5000])
    # cyclictest's wake-up due 300 us after the step's end was 400 us late: the stall may have
    # begun as much as one interval before that wake-up, inside the missed step.
    wake_due = end[5000] + 300_000
    beside = {"interval_us": 1000, "spike_end_ns": [wake_due + 400_000], "spike_latency_us": [400]}
    assert attribute_misses(release, end, ran, PERIOD_NS, beside)["machine"] == 1


def test_a_skipped_step_is_placed_at_its_release_though_it_logged_none():
    t0 = 1_000_000_000_000
    period = 10 * PERIOD_NS  # the MPC's, whose overrun policy skips
    release = t0 + np.arange(1000, dtype=np.int64) * period
    end = release + 500_000
    ran = np.ones(1000, dtype=bool)
    ran[500], release[500], end[500] = False, 0, 0  # skipped: nothing logged
    stall_end = t0 + 500 * period + 3 * PERIOD_NS  # the CPU was gone over the skipped step's slot
    beside = {"interval_us": 1000, "spike_end_ns": [stall_end], "spike_latency_us": [2000]}
    found = attribute_misses(release, end, ran, period, beside)
    assert found["miss_episodes"] == 1 and found["machine"] == 1


def test_the_chance_of_a_false_excuse_is_the_share_of_time_a_stall_would_cover():
    t0 = 1_000_000_000_000
    release, end, ran = plant_timing(10_000, [])  # 10 s, no miss
    # Two stalls seen 2 ms late, ending 1 s and 2 s in; with the one-interval lead and one
    # period before each, each covers 1 + 2 + 1 = 4 ms of the loop's 10 s.
    beside = {"interval_us": 1000, "spike_end_ns": [t0 + 1_000_000_000, t0 + 2_000_000_000],
              "spike_latency_us": [2000, 2000]}  # fmt: skip
    found = attribute_misses(release, end, ran, PERIOD_NS, beside)
    assert found["miss_episodes"] == 0
    assert found["chance_of_a_false_excuse"] == pytest.approx(8e6 / 10e9)
    # Overlapping stall windows count once.
    beside["spike_end_ns"], beside["spike_latency_us"] = [t0 + 1_000_000_000, t0 + 1_001_000_000], [2000, 2000]
    assert attribute_misses(release, end, ran, PERIOD_NS, beside)["chance_of_a_false_excuse"] == pytest.approx(5e6 / 10e9)


def test_each_witness_wakes_four_times_in_the_shortest_period_on_its_cpu_clear_of_the_releases(monkeypatch):
    # Every 250 us beside the plant (1 ms) places a stall within a quarter of its deadline;
    # beside the MPC (10 ms) that rate only preempts it, so that CPU's witness wakes every 1 ms.
    from types import SimpleNamespace

    from rt_target.witness import beside
    from rt_target.runtime.run_config import RELEASE_PHASE_US, NodeSettings
    from rt_target.config.scenario import load_scenario

    scenario = load_scenario()
    plant_spin_us = scenario.graph.clock.spin_us

    started = []

    class Witness:
        def __init__(self, cpu, priority, interval_us, phase_us):
            self.cpu, self.priority, self.interval_us, self.phase_us = cpu, priority, interval_us, phase_us

        def start(self):
            started.append((self.cpu, self.priority, self.interval_us))
            # Wake-ups at phase + n * interval past whole ms, releases RELEASE_PHASE_US past:
            # none in the first 100 us after a release (the plant's usual work), nor once the
            # plant has woken to spin to its release.
            phases = (self.phase_us - RELEASE_PHASE_US + np.arange(40) * self.interval_us) % 1000
            assert np.all((phases >= 100) & (phases < 1000 - plant_spin_us)), phases

    monkeypatch.setattr(beside, "CyclictestBeside", Witness)
    nodes = {"plant": NodeSettings(1, 80, role="clock"), "mpc": NodeSettings(0, 70, period_ticks=10),
             "dmdc": NodeSettings(0, 60, period_ticks=100), "recorder": NodeSettings(None, None, role="recorder")}  # fmt: skip
    config = SimpleNamespace(nodes=nodes, clock="plant", task_nodes=["plant", "mpc", "dmdc"])
    launcher = SimpleNamespace(scenario=scenario, node_names=list(nodes), config=config)
    beside.start_beside(launcher)
    assert sorted(started) == [(0, 76, 1000), (1, 81, 250)]
    assert [beside.witness_interval_us(p) for p in (500, 1000, 2000, 10_000, 100_000)] == [250, 250, 500, 1000, 1000]


def test_the_start_is_the_release_phase_past_a_whole_millisecond():
    from rt_target.runtime.launch import aligned_start_ns

    for earliest in (0, 1, 499_999, 500_000, 500_001, 7_000_123_456):
        t0 = aligned_start_ns(earliest)
        assert t0 >= earliest and t0 - earliest < 1_000_000 and t0 % 1_000_000 == 500_000, earliest


def test_a_late_wake_up_below_the_stall_bar_excuses_nothing():
    t0 = 1_000_000_000_000
    release, end, ran = plant_timing(10_000, [5000])
    beside = {"interval_us": 250, "spike_end_ns": [int(release[5000]) + 300_000], "spike_latency_us": [150]}
    assert attribute_misses(release, end, ran, PERIOD_NS, beside)["ours"] == 1  # the bar: STALL_US (200)
    found = attribute_misses(release, end, ran, PERIOD_NS, beside, stall_us=100)
    assert found["machine"] == 1 and found["stall_us"] == 100


def test_each_miss_left_ours_says_where_its_time_went(tmp_path):
    from rt_target.witness.beside import explain_ours
    from rt_target.reports.tables import ours_explained_lines

    n = 2000
    release, end, ran = plant_timing(n, [1500])
    wake = release.copy()
    wake[1500] += 300_000  # woke 300 us late, then worked 900 us, 400 of them on the CPU
    start, end[1500] = wake.copy(), wake[1500] + 900_000
    cpu = np.full(n, 25_000)
    cpu[1500] = 400_000
    preempted = np.zeros(n, dtype=np.int32)
    preempted[1500] = 3
    np.savez(tmp_path / "plant.npz", timing_release_ns=release, timing_wake_ns=wake, timing_start_ns=start,
             timing_end_ns=end, timing_ran=ran, timing_period_ns=np.int64(PERIOD_NS), timing_cpu_ns=cpu,
             timing_involuntary_switches=preempted)  # fmt: skip
    beside = {"interval_us": 250, "spike_end_ns": [int(release[1500]) + 200_000, int(release[1000])],
              "spike_latency_us": [180, 5000]}  # fmt: skip
    told = attribute_misses(release, end, ran, PERIOD_NS, beside)
    assert told["ours_first_steps"] == [1500]
    (e,) = explain_ours(tmp_path, "plant", told["ours_first_steps"], beside)
    assert (e["latency_us"], e["tet_us"], e["cpu_us"], e["usual_cpu_us"]) == (300, 900, 400, 25)
    assert e["preempted"] == 3 and e["overrun_us"] == 200
    assert e["witness_latest_wakeup_us"] == 180  # the nearby one, not the 5 ms stall 0.5 s before
    (line,) = ours_explained_lines([e], 200)
    assert "woke 300 us late" in line and "CPU 400 us from its wake-up, usually 25" in line and "180 us late" in line
    # A log from before the accounting explains nothing, and says nothing wrong.
    np.savez(tmp_path / "plant.npz", timing_release_ns=release, timing_end_ns=end)
    assert explain_ours(tmp_path, "plant", [1500], beside) == []
