"""A model given up front in the identifier's place: the MPC apart from identification errors.

`FixedModelSource` is a task that writes "model": it publishes one model (by default the
true discrete model of the trim linearisation, `plant_node.linearize.true_discrete_model`)
at the end of training, effective one of its periods later, exactly when a discovered
model would be. Inject it in the identifier's place of a lockstep run
(`rt_target.sim.engine.simulate(scenario, tasks={"dmdc": FixedModelSource(...)})`), or
put it in a scenario's graph: its factory is "mpc_node.fixed_model:FixedModelSource".
"""

from __future__ import annotations

from plant_node.linearize import true_discrete_model
from rt_target.core.signals import ModelUpdate
from rt_target.core.task import Input


class FixedModelSource:
    """One ModelUpdate with `model` at the first release at or after the end of training."""

    inputs = {"frame": Input("frame", "trigger")}
    outputs = {"model": "model"}
    config_table = None

    def __init__(self, scenario, entry=None, model=None):
        self.name = entry.name if entry is not None else "fixed_model"
        self.period_ticks = entry.period_ticks if entry is not None else scenario.tick_hz // 10
        self.tick = -(-scenario.training_end_tick // self.period_ticks) * self.period_ticks
        self.model = model if model is not None else true_discrete_model(self.period_ticks * scenario.tick_s)

    def initial_state(self):
        return False  # published yet

    def step(self, state, inputs):
        release = inputs["release"]
        if state or release.tick < self.tick:
            return state, {"model": None}
        update = ModelUpdate(release.step, release.effective_tick, self.model, {"source": "fixed model"})
        return True, {"model": update}

    def report(self, state):
        return {"source": "fixed model", "model": self.model.to_dict(), "published": bool(state)}
