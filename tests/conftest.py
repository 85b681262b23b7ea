import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """The quick loop, `pytest -m "not realtime"` (units and lockstep flights, no real-time
    process), spreads over every core with pytest-xdist when it is installed. A run with the
    real-time tests stays in one process: they judge deadlines on CPUs no other test may
    share. `-n 0` keeps the quick loop in one process too."""
    if "PYTEST_XDIST_WORKER" in os.environ or hasattr(config, "workerinput"):
        return  # a worker itself
    if (config.getoption("markexpr", "") == "not realtime" and config.pluginmanager.hasplugin("xdist")
            and config.getoption("numprocesses", None) is None and (os.cpu_count() or 1) > 1):  # fmt: skip
        config.option.numprocesses = os.cpu_count()


@pytest.fixture(scope="session")
def default_scenario():
    from rt_target.config.scenario import load_scenario

    return load_scenario()


@pytest.fixture(scope="session")
def classic_run(default_scenario):
    """The default 70 s scenario flown by the classical law, clean data (shared: ~1-2 s)."""
    from rt_target.sim.engine import simulate

    return simulate(default_scenario, "classic")


@pytest.fixture(scope="session")
def mpc_run(default_scenario):
    """The default 70 s scenario flown by the MPC on the DMDc's model, clean data (shared)."""
    from rt_target.sim.engine import simulate

    return simulate(default_scenario, "mpc")
