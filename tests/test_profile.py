"""`rt-target profile`: the execution profile as a Chrome trace, read back by Perfetto's own
trace processor (tests/perfetto_wasm.py), whose spans are the recorded steps.

A recording made here (the recorder's own encoders, mcap's writer), a summary.json of a
--beside run and a scheduler trace beside it, then a real run with --trace."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perfetto_wasm import TraceProcessor
from test_tet import rt_target

ROOT = Path(__file__).resolve().parents[1]
SHORT = str(ROOT / "tests/scenarios/short.toml")
T0 = 7_000_000_000_000  # the run's t0 on CLOCK_MONOTONIC
PIDS = {"launcher": 900, "plant": 901, "mpc": 902}
PERIODS = {"plant": 1_000_000, "mpc": 10_000_000}


def _plant_steps(n=40):
    steps = np.arange(n)
    release = T0 + steps * PERIODS["plant"]
    wake = release + 3_000
    start = wake
    end = start + 25_000 + (steps % 7) * 1_111
    end[12] = release[12] + 1_400_000  # a miss; the step after it starts late (catch_up) but makes its deadline
    end[30] = release[30] + 1_200_000  # another
    for late in (13, 31):
        wake[late] = start[late] = end[late - 1] + 10_000
        end[late] = start[late] + 25_000
    end[5] = start[5] + 60_000
    cpu = (end - wake) - 2_000
    cpu[5] = (end[5] - wake[5]) - 31_000  # preempted inside step 5 (the scheduler trace says by whom)
    return {"step": steps, "ran": np.ones(n, bool), "release_ns": release, "wake_ns": wake, "start_ns": start,
            "end_ns": end, "cpu_ns": cpu, "involuntary_switches": (steps == 5).astype(int)}  # fmt: skip


def _mpc_steps(n=4):
    steps = np.arange(n)
    release = T0 + 500_000 + steps * PERIODS["mpc"]
    wake = release + 40_000
    start = wake + 300_000  # it waited for its sample
    end = start + 900_000
    ran = np.ones(n, bool)
    ran[2] = False  # skipped: a miss with no timing
    solve_start, solve_end = start + 200_000, start + 600_000
    return {"step": steps, "ran": ran, "release_ns": release, "wake_ns": wake, "start_ns": start, "end_ns": end,
            "cpu_ns": end - wake - 5_000, "involuntary_switches": np.zeros(n, int),
            "phase_solve_start_ns": np.where(steps == 0, 0, solve_start),  # step 0: no model yet, no solve
            "phase_solve_end_ns": np.where(steps == 0, 0, solve_end),
            "phase_solve_total_ns": np.where(steps == 0, 0, solve_end - solve_start)}  # fmt: skip


def write_recording(directory: Path) -> Path:
    """A run.mcap as the recorder writes one, of a plant on CPU 1 and an MPC on CPU 0."""
    from mcap.writer import Writer

    from rt_target.recording import schemas

    directory.mkdir(parents=True, exist_ok=True)
    nodes = {"plant": {"role": "clock", "cpu": 1, "period_ticks": 1},
             "mpc": {"role": "task", "cpu": 0, "period_ticks": 10}}  # fmt: skip
    path = directory / "run.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("rt_target.TaskTiming", "jsonschema",
                                        json.dumps(schemas.SCHEMAS["rt_target.TaskTiming"]).encode())  # fmt: skip
        writer.add_metadata("run", {"run_id": "feedc0de", "tick_ns": "1000000", "end_tick": "40",
                                    "run_config": json.dumps({"nodes": nodes})})  # fmt: skip
        for task, rows, ticks, phases in (("plant", _plant_steps(), 1, ()), ("mpc", _mpc_steps(), 10, ("solve",))):
            channel = writer.register_channel(f"/{task}/timing", "json", schema)
            for i, data in schemas.timing_messages(task, rows, PERIODS[task], ticks, phases):
                writer.add_message(channel, int(rows["release_ns"][i]), data, int(rows["end_ns"][i]))
        writer.finish()
    (directory / "pids.json").write_text(json.dumps(PIDS))
    return path


def write_summary(directory: Path, plant_ours: list[int]) -> None:
    """The summary.json of a --beside run: the plant's episodes at steps 12 and 30, `plant_ours` of them ours."""
    told = {"plant": {"miss_episodes": 2, "machine": 2 - len(plant_ours), "ours": len(plant_ours),
                      "ours_first_steps": plant_ours}}  # fmt: skip
    (directory / "summary.json").write_text(json.dumps({"run_id": "feedc0de", "cyclictest": {"during": {"tasks": told}}}))


