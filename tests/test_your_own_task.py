"""docs/your-own-task.md works as printed: its controller and scenario, copied out of the
page, fly in the lockstep engine, and its test snippet runs."""

import json
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from inprocess import cli
from rt_target.config.scenario import ScenarioError, load_scenario
from rt_target.sim.engine import simulate

ROOT = Path(__file__).resolve().parent.parent
PAGE = (ROOT / "docs" / "your-own-task.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", PAGE, flags=re.S)


@pytest.fixture
def tutorial(tmp_path, monkeypatch):
    """The page's two files in a folder of their own, and the short scenario where its
    snippet looks for it; the working directory is that folder."""
    (tmp_path / "my_controller.py").write_text(blocks("python")[0])
    (tmp_path / "scenario.toml").write_text(blocks("toml")[0])
    (tmp_path / "tests" / "scenarios").mkdir(parents=True)
    shutil.copy(ROOT / "tests" / "scenarios" / "short.toml", tmp_path / "tests" / "scenarios")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_tutorial_controller_flies_the_control_phase(tutorial):
    scenario = load_scenario([str(tutorial / "tests/scenarios/short.toml"), str(tutorial / "scenario.toml")])
    assert scenario.controller == "my_controller" and scenario.graph["my_controller"].period_ticks == 20
    assert set(scenario.graph.active_names) == {"plant", "my_controller"}
    result = simulate(scenario)
    commands = [c for c in result.outputs["my_controller"] if c is not None]
    assert commands and result.reports["my_controller"] == {"commands": len(commands)}
    assert all(c.effective_tick % 20 == 0 and c.effective_tick >= scenario.control_start_tick for c in commands)
    last_flown = commands[-2]  # the last one acts at the tick after the run's end
    assert np.array_equal(result.trace.command[last_flown.effective_tick], last_flown.command)
    # It rolls the aircraft: the roll rate follows the 30 deg/s command of the short scenario.
    assert np.degrees(np.abs(result.trace.plant_state[:, 1])).max() > 20.0


def test_the_tutorial_controller_flies_and_prints_what_the_page_shows(tutorial):
    proc = cli("sim", "--scenario", "scenario.toml")  # section 3, as printed: the default's 70 s
    assert proc.returncode == 0, proc.stdout
    data = json.loads(cli("sim", "--scenario", "scenario.toml", "--json").stdout)
    assert data["control"]["rejected_commands"] == 0 and data["control"]["reversions"] == []
    assert _steady(proc.stdout) == _steady(blocks("text")[0])


def _steady(text: str) -> str:
    """A sim's output without its wall-clock figures (they are the machine's of the moment)."""
    return re.sub(r"simulated in [0-9.]+ s wall \([0-9.]+x real time\)", "simulated in ... s wall", text).strip()


def test_the_tutorial_snippet_runs(tutorial, capsys):
    runpy.run_path(_write(tutorial / "snippet.py", blocks("python")[1]))
    printed = capsys.readouterr().out.split(maxsplit=1)
    assert int(printed[0]) > 0 and "commands" in printed[1]


def test_the_error_the_page_quotes_is_the_one_a_user_gets(tutorial):
    text = (tutorial / "scenario.toml").read_text().replace("rate_hz = 50", "rate_hz = 300")
    (tutorial / "bad.toml").write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(tutorial / "bad.toml"))
    quoted = re.search(r"`(tasks\.my_controller\.rate_hz = 300: .*?), \.\.\.`", PAGE, flags=re.S).group(1)
    assert " ".join(quoted.split()) in str(info.value)


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


# ---------------------------------------------------------------- a task of one's own, as a new user meets it
SHORT = ROOT / "tests" / "scenarios" / "short.toml"


