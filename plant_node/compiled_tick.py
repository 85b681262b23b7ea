"""The plant's whole tick in one compiled call, where it can be.

Why: the plant's 1 kHz tick in Python (measurement, references, command choice, the
tick's record and its row writes around the compiled Heun step) ran 15-30 us of
interpreted code a tick, and a tick that finds its core's caches cold stretches with the
code it walks (docs/soak.md, "What a miss of ours looks like"). `CompiledTick` (_plant_tick.c) does
all of it in C over a few hundred bytes, and `CompiledTick.run` many ticks in one call.

It flies what `PlantTask.step` flies, bit for bit (tests/test_compiled_tick.py): what is a
pure function of time comes to it as tables computed by the Python code itself (the
noise of every tick, the open-loop commands, the roll-command table), and the rest is the
Python arithmetic in Python's order. The real-time plant ticks it one tick a call
(plant_node/realtime.py); the lockstep engine flies it in batches between the other
tasks' releases (plant_node/lockstep.py).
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


def compiled_tick_for(task: PlantTask, columns: dict[str, np.ndarray], n_ticks: int, state=None):
    """(the compiled tick writing into `columns`, "") or (None, why the Python tick runs).

    `state`: the task's state before the first tick flown (default: its initial state);
    the columns' row 0 is that tick's, and they hold the ticks up to `n_ticks` - 1."""
    if CompiledTick is None:
        return None, f"not built ({COMPILED_STEP_MISSING})"
    if not hasattr(CompiledTick, "run"):  # an install that predates the batches: its C lacks them
        return None, "built from an older plant_node/_plant_tick.c: reinstall (make, or pip install -e .)"
    if task.plant.implementation != "compiled" or getattr(task.changed_plant, "implementation", "compiled") != "compiled":
        return None, "the plant steps in Python"
    state = task.initial_state() if state is None else state
    first = state.tick
    scenario, dt_s = task.scenario, task.scenario.tick_s
    open_loop = task.open_loop.table(first, min(scenario.control_start_tick, n_ticks), dt_s)
    control_start_s, beta_com, edges, p_com = task.references.table()
    views = [columns[name][: n_ticks - first] for name in COLUMNS]
    views += [task.plant.noise.table(n_ticks, first), open_loop, np.array(edges, dtype=float),
              np.array(p_com, dtype=float)]  # fmt: skip
    gains, claw_dt_s = task.claw.gains, task.claw.dt_s
    settings = (dt_s, control_start_s, beta_com, scenario.training_end_tick, scenario.control_start_tick,
                float(task.classic), gains.k_p, gains.k_p_int, gains.k_r, gains.k_beta,
                gains.k_beta_int, gains.k_ari, claw_dt_s, *task.supervisor.departure_limits)  # fmt: skip
    initial = (*state.plant, state.claw.p_error_integral, state.claw.beta_error_integral, *state.command)
    tick = CompiledTick(task.plant.compiled, views, settings, initial, first)
    if task.changed_plant is not None:
        tick.change(task.changed_plant.compiled, task.change_tick)
    if (offset := task.actuator_offset) is not None:
        tick.offset(offset.gain, offset.delay_ticks, offset.from_tick, state.offset_history)
    return tick, ""