def write_sched(directory: Path) -> None:
    """The plant's thread off CPU 1 inside step 5 for 31 us, preempted by ksoftirqd/1, which
    ran 20 us of it, an rx thread of the MPC's process the rest; the MPC's thread blocked
    in its input wait of step 1."""
    from rt_target.recording.sched_events import SWITCH, save_trace

    plant, mpc = _plant_steps(), _mpc_steps()
    off = int(plant["start_ns"][5]) + 10_000
    rx = 955
    events = []  # (ts, cpu, kind, pid out, pid in, state)
    for k in range(len(plant["step"])):  # the plant runs each step, on CPU 1
        events += [(int(plant["wake_ns"][k]), 1, SWITCH, 0, PIDS["plant"], "R"),
                   (int(plant["end_ns"][k]), 1, SWITCH, PIDS["plant"], 0, "S")]  # fmt: skip
    events += [(off, 1, SWITCH, PIDS["plant"], 77, "R"), (off + 20_000, 1, SWITCH, 77, rx, "S"),
               (off + 31_000, 1, SWITCH, rx, PIDS["plant"], "S")]  # fmt: skip
    w, s = int(mpc["wake_ns"][1]), int(mpc["start_ns"][1])
    events += [(w, 0, SWITCH, 0, PIDS["mpc"], "R"), (w + 50_000, 0, SWITCH, PIDS["mpc"], 0, "S"),
               (s - 10_000, 0, SWITCH, 0, PIDS["mpc"], "R"), (int(mpc["end_ns"][1]), 0, SWITCH, PIDS["mpc"], 0, "S")]  # fmt: skip
    events.sort()
    columns = list(zip(*events))
    trace = {"ts_ns": np.array(columns[0], np.int64), "cpu": np.array(columns[1], np.int16),
             "kind": np.array(columns[2], np.int8), "pid": np.array(columns[3], np.int32),
             "other": np.array(columns[4], np.int32), "prio": np.zeros(len(events), np.int16),
             "other_prio": np.zeros(len(events), np.int16), "state": np.array(columns[5], "<U4"),
             "target_cpu": np.full(len(events), -1, np.int16),
             "threads": {77: ["ksoftirqd/1", 77], rx: ["rx-0", PIDS["mpc"]], PIDS["plant"]: ["python", PIDS["plant"]],
                         PIDS["mpc"]: ["python", PIDS["mpc"]], 0: ["swapper/1", -1]}}  # fmt: skip
    save_trace(directory / "sched_trace.npz", trace)


def _slices(tp, where: str = "1") -> list:
    return list(tp.query(
        "select s.ts, s.dur, s.name, s.depth, p.name as parent, t.name as thread, t.tid as tid, "
        "extract_arg(s.arg_set_id, 'args.step') as step from slice s "
        "join thread_track tt on s.track_id = tt.id join thread t using (utid) "
        f"left join slice p on s.parent_id = p.id where {where} order by s.ts"))  # fmt: skip


@pytest.fixture(scope="module")
def profiled(tmp_path_factory):
    """(directory, Perfetto's trace processor with the profile loaded)."""
    directory = tmp_path_factory.mktemp("profiled")
    write_recording(directory)
    write_summary(directory, plant_ours=[30])
    write_sched(directory)
    code, out, err = rt_target("profile", directory / "run.mcap", "--out", directory / "trace.json")
    assert code == 0, err
    return directory, TraceProcessor((directory / "trace.json").read_bytes()), out


def test_every_step_is_a_span_from_its_start_to_its_end_on_its_tasks_track(profiled):
    directory, tp, out = profiled
    for task, rows in (("plant", _plant_steps()), ("mpc", _mpc_steps())):
        spans = _slices(tp, f"s.name like 'step%' and t.tid = {PIDS[task]}")
        ran = np.flatnonzero(rows["ran"])
        assert [s.step for s in spans] == ran.tolist()
        assert [(s.ts, s.dur) for s in spans] == [(int(rows["start_ns"][i]) - T0, int(rows["end_ns"][i] - rows["start_ns"][i]))
                                                  for i in ran]  # fmt: skip
        assert {s.thread.split(" ")[0] for s in spans} == {task}
    marks = {(r.name, r.n) for r in tp.query("select name, count(*) as n from slice where dur = 0 group by name")}
    assert ("release", 44) in marks and ("deadline", 44) in marks  # every step of both, skipped ones too
    deadlines = _slices(tp, f"s.name = 'deadline' and t.tid = {PIDS['mpc']}")
    assert [d.ts for d in deadlines] == [500_000 + (k + 1) * PERIODS["mpc"] for k in range(4)]


