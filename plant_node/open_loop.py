"""The plant flown open loop through the default excitation: the rows an identifier learns from.

What an identifier receives in a run's training and validation phases, without a run:
for studies of identification methods (tools/dmdc_ablation.py) and their tests.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from plant_node.aircraft import AircraftParams
from plant_node.plant import Plant
from plant_node.task import PlantTask


def open_loop_rows(scenario, source: str = "measured", linear_aircraft: bool = False) -> np.ndarray:
    """Rows [beta, p, r, phi, da, dr] per tick of the open-loop flight up to the control phase.

    source "measured": what an identifier receives; "ideal": the true states and deflections.
    linear_aircraft: the plant with the nonlinear terms removed (AircraftParams.nonlinear),
    whose exact linear model is the trim Jacobian.
    """
    if source not in ("measured", "ideal"):
        raise ValueError(f"source {source!r}: must be measured or ideal")
    task = PlantTask(scenario, controller="classic")
    if linear_aircraft:
        task.plant = Plant(replace(task.plant.params, aircraft=AircraftParams(nonlinear=False)))
    state = task.initial_state()
    rows = np.empty((scenario.control_start_tick + 1, 6))
    for k in range(rows.shape[0]):
        state, record = task.fly(state)
        x = record.state
        rows[k] = record.measurement if source == "measured" else (x[0], x[1], x[2], x[3], x[4], x[6])
    return rows
