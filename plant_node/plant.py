"""The whole plant: aircraft, actuators and sensors integrated together with Heun's method.

The plant state is a tuple of 16 floats (layout in `STATE_INDEX`). `step` is a pure
function of (state, command); `measure` a pure function of (state, tick), the tick
selecting the noise sample. Nothing here knows about clocks or transport.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from plant_node.actuators import AILERON, RUDDER, Actuator, ActuatorParams
from plant_node.aircraft import AircraftDynamics, AircraftParams
from plant_node.integrators import heun_step
from plant_node.noise import MeasurementNoise, NoiseSpec
from plant_node.sensors import SENSORS, SensorFilter

STATE_NAMES = (
    "beta", "p", "r", "phi",
    "da", "da_rate", "dr", "dr_rate",
    "sensor_p_1", "sensor_p_2", "sensor_r_1", "sensor_r_2",
    "sensor_beta_1", "sensor_beta_2", "sensor_phi_1", "sensor_phi_2",
)  # fmt: skip
STATE_INDEX = {name: i for i, name in enumerate(STATE_NAMES)}
PlantState = tuple  # 16 floats in STATE_NAMES order


class Measurement(NamedTuple):
    """What the sensors report at one tick: states in rad, rad/s; deflections in rad."""

    beta: float
    p: float
    r: float
    phi: float
    da: float
    dr: float

    @property
    def states(self) -> tuple[float, float, float, float]:
        return self.beta, self.p, self.r, self.phi

    @property
    def deflections(self) -> tuple[float, float]:
        return self.da, self.dr


@dataclass(frozen=True)
class PlantParams:
    aircraft: AircraftParams = field(default_factory=AircraftParams)
    aileron: ActuatorParams = AILERON
    rudder: ActuatorParams = RUDDER
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    dt_s: float = 0.001


class Plant:
    def __init__(self, params: PlantParams = PlantParams()):
        self.params = params
        self.dt_s = params.dt_s
        self.aircraft = AircraftDynamics(params.aircraft)
        self.aileron = Actuator(params.aileron)
        self.rudder = Actuator(params.rudder)
        self._sensor_p = SensorFilter(SENSORS["p"])
        self._sensor_r = SensorFilter(SENSORS["r"])
        self._sensor_beta = SensorFilter(SENSORS["beta"])
        self._sensor_phi = SensorFilter(SENSORS["phi"])
        self.noise = MeasurementNoise(params.noise)

    @staticmethod
    def initial_state() -> PlantState:
        """Trim: wings level, no sideslip, no rates, surfaces centred (all zero)."""
        return (0.0,) * len(STATE_NAMES)

    def derivatives(self, x: PlantState, da_cmd: float, dr_cmd: float) -> tuple:
        beta, p, r, phi, da, da_rate, dr, dr_rate, sp1, sp2, sr1, sr2, sb1, sb2, sf1, sf2 = x
        return (
            *self.aircraft.derivatives(beta, p, r, phi, da, dr),
            *self.aileron.derivatives(da, da_rate, da_cmd),
            *self.rudder.derivatives(dr, dr_rate, dr_cmd),
            *self._sensor_p.derivatives(sp1, sp2, p),
            *self._sensor_r.derivatives(sr1, sr2, r),
            *self._sensor_beta.derivatives(sb1, sb2, beta),
            *self._sensor_phi.derivatives(sf1, sf2, phi),
        )

    def _clamp(self, x: list) -> list:
        x[4], x[5] = self.aileron.clamp(x[4], x[5])
        x[6], x[7] = self.rudder.clamp(x[6], x[7])
        return x

    def step(self, x: PlantState, command: tuple[float, float]) -> PlantState:
        """Advance one period with the surface commands (rad) held over it (Heun's method)."""
        da_cmd = self.aileron.saturate_command(command[0])
        dr_cmd = self.rudder.saturate_command(command[1])
        return heun_step(lambda s: self.derivatives(s, da_cmd, dr_cmd), x, self.dt_s, self._clamp)

    def measure(self, x: PlantState, tick: int) -> Measurement:
        beta, p, r, phi, da, _, dr, _, sp1, sp2, sr1, sr2, sb1, sb2, sf1, sf2 = x
        n_beta, n_p, n_r = self.noise.at_tick(tick)
        return Measurement(
            self._sensor_beta.output(sb1, sb2, beta) + n_beta,
            self._sensor_p.output(sp1, sp2, p) + n_p,
            self._sensor_r.output(sr1, sr2, r) + n_r,
            self._sensor_phi.output(sf1, sf2, phi),
            da,
            dr,
        )


def as_array(x: PlantState) -> np.ndarray:
    return np.asarray(x, dtype=float)
