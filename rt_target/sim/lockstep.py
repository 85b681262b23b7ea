"""The lockstep simulator: every task in one process, in simulated time, as fast as it goes.

It is one of two schedulers of the same step components (the other is the real-time
runtime). Per plant tick k, in this order:
1. the MPC command due at k (from the MPC step released at k - N_mpc), if any, goes
   to the plant; a model update due at or before k goes to the MPC;
2. the plant task steps: measures y_k, applies u_k, advances x_k -> x_{k+1};
3. at a DMDc release, the DMDc task gets the frame of ticks (k - N_dmdc, k];
4. at an MPC release, the MPC task gets the sample of tick k; its command is due at
   k + N_mpc.
The real-time processes keep exactly this data flow, so with no deadline missed they
produce the same trajectories. A departure (plant_node/supervision.py) ends the run at
its tick, as it ends a real-time run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from plant_node.task import PlantTask
from rt_target.core.rate_transition import MeasurementFrame, RateTransition
from rt_target.config.scenario import Scenario
from rt_target.core.signals import DmdcFrame, ModelUpdate, MpcSample
from plant_node.trace import Trace, TraceBuilder


@dataclass
class SimResult:
    scenario: Scenario
    controller: str
    trace: Trace
    wall_s: float
    model_updates: list[ModelUpdate] = field(default_factory=list)
    mpc_commands: list = field(default_factory=list)
    identification: dict | None = None
    plant_state: object = None  # the plant task's final state (supervision, departure)
    mpc_report: dict | None = None

    @property
    def sim_s(self) -> float:
        return len(self.trace) * self.trace.dt_s


def make_tasks(scenario: Scenario, controller: str):
    """(plant task, dmdc task or None, mpc task or None) for a controller choice."""
    plant = PlantTask(scenario, controller)
    if controller != "mpc":
        return plant, None, None
    from dmdc_node.task import DmdcTask
    from mpc_node.task import MpcTask

    return plant, DmdcTask(scenario), MpcTask(scenario)


def simulate(
    scenario: Scenario,
    controller: str | None = None,
    progress: Callable[[float, float], None] | None = None,
    end_tick: int | None = None,
) -> SimResult:
    """Run the scenario in lockstep. `progress(sim_s, end_s)` is called about once per
    simulated second."""
    controller = controller or scenario.controller
    plant_task, dmdc_task, mpc_task = make_tasks(scenario, controller)
    n_ticks = scenario.total_ticks if end_tick is None else end_tick
    mpc_rt = RateTransition(scenario.mpc_period_ticks)
    dmdc_frames = MeasurementFrame(scenario.dmdc_period_ticks, 6)
    builder = TraceBuilder(scenario.plant_dt_s)
    state = plant_task.initial_state()
    dmdc_state = dmdc_task.initial_state() if dmdc_task else None
    mpc_state = mpc_task.initial_state() if mpc_task else None
    due_commands: dict[int, tuple[float, float]] = {}
    pending_models: list[ModelUpdate] = []
    result = SimResult(scenario, controller, None, 0.0)  # type: ignore[arg-type]
    progress_every = scenario.rates.plant_hz

    started = time.perf_counter()
    for k in range(n_ticks):
        state, record = plant_task.step(state, due_commands.pop(k, None))
        builder.add(record)
        if dmdc_task is not None:
            frame = dmdc_frames.push(k, record.measurement)
            if frame is not None:
                dmdc_state, update = dmdc_task.step(dmdc_state, DmdcFrame(k, record.phase, frame))
                if update is not None:
                    pending_models.append(update)
                    result.model_updates.append(update)
        if mpc_task is not None and mpc_rt.is_release(k):
            model = None
            while pending_models and pending_models[0].effective_tick <= k:
                model = pending_models.pop(0)
            sample = MpcSample(
                k, record.phase, record.measurement.states, record.command, record.p_com, record.beta_com
            )
            mpc_state, command = mpc_task.step(mpc_state, sample, model)
            if command is not None:
                due_commands[command.effective_tick] = command.command
                result.mpc_commands.append(command)
        if progress is not None and k % progress_every == 0:
            progress(k * scenario.plant_dt_s, n_ticks * scenario.plant_dt_s)
        if state.departure is not None:
            break
    result.wall_s = time.perf_counter() - started
    result.trace = builder.build()
    result.plant_state = state
    if dmdc_task is not None:
        result.identification = dmdc_task.report(dmdc_state)
    if mpc_task is not None:
        result.mpc_report = mpc_task.report(mpc_state)
    return result
