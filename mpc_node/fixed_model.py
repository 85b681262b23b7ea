"""The MPC in lockstep with a model given up front instead of one discovered by DMDc.

`FixedModelSource` plays the DMDc task's part: it publishes one model (by default the
true discrete model, `plant_node.linearize.true_discrete_model`) at the end of
training, effective one DMDc period later, exactly when a discovered model would be.
`simulate_with_fixed_model` runs `rt_target.sim.lockstep.simulate` with it, so the MPC's own
closed-loop figures can be measured apart from identification errors.
"""

from __future__ import annotations

from unittest import mock

import rt_target.sim.lockstep as lockstep
from mpc_node.task import MpcTask
from plant_node.linearize import true_discrete_model
from plant_node.task import PlantTask
from rt_target.core.signals import ModelUpdate


class FixedModelSource:
    """A stand-in DMDc task: one ModelUpdate with `model` at the training end tick."""

    def __init__(self, scenario, model=None):
        self.tick = scenario.training_end_tick
        model = model if model is not None else true_discrete_model(scenario.mpc.ts_s)
        self.update = ModelUpdate(
            self.tick // scenario.dmdc_period_ticks,
            self.tick + scenario.dmdc_period_ticks,
            model,
            {"source": "fixed model"},
        )

    def initial_state(self):
        return None

    def step(self, state, frame):
        return state, (self.update if frame.tick == self.tick else None)

    def report(self, state):
        return {"source": "fixed model", "model": self.update.model.to_dict()}


def simulate_with_fixed_model(scenario, model=None, mpc_task: MpcTask | None = None, plant_task_cls=PlantTask):
    """`lockstep.simulate(scenario, "mpc")` with `FixedModelSource` in place of the DMDc task.

    The lockstep builds its tasks with `make_tasks`; that one name is swapped for the
    duration of the call (the simulator's data flow is untouched).
    """
    mpc_task = mpc_task if mpc_task is not None else MpcTask(scenario)

    def make_tasks(sc, controller):
        return plant_task_cls(sc, "mpc"), FixedModelSource(sc, model), mpc_task

    with mock.patch.object(lockstep, "make_tasks", make_tasks):
        return lockstep.simulate(scenario, "mpc")