def test_the_mpcs_solve_is_a_span_inside_its_step(profiled):
    _, tp, _ = profiled
    rows = _mpc_steps()
    solves = _slices(tp, "s.name = 'solve'")
    assert [s.step for s in solves] == [1, 3]  # not step 0 (no solve), nor the skipped step 2
    for s in solves:
        assert s.parent == "step" and s.depth == 1
        assert (s.ts, s.dur) == (int(rows["phase_solve_start_ns"][s.step]) - T0, 400_000)


def test_misses_are_flagged_ours_or_the_machines_as_the_summary_beside_says(profiled):
    _, tp, out = profiled
    names = {s.step: s.name for s in _slices(tp, f"s.name like 'step%' and t.tid = {PIDS['plant']}")}
    assert names[12] == "step MISSED (the machine's)"
    assert names[30] == "step MISSED (ours)"
    assert {n for k, n in names.items() if k not in (12, 30)} == {"step"}
    skipped = _slices(tp, "s.name like 'skipped%'")
    assert [(s.name, s.step) for s in skipped] == [("skipped", 2)]  # the MPC's: no attribution for it beside
    assert "plant: 40 step spans, 0 skipped; misses: 1 ours, 1 the machine's" in out


def test_a_preemption_inside_a_step_shows_who_took_the_cpu(profiled):
    _, tp, out = profiled
    plant = _plant_steps()
    off = _slices(tp, "s.name like 'preempted%' or s.name = 'blocked'")
    assert [(o.name, o.parent, o.step) for o in off] == [("preempted by ksoftirqd/1", "step", 5), ("blocked", "input wait", 1)]
    preempted = off[0]
    assert (preempted.ts, preempted.dur) == (int(plant["start_ns"][5]) + 10_000 - T0, 31_000)
    # the step's wall time less its CPU time, as recorded: the stretch off the CPU is all of it
    assert preempted.dur == (plant["end_ns"][5] - plant["wake_ns"][5]) - plant["cpu_ns"][5]
    ran = {r.name: r.dur for r in _slices(tp, f"t.tid = 1000001 and s.ts >= {preempted.ts} "
                                              f"and s.ts < {preempted.ts + preempted.dur}")}  # fmt: skip
    assert ran == {"ksoftirqd/1": 20_000, "rx-0 (mpc)": 11_000}
    assert "plant: 1 stretches off the CPU inside steps (1 preempted, 0 blocked)" in out


def test_without_a_summary_or_a_trace_beside_misses_are_unattributed_and_no_preemption_is_shown(tmp_path):
    write_recording(tmp_path)
    code, out, err = rt_target("profile", tmp_path / "run.mcap")
    assert code == 0, err
    tp = TraceProcessor((tmp_path / "trace.json").read_bytes())
    assert {s.name for s in _slices(tp, "s.name like 'step%'")} == {"step", "step MISSED"}
    assert not _slices(tp, "s.name like 'preempted%'")
    cpu_1 = _slices(tp, "t.tid = 1000001")  # the CPU track: the plant's steps, from the recording alone
    assert len(cpu_1) == 40 and {s.name for s in cpu_1} == {"plant"}
    assert "no scheduler events beside" in out


def test_a_missing_scheduler_file_named_on_the_command_line_is_a_usage_error(tmp_path):
    write_recording(tmp_path)
    code, out, err = rt_target("profile", tmp_path / "run.mcap", "--sched", tmp_path / "nope.npz")
    assert code == 2 and err.strip().count("\n") == 0 and "nope.npz: no such file" in err


