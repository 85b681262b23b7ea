"""The 1 kHz plant task: what one plant tick does, whoever schedules it.

Per tick k: measure y_k from the state x_k, choose the surface command u_k for the
phase (open-loop excitation while training and validating; the classical law, or the
MPC's command that takes effect at k, while controlling), then advance x_k -> x_{k+1}.
The MPC's commands pass the plant's supervision (plant_node/supervision.py): checked,
held, reverted from and handed back. The lockstep simulator and the real-time plant
process both call `PlantTask.step`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from plant_node.claw import ClassicalControlLaw, ClawGains, ClawState
from plant_node.excitation import OpenLoopCommands
from plant_node.noise import NoiseSpec
from plant_node.plant import Measurement, Plant, PlantParams, PlantState
from plant_node.references import References
from plant_node.supervision import CommandSupervisor, SupervisionState

PHASE_CODES = {"training": 0, "validation": 1, "control": 2}


@dataclass(frozen=True)
class PlantTaskState:
    tick: int
    plant: PlantState
    claw: ClawState
    command: tuple[float, float]
    """The surface command (rad) applied at the previous tick; held when no new one arrives."""
    offset_history: tuple = ()
    """The last commands, newest last, while an `ActuatorInputOffset` delays them (else empty)."""
    supervision: SupervisionState = SupervisionState()
    departure: tuple | None = None
    """(tick, why) of the first tick whose true state had departed (plant_node/supervision.py)."""


class PlantTick(NamedTuple):
    """Everything observable about one tick, before the state advances."""

    tick: int
    t_s: float
    phase: int
    state: PlantState  # x_k, true
    measurement: Measurement  # y_k
    command: tuple[float, float]  # u_k, held over [t_k, t_k+1)
    p_com: float
    beta_com: float
    mpc_command_applied: bool  # True when u_k is a command from the MPC that took effect at k


@dataclass(frozen=True)
class ActuatorInputOffset:
    """A gain and a transport delay between the surface command and each actuator's input
    (thesis Figure 5.14): what the robustness margins of Table 5.6 insert, one at a time.

    From plant tick `from_tick` on, actuator i receives gain[i] * u_i[k - delay_ticks[i]]
    instead of u_i[k] (its own position and rate limits still apply after it). Before
    `from_tick` the command passes unchanged. The delay line keeps the commands of earlier
    ticks, so the first delayed ticks replay what was commanded before `from_tick`; while
    the line is shorter than the delay (a run resumed from a checkpoint) the oldest command
    it holds stands in. The controllers never see the offset: the recorded command u_k stays
    theirs, the measured deflections show its effect.
    """

    gain: tuple[float, float] = (1.0, 1.0)
    delay_ticks: tuple[int, int] = (0, 0)
    from_tick: int = 0

    def __post_init__(self):
        if len(self.gain) != 2 or not all(isinstance(g, (int, float)) and 0 <= g < float("inf") for g in self.gain):
            raise ValueError(f"gain = {self.gain!r}: need two finite factors >= 0 (da, dr)")
        if len(self.delay_ticks) != 2 or not all(isinstance(d, int) and d >= 0 for d in self.delay_ticks):
            raise ValueError(f"delay_ticks = {self.delay_ticks!r}: need two whole numbers of plant ticks >= 0 (da, dr)")

    def apply(self, history: tuple, tick: int, command: tuple[float, float]) -> tuple[tuple, tuple[float, float]]:
        """(next delay line, the actuators' input at `tick`) for the command of `tick`."""
        history = (history + (command,))[-(max(self.delay_ticks) + 1) :]
        if tick < self.from_tick:
            return history, command
        inputs = []
        for i, (gain, delay) in enumerate(zip(self.gain, self.delay_ticks)):
            delayed = history[-1 - delay] if delay < len(history) else history[0]
            inputs.append(gain * delayed[i])
        return history, (inputs[0], inputs[1])


def plant_params_for(scenario) -> PlantParams:
    return PlantParams(
        noise=NoiseSpec(scenario.noise.case, scenario.noise.seed, scenario.noise.sigma),
        dt_s=scenario.plant_dt_s,
    )


class PlantTask:
    def __init__(self, scenario, controller: str | None = None, actuator_offset: ActuatorInputOffset | None = None):
        """`actuator_offset`: a gain/delay at the actuator inputs (margins); None for none."""
        self.scenario = scenario
        self.actuator_offset = actuator_offset
        self.controller = controller or scenario.controller
        if self.controller not in ("mpc", "classic"):
            raise ValueError(f"controller = {self.controller!r}: must be 'mpc' or 'classic'")
        self.plant = Plant(plant_params_for(scenario))
        self.open_loop = OpenLoopCommands(scenario.sweeps + scenario.pulses)
        self.references = References(scenario.rolls, scenario.beta_com_deg, scenario.phases.validation_end_s)
        c = scenario.claw
        self.claw = ClassicalControlLaw(
            ClawGains(c.k_p, c.k_p_int, c.k_r, c.k_beta, c.k_beta_int, c.k_ari), scenario.plant_dt_s
        )
        self._dt_s = scenario.plant_dt_s
        self._control_start_tick = scenario.control_start_tick
        self._training_end_tick = scenario.training_end_tick
        self._mpc_period_ticks = scenario.mpc_period_ticks
        self.supervisor = CommandSupervisor(
            scenario.supervision,
            (self.plant.aileron.params.position_limit_rad, self.plant.rudder.params.position_limit_rad),
        )

    def initial_state(self) -> PlantTaskState:
        return PlantTaskState(0, self.plant.initial_state(), self.claw.initial_state(), (0.0, 0.0))

    def supervise(self, supervision: SupervisionState, tick: int, mpc_command) -> tuple[SupervisionState, tuple | None, bool]:
        """(next supervision, the MPC command to fly at `tick` or None, whether the classical
        law flies) for an MPC-controlled tick of the control phase. Only effective ticks
        take a command; between them the last one is held."""
        taken = None
        if tick % self._mpc_period_ticks == 0:
            supervision, taken = self.supervisor.take(supervision, tick, mpc_command)
        return supervision, taken, self.supervisor.flies_classic(supervision)

    def step(
        self, state: PlantTaskState, mpc_command: tuple[float, float] | None = None
    ) -> tuple[PlantTaskState, PlantTick]:
        """One plant period. `mpc_command` is the MPC output due at this tick, or None to hold."""
        k = state.tick
        t_s = k * self._dt_s
        y = self.plant.measure(state.plant, k)
        p_com, beta_com = self.references.at(t_s)
        claw_state = state.claw
        supervision = state.supervision
        applied_mpc = False
        if k < self._control_start_tick:
            phase = 0 if k < self._training_end_tick else 1
            command = self.open_loop.at(t_s)
        else:
            phase = 2
            classic = self.controller == "classic"
            if not classic:
                supervision, taken, classic = self.supervise(supervision, k, mpc_command)
            if classic:
                claw_state, command = self.claw.step(claw_state, y.p, y.r, y.beta, p_com, beta_com)
            elif taken is not None:
                command = taken
                applied_mpc = True
            else:
                command = state.command
        record = PlantTick(k, t_s, phase, state.plant, y, command, p_com, beta_com, applied_mpc)
        history, actuator_input = state.offset_history, command
        if self.actuator_offset is not None:
            history, actuator_input = self.actuator_offset.apply(history, k, command)
        departure = state.departure
        if departure is None and (why := self.supervisor.departure(state.plant)) is not None:
            departure = (k, why)
        next_state = PlantTaskState(k + 1, self.plant.step(state.plant, actuator_input), claw_state, command, history,
                                    supervision, departure)  # fmt: skip
        return next_state, record