def own_task(folder: Path, module: str, scenario: str, **siblings) -> str:
    """A user's module (my_task.py), its scenario and sibling modules in a folder of their own."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "my_task.py").write_text(module)
    for name, text in siblings.items():
        (folder / name).write_text(text)
    (folder / "scenario.toml").write_text(scenario)
    return str(folder / "scenario.toml")


def sim(*layers, json_out=True):
    """`rt-target sim` over the short scenario and `layers`: (exit status, stdout, stderr)."""
    args = ["sim", "--scenario", str(SHORT)]
    for layer in layers:
        args += ["--scenario", layer]
    proc = cli(*args, *(["--json"] if json_out else []))
    return proc.returncode, proc.stdout, proc.stderr


CONTROLLER_WITH_A_SIBLING = '''
from rt_target.core.signals import MpcCommand
from rt_target.core.task import Input

from {sibling} import K_P  # {sibling}.py, beside this file


class Proportional:
    inputs = {"sample": Input("sample", "trigger")}
    outputs = {"command": "command"}

    def __init__(self, scenario, entry):
        pass

    def initial_state(self):
        return 0

    def step(self, state, inputs):
        sample, release = inputs["sample"], inputs["release"]
        da = K_P * (sample.p_com - sample.y[1])
        return state + 1, {"command": MpcCommand(release.step, release.effective_tick, (da, 0.0))}

    def report(self, state):
        return {"commands": state}
'''

IN_THE_MPCS_PLACE = '''
[tasks.mine]
factory = "my_task.py:Proportional"
rate_hz = 50
inputs = { sample = "plant" }

[tasks.mpc]
enabled = false

[tasks.plant]
inputs = { command = "mine" }
'''


def test_a_file_factory_imports_a_sibling_module_of_its_folder(tmp_path):
    module = CONTROLLER_WITH_A_SIBLING.replace("{sibling}", "gains")
    layer = own_task(tmp_path / "mine", module, IN_THE_MPCS_PLACE, **{"gains.py": "K_P = -0.8\n"})
    code, out, err = sim(layer)
    assert code in (0, 3), err  # it flew (whether it meets Table 5.6 is the controller's business)
    assert json.loads(out)["controller"] == "mine"


def test_a_sibling_module_goes_with_the_scenario_to_a_recording_or_another_host(tmp_path):
    # What a replay or an agent unpacks must fly without the user's folder: in a fresh
    # interpreter, with the folder gone.
    from rt_target.config.bundle import bundle, unpack

    module = CONTROLLER_WITH_A_SIBLING.replace("{sibling}", "carried_gains")  # a name no other test imports
    layer = own_task(tmp_path / "mine", module, IN_THE_MPCS_PLACE, **{"carried_gains.py": "K_P = -0.8\n"})
    load_scenario([str(SHORT), layer])  # the launcher loads the scenario before it bundles it
    packed = bundle([str(SHORT), layer])
    assert set(packed[1]["modules"]) == {"my_task.py", "carried_gains.py"}
    shutil.rmtree(tmp_path / "mine")
    paths = unpack(packed, tmp_path / "elsewhere")
    script = ("import sys; from rt_target.config.scenario import load_scenario; from rt_target.sim.engine import simulate; "
              "print(simulate(load_scenario(sys.argv[1:])).reports['mine']['commands'])")
    proc = subprocess.run([sys.executable, "-c", script, *paths], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) > 0


WATCHER = '''
import math

from rt_target.core.task import Input


class SideslipWatcher:
    """Reads the plant's samples, writes nothing: the largest |beta| it saw."""

    inputs = {"sample": Input("sample", "trigger")}
    outputs = {}

    def __init__(self, scenario, entry):
        pass

    def initial_state(self):
        return 0.0

    def step(self, state, inputs):
        return max(state, abs(inputs["sample"].y[0])), {}

    def report(self, state):
        return {"max_abs_beta_deg": round(math.degrees(state), 3)}


class FrameCounter:
    """An identifier that never finds a model: it counts the frames it was given."""

    inputs = {"frame": Input("frame", "trigger")}
    outputs = {"model": "model"}

    def __init__(self, scenario, entry):
        pass

    def initial_state(self):
        return 0

    def step(self, state, inputs):
        return state + 1, {"model": None}

    def report(self, state):
        return {"frames": state}
'''

A_WATCHER = '''
[tasks.watcher]
factory = "my_task.py:SideslipWatcher"
rate_hz = 100
inputs = { sample = "plant" }
'''


def test_sim_gives_every_tasks_report_under_its_name(tmp_path):
    layer = own_task(tmp_path / "mine", WATCHER, A_WATCHER + "keep = true\n" + '''
[tasks.counter]
factory = "my_task.py:FrameCounter"
rate_hz = 10
inputs = { frame = "plant" }

[tasks.dmdc]
enabled = false