def test_the_kernels_text_of_sched_switch_and_sched_wakeup_is_parsed_with_thread_groups():
    from rt_target.recording.sched_events import SWITCH, WAKEUP
    from rt_target.witness.sched_trace import parse_trace

    text = """# tracer: nop
          <idle>-0       (-------) [001] d..2.  6940.552737: sched_switch: prev_comm=swapper/1 prev_pid=0 prev_prio=120 prev_state=R ==> next_comm=rx-0 next_pid=25972 next_prio=120
            rx-0-25972   (  25968) [001] d..2.  6940.552810: sched_switch: prev_comm=rx-0 prev_pid=25972 prev_prio=120 prev_state=S ==> next_comm=python next_pid=25959 next_prio=19
          python-25959   (  25959) [001] d..3.  6940.554275: sched_wakeup: comm=kworker/1:2 pid=88 prio=120 target_cpu=001
          python-25959   (  25959) [001] .....  6940.554300: tracing_mark_write: rt-target monotonic_ns=6940554290000
"""
    trace = parse_trace(text.splitlines(True))
    assert trace["ts_ns"].tolist() == [6940552737000, 6940552810000, 6940554275000]
    assert trace["kind"].tolist() == [SWITCH, SWITCH, WAKEUP]
    assert trace["pid"].tolist() == [0, 25972, 88] and trace["other"].tolist() == [25972, 25959, 25959]
    assert trace["state"].tolist() == ["R", "S", ""] and trace["target_cpu"].tolist() == [-1, -1, 1]
    assert trace["threads"][25972] == ["rx-0", 25968] and trace["threads"][88] == ["kworker/1:2", -1]
    assert trace["marker_lag_us"] == [10.0]


@pytest.mark.realtime
def test_a_traced_run_profiles_to_spans_equal_its_tets_whose_preemptions_account_for_wall_less_cpu(tmp_path):
    """A real 6 s run with --trace: Perfetto reads every step back at its recorded start and
    TET, the MPC's solves inside its steps; and where a step's thread was off its CPU for a
    while (wall - CPU time from wake-up >= 50 us), the stretches off the CPU that the
    scheduler's switches show inside it add up to that gap, within 10 us + 10 % (what the
    kernel's microsecond timestamps, its interrupts, which count in neither, and the loop's
    two clock reads around the step leave)."""
    if os.geteuid() != 0:
        pytest.skip("--trace needs root")
    from rt_target.recording.messages import load
    from rt_target.witness.sched_trace import SchedTraceUnavailable, check_available

    try:
        check_available()
    except SchedTraceUnavailable as exc:
        pytest.skip(str(exc))
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", SHORT, "--trace", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=180, cwd=ROOT)  # fmt: skip
    from realrun import ended_well

    assert ended_well(proc.returncode, tmp_path), proc.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sched_trace"]["available"] and summary["sched_trace"]["sched_switch"] > 0
    code, out, err = rt_target("profile", tmp_path / "run.mcap")
    assert code == 0, err
    tp = TraceProcessor((tmp_path / "trace.json").read_bytes())
    loaded = load(tmp_path / "run.mcap")
    pids = json.loads((tmp_path / "pids.json").read_text())
    t0 = loaded.topics["/plant/timing"][0].data["release_ns"]
    checked = 0
    for task in ("plant", "mpc", "dmdc"):
        rows = {m.data["step"]: m.data for m in loaded.topics[f"/{task}/timing"]}
        spans = {s.step: s for s in _slices(tp, f"s.name like 'step%' and t.tid = {pids[task]}")}
        assert set(spans) == set(rows)
        assert all((spans[k].ts, spans[k].dur) == (r["start_ns"] - t0, r["end_ns"] - r["start_ns"]) for k, r in rows.items())
        off = {}
        for s in _slices(tp, f"t.tid = {pids[task]} and (s.name like 'preempted%' or s.name = 'blocked')"):
            off[s.step] = off.get(s.step, 0) + s.dur
        whole_until = summary["sched_trace"]["whole_until_ns"]
        for k, r in rows.items():
            gap = r["end_ns"] - r["wake_ns"] - r["cpu_ns"]
            if gap >= 50_000 and r["end_ns"] <= whole_until:
                assert abs(off.get(k, 0) - gap) <= 10_000 + 0.1 * gap, (task, k, off.get(k, 0), gap, r)
                checked += 1
    solves = _slices(tp, f"s.name = 'solve' and t.tid = {pids['mpc']}")
    assert solves and all(s.parent == "step" for s in solves)
    print(f"{checked} steps with wall - CPU >= 50 us checked against their stretches off the CPU")
