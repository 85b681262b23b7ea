"""The 1 kHz plant task: what one plant tick does, whoever schedules it.

Per tick k: measure y_k from the state x_k, choose the surface command u_k for the
phase (open-loop excitation while training and validating; the classical law, or the
MPC's command that takes effect at k, while controlling), then advance x_k -> x_{k+1}.
The MPC's commands pass the plant's supervision (plant_node/supervision.py): checked,
held, reverted from and handed back. `PlantTask.step` is the tick's definition; the
lockstep simulator and the real-time plant fly its compiled twin where it is built
(`lockstep_ticks`, `realtime_ticker`), the same bytes, and this code where it is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from plant_node.actuators import AILERON, RUDDER
from plant_node.claw import ClassicalControlLaw, ClawGains, ClawState, parse_claw
from plant_node.excitation import OpenLoopCommands
from plant_node.noise import NoiseSpec
from plant_node.plant import Measurement, Plant, PlantParams, PlantState
from plant_node.references import References
from plant_node.supervision import CommandSupervisor, SupervisionState
from plant_node.metrics import control_metrics
from plant_node.tick_messages import SCHEMA as TICK_SCHEMA
from plant_node.tick_messages import SCHEMA_NAME as TICK_SCHEMA_NAME
from plant_node.tick_messages import FOXGLOVE_PLOTS, LIVE_SERIES, columns_from_ticks, live_values, tick_messages
from plant_node.trace import Trace, TraceBuilder
from rt_target.core.signals import MpcSample
from rt_target.core.task import Input, entry_of

PHASE_CODES = {"training": 0, "validation": 1, "control": 2}
# One tick's row in the runtime's shared columns (about 0.2 KB): the flight phase, whether a
# controller's command was flown, the 16 true states, the 6 measurements, the command in
# effect, the references.
RECORD_COLUMNS = [("phase", "i1", ()), ("mpc_applied", "?", ()), ("state", "<f8", (16,)), ("measurement", "<f8", (6,)),
                  ("command", "<f8", (2,)), ("reference", "<f8", (2,))]  # fmt: skip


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
        dt_s=scenario.tick_s,
    )


def changed_params_for(scenario) -> PlantParams | None:
    """The plant after the scenario's [change] (the aircraft's data changed, the sensors,
    actuators and noise the same), or None when it has none."""
    change = scenario.change
    if change is None:
        return None
    params = plant_params_for(scenario)
    return replace(params, aircraft=params.aircraft.changed(change.airspeed_m_s, change.aileron_effectiveness))


class PlantTask:
    """The aircraft as the graph's clock task: every tick one step, every step a record row."""

    inputs = {"command": Input("command", "due", optional=True)}
    outputs = {"sample": "sample", "frame": "frame"}
    config_table = "claw"  # the classical law's gains: it flies the control phase when no controller does
    thesis_counterpart = "CLAW"  # the thesis's name for what flies without a controller task
    # What the DMDc's mode errors are against: Table 4.4 (this aircraft is the thesis's), or
    # "linearization", the class's own `linearization()` (an aircraft of one's own).
    mode_reference = "table_4_4"
    # Whether a flight may go on from a checkpoint of its state (the study's cases do); a
    # plant holding state outside it (a JSBSim model) says False.
    resumable = True
    # Bounds the scenario's flight is checked against (rt_target.config.scenario).
    surface_limits_deg = {"da": math.degrees(AILERON.position_limit_rad), "dr": math.degrees(RUDDER.position_limit_rad)}
    max_roll_rate_dps = 180.0  # the steady roll rate full aileron holds: -C_l,da / C_l,p * 2V/b * 25 deg
    min_rate_hz = 100
    min_rate_why = "below 100 Hz Heun's method is unstable on the sensors' fastest pole (-140 rad/s)"

    @staticmethod
    def parse_config(reader, entry, graph) -> ClawGains:
        return parse_claw(reader)

    def __init__(self, scenario, entry=None, actuator_offset: ActuatorInputOffset | None = None,
                 controller: str | None = None):  # fmt: skip
        """`entry`: its graph entry (default: the graph's clock task); `controller` "classic"
        flies the control phase with the plant's own classical law whatever the graph says;
        `actuator_offset`: a gain/delay at the actuator inputs (margins); None for none."""
        entry = entry_of(scenario, PlantTask, entry)
        self.scenario = scenario
        self.name, self.period_ticks = entry.name, entry.period_ticks
        self.actuator_offset = actuator_offset
        source = entry.inputs.get("command") or ""
        self.controller = controller or (source or "classic")
        self.classic = self.controller == "classic"
        self.plant = Plant(plant_params_for(scenario))
        # From `change_tick` on the changed aircraft steps; it measures with `plant`'s sensors.
        changed = changed_params_for(scenario)
        self.changed_plant = None if changed is None else Plant(changed, compiled=self.plant.compiled is not None)
        self.change_tick = scenario.change_tick
        self.open_loop = OpenLoopCommands(scenario.sweeps + scenario.pulses)
        self.references = References(scenario.rolls, scenario.beta_com_deg, scenario.phases.validation_end_s)
        gains = scenario.config_of(entry.name) or ClawGains()
        self.claw = ClassicalControlLaw(gains, scenario.tick_s)
        self._dt_s = scenario.tick_s
        self._control_start_tick = scenario.control_start_tick
        self._training_end_tick = scenario.training_end_tick
        # The command's source acts at its own effective ticks: multiples of its period.
        self.command_period_ticks = scenario.period_ticks(source) if source and not self.classic else 1
        self.supervisor = CommandSupervisor(
            scenario.supervision,
            (self.plant.aileron.params.position_limit_rad, self.plant.rudder.params.position_limit_rad),
            getattr(scenario.graph.task_class(source), "thesis_counterpart", source) if source and not self.classic else "MPC",
        )

    def initial_state(self) -> PlantTaskState:
        return PlantTaskState(0, self.plant.initial_state(), self.claw.initial_state(), (0.0, 0.0))

    def supervise(self, supervision: SupervisionState, tick: int, mpc_command) -> tuple[SupervisionState, tuple | None, bool]:
        """(next supervision, the command to fly at `tick` or None, whether the classical law
        flies) for a controller-flown tick of the control phase. Only the controller's
        effective ticks take a command; between them the last one is held."""
        taken = None
        if tick % self.command_period_ticks == 0:
            supervision, taken = self.supervisor.take(supervision, tick, mpc_command)
        return supervision, taken, self.supervisor.flies_classic(supervision)

    def step(self, state: PlantTaskState, inputs=None) -> tuple[PlantTaskState, dict]:
        """One tick; `inputs["command"]`: the command due at this tick, or None to hold."""
        state, record = self.fly(state, None if inputs is None else inputs.get("command"))
        return state, {"record": record}

    def fly(self, state: PlantTaskState, mpc_command: tuple[float, float] | None = None) -> tuple[PlantTaskState, PlantTick]:
        """One plant period. `mpc_command` is the controller's command due at this tick, or None to hold."""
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
            classic = self.classic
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
        plant = self.plant if self.changed_plant is None or k < self.change_tick else self.changed_plant
        next_state = PlantTaskState(k + 1, plant.step(state.plant, actuator_input), claw_state, command, history,
                                    supervision, departure)  # fmt: skip
        return next_state, record

    # ---------------------------------------------------------------- the clock task's contract
    record_columns = RECORD_COLUMNS  # its row in the runtime's shared columns (plant_node/realtime.py)
    tick_schema = (TICK_SCHEMA_NAME, TICK_SCHEMA)  # its ticks in a recording (plant_node/tick_messages.py)

    live_series = LIVE_SERIES  # its signals in the live view (plant_node/tick_messages.py)
    foxglove_plots = FOXGLOVE_PLOTS  # and in a Foxglove layout

    @staticmethod
    def tick_messages(rows, dt_s: float) -> list[bytes]:
        return tick_messages(rows, dt_s)

    @staticmethod
    def linearization():
        """The aircraft's continuous linearisation at trim (`rt-target model`)."""
        from plant_node.linearize import trim_linearization

        return trim_linearization()

    @staticmethod
    def export_fmu(scenario, path):
        """The aircraft as an FMI 2.0 co-simulation FMU at `path`, its step the scenario's tick
        (`rt-target fmu export`, plant_node/fmu_export.py); returns the path."""
        from plant_node.fmu_export import build_fmu

        return build_fmu(path, plant_params_for(scenario))

    @staticmethod
    def columns_from_ticks(ticks: list[dict]) -> dict:
        """Its columns back from recorded tick messages (what `output_from_columns` needs)."""
        return columns_from_ticks(ticks)

    @staticmethod
    def live_values(rows: dict) -> dict:
        return live_values(rows)

    @staticmethod
    def live_pose(tick_s: float):
        """The 3-D view's poses from its rows, and its airframe (plant_node/flight_path.py)."""
        from plant_node.flight_path import LivePose

        return LivePose(tick_s)

    @staticmethod
    def live_airframe() -> list:
        from plant_node.flight_path import airframe

        return airframe()

    def lockstep_ticks(self, state: PlantTaskState, stop_tick: int):
        """The lockstep engine's batches of ticks from `state` up to `stop_tick`
        (plant_node/lockstep.py): (ticks, "") where the compiled tick flies them, else
        (None, why) and the engine calls `step` every tick."""
        from plant_node.lockstep import lockstep_ticks

        return lockstep_ticks(self, state, stop_tick)

    def realtime_ticker(self, columns, n_ticks: int):
        """The real-time plant's ticks, writing into `columns` (plant_node/realtime.py)."""
        from plant_node.realtime import PlantTicker

        return PlantTicker(self, columns, n_ticks)

    @staticmethod
    def output_from_columns(signal: str, columns, tick: int, period_ticks: int):
        """The message of one of its outputs at a reader's release, from the columns."""
        from plant_node.realtime import frame_of, sample_of

        return sample_of(columns, tick) if signal == "sample" else frame_of(columns, tick, period_ticks)

    @staticmethod
    def trace_from_columns(columns, dt_s: float) -> Trace:
        from plant_node.realtime import trace_of

        return trace_of(columns, dt_s)

    @staticmethod
    def comparable(trace: Trace):
        """What a real-time run and its lockstep simulation must agree on, bit for bit: the full state."""
        return trace.plant_state

    def input_needed_from(self, name: str) -> int:
        """The first tick a controller's command is due (earlier, none is missed)."""
        return self.scenario.control_start_tick
    @staticmethod
    def sample(record: PlantTick) -> MpcSample:
        """A reader's sample of the tick: the measured states, the command in effect, the references."""
        return MpcSample(record.tick, record.phase, record.measurement.states, record.command, record.p_com,
                         record.beta_com)  # fmt: skip

    @staticmethod
    def frame_row(record: PlantTick):
        return record.measurement

    @staticmethod
    def phase(record: PlantTick) -> int:
        return record.phase

    @staticmethod
    def departure(state: PlantTaskState):
        """(tick, why) of the departure that ends the run, or None."""
        return state.departure

    @staticmethod
    def metrics(trace: Trace, from_s: float | None = None) -> dict:
        """The control phase's figures of Table 5.6 (plant_node/metrics.py); with `from_s`,
        of its part from then on."""
        return control_metrics(trace, from_s)

    def trace(self, records) -> Trace:
        """The run's time series of these records (plant_node/trace.py): `step`'s, or the
        rows of the lockstep's batches (plant_node/lockstep.py), which build it from their columns."""
        if hasattr(records, "trace"):
            return records.trace()
        builder = TraceBuilder(self._dt_s)
        for record in records:
            builder.add(record)
        return builder.build()

    def report(self, state: PlantTaskState) -> dict:
        return {"supervision": state.supervision.to_dict(),
                "departure": None if state.departure is None else list(state.departure)}  # fmt: skip