[tasks.mpc]
inputs = { model = "counter" }
''')
    code, out, err = sim(layer)
    data = json.loads(out)
    tasks = data["tasks"]
    assert set(tasks) == {"plant", "mpc", "counter", "watcher"}
    assert tasks["watcher"]["report"]["max_abs_beta_deg"] > 0.5 and tasks["watcher"]["steps"] == 600
    assert tasks["counter"]["report"] == {"frames": 60} == data["identification"]  # 6 s at 10 Hz
    assert tasks["mpc"]["report"]["steps_without_model"] > 0 and tasks["mpc"]["rate_hz"] == 100
    assert code == 3  # the MPC had no model to fly
    _, text, _ = sim(layer, json_out=False)
    assert "watcher: 600 steps at 100 Hz; report: max_abs_beta_deg " in text
    assert "counter: 60 steps at 10 Hz; report: frames 60" in text


def test_the_sim_table_speaks_of_fallbacks_only_for_a_controller_that_has_them(tutorial):
    code, text, err = sim(str(tutorial / "scenario.toml"), json_out=False)
    assert "my_controller: 300 steps at 50 Hz; report: commands " in text
    assert "fallback" not in text


def test_an_enabled_task_nobody_reads_is_left_out_in_a_line_unless_kept(tmp_path):
    layer = own_task(tmp_path / "mine", WATCHER, A_WATCHER)
    code, out, err = sim(layer)
    assert code == 0 and "watcher" not in json.loads(out)["tasks"]
    [line] = [line for line in err.splitlines() if "watcher" in line]
    assert "not run, as no running task reads them: " in line and "tasks.watcher (it writes nothing)" in line
    assert "keep = true" in line
    kept = own_task(tmp_path / "kept", WATCHER, A_WATCHER + "keep = true\n")
    code, out, err = sim(kept)
    assert code == 0 and "watcher" in json.loads(out)["tasks"] and "watcher" not in err


FAULTY = '''
from rt_target.core.signals import MpcCommand
from rt_target.core.task import Input


class Faulty:
    inputs = {"sample": Input("sample", "trigger")}
    outputs = {"command": "command"}

    def __init__(self, scenario, entry):
        pass

    def initial_state(self):
        return 0

    def step(self, state, inputs):
        release = inputs["release"]
        if state == 30:
            raise ValueError("my bug")
        return state + 1, {"command": MpcCommand(release.step, release.effective_tick, (0.0, 0.0))}

    def report(self, state):
        return {"steps": state}


class BareTuple(Faulty):
    def step(self, state, inputs):
        release = inputs["release"]
        return state + 1, {"command": (release.step, release.effective_tick, (0.0, 0.0))}
