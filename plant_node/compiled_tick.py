"""The real-time plant's whole tick in one compiled call, where it can be.

Why: the plant's 1 kHz tick in Python (measurement, references, command choice, the
tick's record and its row writes around the compiled Heun step) ran 15-30 us of
interpreted code a tick, and a tick that finds its core's caches cold stretches with the
code it walks (docs/soak.md, "What a miss of ours looks like"). `CompiledTick` (_plant_tick.c) does
all of it in C over a few hundred bytes.

It flies what `PlantTask.step` flies, bit for bit (tests/test_compiled_tick.py): what is a
pure function of time comes to it as tables computed by the Python code itself (the
noise of every tick, the open-loop commands, the roll-command table), and the rest is the
Python arithmetic in Python's order. The lockstep simulator keeps calling `PlantTask.step`.
"""

from __future__ import annotations

import numpy as np

from plant_node.plant import COMPILED_STEP_MISSING
from plant_node.task import PlantTask

try:  # built with the compiled plant step (pyproject.toml)
    from plant_node._plant_tick import CompiledTick
except ImportError:
    CompiledTick = None

# The record columns the tick writes, in the order CompiledTick takes them.
COLUMNS = ("phase", "mpc_applied", "state", "measurement", "command", "reference")


def compiled_tick_for(task: PlantTask, columns: dict[str, np.ndarray], n_ticks: int):
    """(the compiled tick writing into `columns`, "") or (None, why the Python tick runs)."""
    if CompiledTick is None:
        return None, f"not built ({COMPILED_STEP_MISSING})"
    if task.plant.implementation != "compiled":
        return None, "the plant steps in Python"
    if task.actuator_offset is not None:
        return None, "an actuator input offset (margins) runs in the Python tick"
    scenario, dt_s = task.scenario, task.scenario.tick_s
    open_loop_ticks = min(scenario.control_start_tick, n_ticks)
    open_loop = np.array([task.open_loop.at(k * dt_s) for k in range(open_loop_ticks)], dtype=float).reshape(-1, 2)
    control_start_s, beta_com, edges, p_com = task.references.table()
    views = [columns[name][:n_ticks] for name in COLUMNS]
    views += [task.plant.noise.table(n_ticks), open_loop, np.array(edges, dtype=float), np.array(p_com, dtype=float)]
    gains, claw_dt_s = task.claw.gains, task.claw.dt_s
    settings = (dt_s, control_start_s, beta_com, scenario.training_end_tick, scenario.control_start_tick,
                float(task.classic), gains.k_p, gains.k_p_int, gains.k_r, gains.k_beta,
                gains.k_beta_int, gains.k_ari, claw_dt_s, *task.supervisor.departure_limits)  # fmt: skip
    start = task.initial_state()
    initial = (*start.plant, start.claw.p_error_integral, start.claw.beta_error_integral, *start.command)
    return CompiledTick(task.plant.compiled, views, settings, initial), ""
