import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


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