'''

FAULTY_IN_THE_MPCS_PLACE = IN_THE_MPCS_PLACE.replace("my_task.py:Proportional", "my_task.py:Faulty")
RAISE_LINE = 1 + FAULTY.splitlines().index('            raise ValueError("my bug")')
BARE_TUPLE_LINE = 1 + FAULTY.splitlines().index("    def step(self, state, inputs):", 20)


def test_a_step_that_raises_is_one_line_naming_the_task_step_tick_and_line(tmp_path):
    layer = own_task(tmp_path / "mine", FAULTY, FAULTY_IN_THE_MPCS_PLACE)
    code, out, err = sim(layer)
    assert code == 1 and out == ""
    [line] = [line for line in err.splitlines() if not line.startswith(("sim:", "rt-target sim: not run"))]
    assert "Traceback" not in err
    for fragment in ("task mine", "step 30", "tick 600", "ValueError: my bug", f"my_task.py:{RAISE_LINE}"):
        assert fragment in line, line


def test_a_step_returning_a_bare_tuple_is_one_line_naming_the_task_and_what_a_command_is(tmp_path):
    layer = own_task(tmp_path / "mine", FAULTY, FAULTY_IN_THE_MPCS_PLACE.replace(":Faulty", ":BareTuple"))
    code, out, err = sim(layer)
    assert code == 1 and "Traceback" not in err
    [line] = [line for line in err.splitlines() if not line.startswith(("sim:", "rt-target sim: not run"))]
    for fragment in ("task mine", "step 0", "tick 0", "command = (0, 20, (0.0, 0.0))", "MpcCommand",
                     f"my_task.py:{BARE_TUPLE_LINE}"):  # fmt: skip
        assert fragment in line, line


@pytest.mark.parametrize("batch_clock", [True, False])
def test_both_ways_of_ticking_the_clock_name_the_same_failure(tmp_path, batch_clock):
    from rt_target.core.task_failure import TaskFailed

    layer = own_task(tmp_path / "mine", FAULTY, FAULTY_IN_THE_MPCS_PLACE)
    with pytest.raises(TaskFailed) as info:
        simulate(load_scenario([str(SHORT), layer]), batch_clock=batch_clock)
    assert (info.value.task, info.value.step, info.value.tick) == ("mine", 30, 600)
    assert str(info.value).endswith(f"my_task.py:{RAISE_LINE} (in step)")


@pytest.mark.realtime
@pytest.mark.parametrize("task, step, what, line", [
    ("Faulty", 30, "ValueError: my bug", RAISE_LINE),
    ("BareTuple", 0, "command = (0, 20, (0.0, 0.0))", BARE_TUPLE_LINE),
])  # fmt: skip
def test_a_real_run_whose_task_fails_says_so_in_a_line_and_writes_its_summary(tmp_path, task, step, what, line):
    layer = own_task(tmp_path / "mine", FAULTY, FAULTY_IN_THE_MPCS_PLACE.replace(":Faulty", f":{task}"))
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", str(SHORT), "--scenario", layer,
                           "--out", str(out)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    [error] = [text for text in proc.stderr.splitlines() if "error:" in text]
    for fragment in ("task mine", f"step {step} (tick {20 * step})", what, f"my_task.py:{line}"):
        assert fragment in error, error
    summary = json.loads((out / "summary.json").read_text())
    assert f"step {step} (tick {20 * step})" in summary["failure"] and what in summary["failure"]
    assert what in summary["lockstep_skipped"]  # the simulation fails at the same step
    assert summary["transfers"]["mine"]["report"] == {"steps": step}
    if task == "Faulty":
        assert "Traceback" in (out / "mine.log").read_text()  # the whole story stays in the task's log


def test_a_report_that_raises_is_one_line_too(tmp_path):
    module = FAULTY + '''

class BadReport(Faulty):
    def step(self, state, inputs):
        release = inputs["release"]
        return state + 1, {"command": MpcCommand(release.step, release.effective_tick, (0.0, 0.0))}

    def report(self, state):
        return {"per_step": 1 / 0}
'''
    code, out, err = sim(own_task(tmp_path / "mine", module, FAULTY_IN_THE_MPCS_PLACE.replace(":Faulty", ":BadReport")))
    assert code == 1 and "Traceback" not in err
    assert "error: task mine failed in its report: ZeroDivisionError: division by zero, at " in err and "my_task.py:" in err


COMMAND_MONITOR = '''
from rt_target.core.task import Input


class CommandMonitor:
    """Reads the MPC's commands as they come: the largest aileron command it saw."""

    inputs = {"sample": Input("sample", "trigger"), "command": Input("command", "latest")}
    outputs = {}

    def __init__(self, scenario, entry):
        pass

    def initial_state(self):
        return (0, 0.0)

    def step(self, state, inputs):
        seen, largest = state
        command = inputs["command"]
        if command is None:
            return state, {}
        return (seen + 1, max(largest, abs(command.command[0]))), {}

    def report(self, state):
        return {"commands_seen": state[0], "max_abs_da_rad": state[1]}
'''

MONITORING_THE_MPC = '''
[tasks.monitor]
factory = "my_task.py:CommandMonitor"
rate_hz = 100
core = 0
priority = 65
keep = true
inputs = { sample = "plant", command = "mpc" }
'''


@pytest.mark.realtime
def test_a_monitor_of_the_commands_leaves_the_events_to_what_is_rare(tmp_path):
    from test_faults import events_of

    layer = own_task(tmp_path / "mine", COMMAND_MONITOR, MONITORING_THE_MPC)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "rt_target.cli", "run", "--scenario", str(SHORT), "--scenario", layer,
                           "--out", str(out)], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode in (0, 3), proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["transfers"]["monitor"]["report"]["commands_seen"] > 150  # the 2 s control phase's, at 100 Hz
    kinds = [e["kind"] for e in events_of(out)[1]]
    assert kinds.count("command_applied") == 0  # each of them a command taken as it should be: no news
    assert kinds.count("model_applied") == 1  # the MPC's one model of the short run is
