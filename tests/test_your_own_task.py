"""docs/your-own-task.md works as printed: its controller and scenario, copied out of the
page, fly in the lockstep engine, and its test snippet runs."""

import re
import runpy
import shutil
from pathlib import Path

import numpy as np
import pytest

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
