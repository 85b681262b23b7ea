"""The 100 Hz MPC task: one step component, whoever schedules it (lockstep or real time).

Per step j (released at plant tick 10j, reading that tick's sample): take a model
update if one is due (building the QP then, never in a control step), and from the
step whose command takes effect at the start of the control phase on, return the
command of MPC + integral action that takes effect one task period later. Without a
model it returns None (the plant holds its last command) and records why. It plans from
the command in effect at each sample: when that is not the one it sent (the plant held
one that missed its tick, or flew its classical law), the plan starts from what the plant
flew. No clocks, no I/O: the same inputs give the same outputs bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mpc_node.config import MpcConfig, check_against, parse_mpc
from mpc_node.controller import ControlMemory, ModelController
from mpc_node.estimator import EstimatorUnavailable, SteadyStateKalman
from plant_node.noise import NoiseSpec
from rt_target.core.linear_model import discrete_model_problem
from rt_target.core.phases import UNTIMED
from rt_target.core.signals import ModelUpdate, MpcCommand, MpcSample
from rt_target.core.rate_transition import RateTransition
from rt_target.core.task import Input, Release, entry_of


class ModelRejected(ValueError):
    """A model update the MPC cannot use (non-finite entries); the previous model stays."""


@dataclass(frozen=True)
class MpcState:
    controller: ModelController | None = None  # built from the latest usable model
    memory: ControlMemory | None = None  # None until the first active step
    model_step: int | None = None  # the DMDc step that produced the model in use
    solved: int = 0
    fallbacks: int = 0
    limiter_acts: int = 0
    steps_without_model: int = 0  # control steps that returned None for lack of a model
    # With [mpc] solver = "daqp": the steps whose QP Clarabel solved because DAQP had no
    # optimum (mpc_node/qp.py), and the last one's tick and DAQP's exit flag.
    daqp_fallbacks: int = 0
    daqp_note: str | None = None
    rejected_models: int = 0
    note: str = "inactive: before the control phase"
    # With [mpc] state_estimator = "kalman" (mpc_node/estimator.py): the filter of the
    # model in use, its estimate of the last step and the command held since.
    kalman: SteadyStateKalman | None = None
    estimate: np.ndarray | None = None
    estimate_command: tuple[float, float] | None = None
    estimator_note: str | None = None

    @property
    def model(self):
        return None if self.controller is None else self.controller.model

    def evolved(self, changes: dict) -> "MpcState":
        """`dataclasses.replace(self, **changes)` for the control step: the same new state
        without replace's per-field bookkeeping, a tenth of its cost (this class has no
        __post_init__ and no slots, so the fields are its __dict__)."""
        new = object.__new__(MpcState)
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new


class MpcTask:
    inputs = {"sample": Input("sample", "trigger"), "model": Input("model", "latest")}
    outputs = {"command": "command"}
    config_table = "mpc"
    thesis_counterpart = "MPC"
    # The QP solve, inside the step, in the execution profile: timed by the real-time node
    # only (rt_target.core.phases); UNTIMED everywhere else.
    timed_phases = ("solve",)
    phase_timer = UNTIMED

    @staticmethod
    def parse_config(reader, entry, graph) -> MpcConfig:
        return parse_mpc(reader)

    @staticmethod
    def check_scenario(scenario, entry) -> list[str]:
        """Its sample time is its model's source's period; its limits within the plant's stops."""
        graph = scenario.graph
        source = entry.inputs.get("model")
        period_s = graph[source].period_ticks * scenario.tick_s if source else None
        stops = getattr(graph.task_class(graph.clock.name), "surface_limits_deg", None)
        return check_against(entry.config or MpcTask.config_table, scenario.source, scenario.config_of(entry.name),
                             period_s, stops)  # fmt: skip

    def __init__(self, scenario, entry=None):
        entry = entry_of(scenario, MpcTask, entry)
        self.scenario = scenario
        self.name = entry.name
        self.config = scenario.config_of(entry.name)
        self.period_ticks = entry.period_ticks
        self.transition = RateTransition(self.period_ticks)
        self.period_s = self.period_ticks * scenario.tick_s
        self.control_start_tick = scenario.control_start_tick
        self.state_estimator = self.config.state_estimator
        self.sensor_sigmas = NoiseSpec(scenario.noise.case, scenario.noise.seed, scenario.noise.sigma).sigmas

    def initial_state(self) -> MpcState:
        return MpcState()

    def build_controller(self, model) -> ModelController:
        """The QP of a model; raises ModelRejected for one the MPC must not fly: the wrong
        shape or timebase, non-finite entries, an eigenvalue of A_d on the negative real
        axis (rt_target.core.linear_model.discrete_model_problem)."""
        problem = discrete_model_problem(model, len(self.config.output_weights), len(self.config.input_limits_deg),
                                         self.config.ts_s)  # fmt: skip
        if problem is not None:
            raise ModelRejected(f"the model update cannot be flown: {problem}")
        return ModelController(model, self.config, self.period_s)

    def take_model(self, state: MpcState, update: ModelUpdate) -> MpcState:
        """Checked where it is taken: a model the MPC cannot fly is dropped and counted,
        and the previous one (if any) stays."""
        try:
            controller = self.build_controller(update.model)
        except (ModelRejected, ValueError, np.linalg.LinAlgError) as exc:
            # LinAlgError: a model so unstable over the horizon that H is not numerically
            # positive definite (a wild noisy identification); flying it would be worse.
            return replace(state, rejected_models=state.rejected_models + 1,
                           note=f"model of DMDc step {update.step} rejected: {exc}")  # fmt: skip
        state = replace(state, controller=controller, model_step=update.step)
        if self.state_estimator == "kalman":
            try:
                kalman = SteadyStateKalman.design(
                    update.model, (update.report or {}).get("residual_covariance"), self.sensor_sigmas, self.period_s
                )
                state = replace(state, kalman=kalman, estimator_note=None)
            except EstimatorUnavailable as exc:  # run on the measurements, and say why
                state = replace(state, kalman=None, estimator_note=f"model of DMDc step {update.step}: {exc}")
        return state

    @staticmethod
    def _estimate(state: MpcState, sample: MpcSample) -> tuple[MpcState, tuple]:
        """The states the MPC uses: the Kalman estimate if a filter is in use, else the
        measurement. A non-finite measurement is passed on (the controller falls back)
        and leaves the estimate as it was."""
        if state.kalman is None or not np.all(np.isfinite(sample.y)):
            return state, sample.y
        if state.estimate is None:
            estimate = np.asarray(sample.y, dtype=float)
        else:
            estimate = state.kalman.update(state.estimate, state.estimate_command, sample.y)
        return replace(state, estimate=estimate, estimate_command=sample.applied_command), tuple(estimate)

    def step(self, state: MpcState, inputs) -> tuple[MpcState, dict]:
        """`inputs`: its "sample" of the release tick, the "model" now due (or None), the "release"."""
        state, command = self.decide(state, inputs["sample"], inputs.get("model"), inputs["release"])
        out = {"command": command}
        if command is not None and command.fallback:
            out["events"] = [("qp_fallback", inputs["release"].tick, {"status": command.solve_status})]
        return state, out

    def decide(self, state: MpcState, sample: MpcSample, model_update: ModelUpdate | None = None,
               release: Release | None = None) -> tuple[MpcState, MpcCommand | None]:  # fmt: skip
        """The MPC's step on its sample and model; `release` None: the one reading the sample's tick."""
        if model_update is not None:
            state = self.take_model(state, model_update)
        state, x = self._estimate(state, sample)
        if release is None:
            release = self.transition.release_at(sample.tick)
        if release.effective_tick < self.control_start_tick:
            return state, None
        if state.controller is None:
            note = "inactive: no model has arrived from the DMDc"
            return replace(state, steps_without_model=state.steps_without_model + 1, note=note), None
        controller = state.controller
        if state.memory is None:
            memory = controller.start(sample.applied_command)
        else:  # the plant may have flown something else since: plan from what is in effect
            memory = controller.follow(state.memory, sample.applied_command)
        memory, outcome = controller.step(memory, x, controller.reference(sample.p_com, sample.beta_com),
                                          self.phase_timer)  # fmt: skip
        changes = {
            "memory": memory,
            "solved": state.solved + (not outcome.fallback),
            "fallbacks": state.fallbacks + outcome.fallback,
            "limiter_acts": state.limiter_acts + outcome.limiter_acted,
            "note": (f"fallback at tick {sample.tick}: QP status {outcome.status}" if outcome.fallback else "active"),
        }
        if outcome.daqp_failure is not None:
            changes["daqp_fallbacks"] = state.daqp_fallbacks + 1
            changes["daqp_note"] = f"tick {sample.tick}: {outcome.daqp_failure}, left to Clarabel ({outcome.status})"
        state = state.evolved(changes)
        command = MpcCommand(
            release.step,
            release.effective_tick,
            (float(outcome.command[0]), float(outcome.command[1])),
            outcome.fallback,
            outcome.status,
        )
        return state, command

    def warm_up(self) -> dict:
        """A throwaway step before the real-time loop starts and memory is locked: the first
        QP imports and allocates. On the aircraft's true model and a level sample at the
        start of control; its command is the node's warm-up traffic."""
        from plant_node.linearize import true_discrete_model

        model = ModelUpdate(0, 0, true_discrete_model(self.config.ts_s), {})
        sample = MpcSample(self.control_start_tick, 2, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0)
        _, command = self.decide(self.initial_state(), sample, model)
        return {"command": command}

    @staticmethod
    def report(state: MpcState) -> dict:
        """JSON-ready counters of a run."""
        gains = state.controller.integral.gains if state.controller else None
        return {
            "model_step": state.model_step,
            "solved": state.solved,
            "fallbacks": state.fallbacks,
            "limiter_acts": state.limiter_acts,
            "solver": None if state.controller is None else state.controller.qp.solver,
            "daqp_fallbacks": state.daqp_fallbacks,
            "daqp_note": state.daqp_note,
            "steps_without_model": state.steps_without_model,
            "rejected_models": state.rejected_models,
            "state_estimator": "kalman" if state.kalman is not None else "none",
            "estimator_note": state.estimator_note,
            "integral_gains": gains,
            "note": state.note,
        }
