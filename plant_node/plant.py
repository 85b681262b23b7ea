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

try:  # built by `pip install` where a C compiler is found (pyproject.toml); else the Python step runs
    from plant_node._plant_tick import CompiledPlant
except ImportError as missing:
    CompiledPlant = None
    COMPILED_STEP_MISSING = str(missing)
else:
    COMPILED_STEP_MISSING = ""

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
    def __init__(self, params: PlantParams = PlantParams(), compiled: bool | None = None):
        """`compiled`: step with the compiled twin of `step` (None: when it is built, False: never)."""
        if compiled and CompiledPlant is None:
            raise RuntimeError(f"the compiled plant step is not built ({COMPILED_STEP_MISSING}); "
                               "reinstall with a C compiler present, or pass compiled=None or False")  # fmt: skip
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
        use_compiled = CompiledPlant is not None if compiled is None else compiled
        self._compiled = CompiledPlant(self.compiled_constants()) if use_compiled else None

    @property
    def compiled(self):
        """The compiled twin of `step` (a `CompiledPlant`), or None where the Python step runs."""
        return self._compiled

    @property
    def implementation(self) -> str:
        """Which code steps this plant: "compiled" (_plant_tick.c) or "python"."""
        return "python" if self._compiled is None else "compiled"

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
        """Advance one period with the surface commands (rad) held over it (Heun's method).

        The compiled step, where built, computes exactly this, bit for bit; it is used
        because it runs in a fraction of the time and memory traffic.
        """
        if self._compiled is not None:
            return self._compiled.step(x, command[0], command[1])
        da_cmd = self.aileron.saturate_command(command[0])
        dr_cmd = self.rudder.saturate_command(command[1])
        return heun_step(lambda s: self.derivatives(s, da_cmd, dr_cmd), x, self.dt_s, self._clamp)

    def compiled_constants(self) -> tuple[float, ...]:
        """Every constant of `step`, in the order the compiled step (_plant_tick.c) reads them."""
        a = self.aircraft
        values = [a._k_side, a._k_roll, a._k_yaw, a._rate_scale, a._sin_a, a._cos_a, a._tan_a,
                  a._g_cos_a_over_v, float(a._nonlinear)]  # fmt: skip
        for c in (a.params.cy, a.params.cl, a.params.cn):
            values += [c.beta3, c.beta2, c.beta, c.p, c.r, c.da, c.dr]
        for act in (self.aileron, self.rudder):
            values += [act._wn2, act._two_zeta_wn, act._pos, act._rate]
        for sensor in (self._sensor_p, self._sensor_r, self._sensor_beta, self._sensor_phi):
            values += [*sensor._a, *sensor._b, *sensor._c, sensor._d]
        return tuple(float(v) for v in values + [self.dt_s])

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
