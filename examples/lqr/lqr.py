"""An LQR with integral action, designed on the discovered model, in the MPC's place.

A task of the target (rt_target.core.task): at 100 Hz it reads the plant's sample and the
latest model the identifier published, and writes a surface command that acts one period
later, as the MPC does. Nothing else of the target knows it: its scenario (scenario.toml
beside this file) puts it in the graph and points the plant's command input at it.

The design, redone whenever a model arrives (never in a control step):
- the identifier's model is discrete at its own 0.1 s; the LQR runs every 10 ms, so the
  model is taken to continuous time (the matrix logarithm) and held at 10 ms (ZOH);
- the states are [beta, p, r, phi] and two integrals of the tracking errors, of sideslip
  and of roll rate: z_beta += dt (beta_com - beta), z_p += dt (p_com - p), so that the
  model's errors leave no steady offset;
- u = -K [x - x_ref; z], x_ref = [beta_com, p_com, 0, 0], K the discrete LQR gain of (A, B) augmented with the integrators, from
  scipy.linalg.solve_discrete_are with the weights of the scenario's [lqr] table;
- the command is kept within the actuators' position limits and moves at most their rate
  limits per period from the command in effect (the MPC's own last guard,
  mpc_node.limiter.limit_command); while a surface is held at its limit, the integrals
  stop (no wind-up).
Deterministic: the same samples and models give the same commands bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import linalg

from mpc_node.limiter import limit_command
from rt_target.core.signals import MpcCommand
from rt_target.core.task import Input, entry_of

BETA, P = 0, 1  # measured state indices [beta, p, r, phi]


@dataclass(frozen=True)
class LqrConfig:
    state_weights: tuple[float, ...]  # beta, p, r, phi
    integral_weights: tuple[float, float]  # the integrals of the beta and p errors
    input_weights: tuple[float, float]  # da, dr
    input_limits_deg: tuple[float, float]
    rate_limits_dps: tuple[float, float]


@dataclass(frozen=True)
class LqrState:
    gain: np.ndarray | None = None  # K (2, 6), of the model in use
    model_step: int | None = None
    integral: tuple[float, float] = (0.0, 0.0)  # z_beta, z_p
    last_command: tuple[float, float] | None = None
    commands: int = 0
    steps_without_model: int = 0
    rejected_models: int = 0
    note: str = "inactive: before the control phase"


class LqrTask:
    inputs = {"sample": Input("sample", "trigger"), "model": Input("model", "latest")}
    outputs = {"command": "command"}
    config_table = "lqr"

    @staticmethod
    def parse_config(reader, entry, graph) -> LqrConfig:
        config = LqrConfig(
            reader.vector("state_weights", 4, non_negative=True),
            reader.vector("integral_weights", 2, non_negative=True),
            reader.vector("input_weights", 2, positive=True),
            reader.vector("input_limits_deg", 2, positive=True),
            reader.vector("rate_limits_dps", 2, positive=True),
        )
        reader.done()
        return config

    def __init__(self, scenario, entry=None):
        entry = entry_of(scenario, LqrTask, entry)
        self.name = entry.name
        self.period_ticks = entry.period_ticks
        self.dt_s = entry.period_ticks * scenario.tick_s
        self.config = scenario.config_of(entry.name)
        self.control_start_tick = scenario.control_start_tick
        self.u_max = np.radians(self.config.input_limits_deg)
        self.step_max = np.radians(self.config.rate_limits_dps) * self.dt_s

    def initial_state(self) -> LqrState:
        return LqrState()

    def design(self, model) -> np.ndarray:
        """K of the discrete LQR on the model held at this task's period, with the integrators."""
        held = model.to_continuous().discretize(self.dt_s) if abs(model.dt_s - self.dt_s) > 1e-12 else model
        A, B = held.A, held.B
        n, m = A.shape[0], B.shape[1]
        # z_next = z + dt * (reference - C x): C picks beta and p.
        A_aug = np.zeros((n + 2, n + 2))
        A_aug[:n, :n] = A
        A_aug[n:, n:] = np.eye(2)
        A_aug[n, BETA] = -self.dt_s
        A_aug[n + 1, P] = -self.dt_s
        B_aug = np.vstack([B, np.zeros((2, m))])
        Q = np.diag([*self.config.state_weights, *self.config.integral_weights])
        R = np.diag(self.config.input_weights)
        S = linalg.solve_discrete_are(A_aug, B_aug, Q, R)
        return np.linalg.solve(R + B_aug.T @ S @ B_aug, B_aug.T @ S @ A_aug)

    def step(self, state: LqrState, inputs) -> tuple[LqrState, dict]:
        sample, update, release = inputs["sample"], inputs.get("model"), inputs["release"]
        if update is not None:
            try:
                state = replace(state, gain=self.design(update.model), model_step=update.step)
            except (ValueError, np.linalg.LinAlgError) as exc:  # no stabilising design: keep the last
                state = replace(state, rejected_models=state.rejected_models + 1,
                                note=f"model of step {update.step} rejected: {exc}")  # fmt: skip
        if release.effective_tick < self.control_start_tick:
            return state, {"command": None}
        if state.gain is None:
            return replace(state, steps_without_model=state.steps_without_model + 1,
                           note="inactive: no model has arrived"), {"command": None}  # fmt: skip
        x = np.asarray(sample.y, dtype=float)
        if not np.all(np.isfinite(x)):  # hold: never let a NaN into the integrals
            return state, {"command": None}
        z_beta, z_p = state.integral
        z = np.array([z_beta + self.dt_s * (sample.beta_com - x[BETA]), z_p + self.dt_s * (sample.p_com - x[P])])
        error = x.copy()
        error[BETA] -= sample.beta_com
        error[P] -= sample.p_com
        wanted = -state.gain @ np.concatenate([error, z])
        command, _ = limit_command(wanted, sample.applied_command, self.u_max, self.step_max)
        if np.any(np.abs(command) >= self.u_max):
            z = np.array(state.integral)  # a surface at its stop: the integrals wait
        state = replace(state, integral=(float(z[0]), float(z[1])), last_command=tuple(map(float, command)),
                        commands=state.commands + 1, note="active")  # fmt: skip
        out = MpcCommand(release.step, release.effective_tick, (float(command[0]), float(command[1])))
        return state, {"command": out}

    @staticmethod
    def report(state: LqrState) -> dict:
        return {
            "model_step": state.model_step,
            "commands": state.commands,
            "steps_without_model": state.steps_without_model,
            "rejected_models": state.rejected_models,
            "gain": None if state.gain is None else np.round(state.gain, 6).tolist(),
            "note": state.note,
        }
