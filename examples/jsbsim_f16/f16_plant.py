"""JSBSim's F-16 as the plant: the graph's 1 kHz clock task, flown by the same pipeline.

`F16PlantTask` is `PlantTask` with `self.plant` replaced by `F16Plant`, an object with
`Plant`'s interface whose aircraft is JSBSim's shipped `f16` model, trimmed level at the
thesis's 10 000 m and 150 m/s (README.md beside this file has every decision):

- our aileron and rudder commands (rad, the thesis's sign convention) drive our own
  second-order actuators (plant_node/actuators.py), and the actuators' positions are
  written straight into the properties JSBSim's aerodynamics read (`fcs/aileron-pos-rad`,
  `fcs/rudder-pos-rad`), made read-only to the F-16's flight-control system so its
  roll-rate and yaw-load loops cannot overwrite them: the pipeline flies the bare airframe,
  as it flies the thesis's;
- a small autopilot of ours holds the longitudinal axis and the speed: a PI on altitude
  rate (its integral the altitude error) into the F-16's pitch stick, a PI on airspeed
  into the throttle;
- beta, p, r and phi are read from JSBSim after each step and pass through our own sensor
  models and noise (plant_node/sensors.py, plant_node/noise.py) exactly as `Plant.measure`.

JSBSim holds its own state, so `step` is a function of the sequence of calls, not of its
argument alone: each `F16Plant` owns its FGFDMExec, and a step from the trimmed initial
state starts a freshly trimmed FGFDMExec (a spare built beforehand, so that a real-time
loop that warmed the plant up never loads a model). Two fresh instances given the same
commands give bit-identical states (tests/test_jsbsim_f16.py).
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import jsbsim
import numpy as np

from plant_node.actuators import RUDDER, Actuator, ActuatorParams
from plant_node.integrators import heun_step
from plant_node.plant import Plant, PlantParams
from plant_node.task import PlantTask, plant_params_for
from rt_target.core.linear_model import LinearModel

FT = 0.3048  # m per ft
# JSBSim's banner and load messages go to stdout, where `rt-target sim --json` writes its JSON.
jsbsim.FGJSBBase().debug_lvl = 0

# The trim: the thesis's altitude and airspeed. Its alpha (20 deg) is not a level trim of
# the F-16 at its weight; level at 150 m/s the F-16 trims at the alpha JSBSim finds (9.2 deg).
ALTITUDE_M = 10_000.0
AIRSPEED_M_S = 150.0

# The F-16's own surface travel (its FCS's aerosurface_scale ranges: aileron +-0.375 rad,
# rudder +-0.524 rad) with the thesis's actuator dynamics and rates (Table 4.1, which are
# the F-16's rates as Stevens & Lewis give them).
F16_AILERON = ActuatorParams("da", 0.375, math.radians(80.0), 75.0, 0.6)
F16_RUDDER = replace(RUDDER, position_limit_rad=0.524)

# Our surfaces in JSBSim's: the thesis's positive aileron rolls left (C_l,da < 0), JSBSim's
# F-16 rolls right; both rudders yaw left.
AILERON_SIGN = -1.0
RUDDER_SIGN = 1.0

# The autopilot (per tick): elevator stick = K_HDOT * h_dot + K_H * (h - h_trim), on top of
# the FCS's own g-command law; throttle = trim + K_V * (V_trim - V) + K_VI * integral.
K_HDOT = 0.004  # per ft/s
K_H = 0.0004  # per ft
K_V = 0.02  # per ft/s
K_VI = 0.004  # per ft
SURFACES = ("fcs/aileron-pos-rad", "fcs/rudder-pos-rad")
# The FCS mixes its own aileron position into this "flap" term of drag and lift; held at
# its trim value (0), so that our aileron alone acts, as the surfaces above.
PINNED_AT_TRIM = ("fcs/flaperon-mix-rad",)
STATE_PROPERTIES = ("aero/beta-rad", "velocities/p-rad_sec", "velocities/r-rad_sec", "attitude/phi-rad")
DERIVATIVE_PROPERTIES = ("aero/betadot-rad_sec", "accelerations/pdot-rad_sec2", "accelerations/rdot-rad_sec2",
                         "velocities/phidot-rad_sec")  # fmt: skip


class F16Jsbsim:
    """One FGFDMExec: the F-16 trimmed level, our surfaces written into it, our autopilot on it."""

    def __init__(self, dt_s: float):
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        fdm.disable_output()
        if not fdm.load_model("f16"):
            raise RuntimeError("JSBSim could not load its f16 model")
        fdm.set_dt(dt_s)
        self.fdm, self.dt_s = fdm, dt_s
        manager = fdm.get_property_manager()
        node = manager.get_node
        self._surfaces = [node(name) for name in SURFACES]
        self._pinned = [node(name) for name in PINNED_AT_TRIM]
        self._states = [node(name) for name in STATE_PROPERTIES]
        self._hdot, self._h, self._v = node("velocities/h-dot-fps"), node("position/h-sl-ft"), node("velocities/vt-fps")
        self._elevator, self._throttle = node("fcs/elevator-cmd-norm"), node("fcs/throttle-cmd-norm")
        fdm["ic/h-sl-ft"] = ALTITUDE_M / FT
        fdm["ic/vt-fps"] = AIRSPEED_M_S / FT
        for name in ("ic/gamma-deg", "ic/psi-true-deg", "ic/phi-deg", "ic/beta-deg"):
            fdm[name] = 0.0
        fdm["propulsion/set-running"] = -1
        self.set_surfaces(0.0, 0.0)
        for pinned in self._pinned:
            self._write(pinned, 0.0)
        if not fdm.run_ic():
            raise RuntimeError("JSBSim's run_ic failed on the f16")
        # Longitudinal trim (throttle, elevator, alpha); the lateral axes balance at zero by
        # symmetry with our surfaces centred, which the FCS's trim could not move anyway.
        fdm["simulation/do_simple_trim"] = 0
        self.h_trim_ft = self._h.get_double_value()
        self.v_trim_fps = self._v.get_double_value()
        self.throttle_trim = self._throttle.get_double_value()
        self.elevator_trim = self._elevator.get_double_value()
        self._v_integral = 0.0
        # One pass of the models with integration suspended, the state left where it is: a
        # real-time loop's first tick flies the spare instance, and untouched it cost that
        # tick a millisecond (a miss of ours at step 0). Every instance does it, so every
        # flight stays the same bit for bit.
        self._run_models(passes=1)

    @staticmethod
    def _write(node, value: float) -> None:
        node.set_attribute(jsbsim.Attribute.WRITE, True)
        node.set_double_value(value)
        node.set_attribute(jsbsim.Attribute.WRITE, False)  # the FCS's writes are refused

    def set_surfaces(self, da_rad: float, dr_rad: float) -> None:
        """Our aileron and rudder (thesis signs) as the positions JSBSim's aerodynamics read."""
        self._write(self._surfaces[0], AILERON_SIGN * da_rad)
        self._write(self._surfaces[1], RUDDER_SIGN * dr_rad)

    def states(self) -> tuple[float, float, float, float]:
        return tuple(node.get_double_value() for node in self._states)

    def autopilot(self) -> None:
        h_error = self._h.get_double_value() - self.h_trim_ft
        self._elevator.set_double_value(self.elevator_trim + K_HDOT * self._hdot.get_double_value() + K_H * h_error)
        v_error = self.v_trim_fps - self._v.get_double_value()
        self._v_integral += v_error * self.dt_s
        throttle = self.throttle_trim + K_V * v_error + K_VI * self._v_integral
        self._throttle.set_double_value(min(max(throttle, 0.0), 1.0))

    def step(self, da_rad: float, dr_rad: float) -> tuple[float, float, float, float]:
        """One JSBSim step with the surfaces held; the aircraft's four states after it."""
        self.set_surfaces(da_rad, dr_rad)
        self.autopilot()
        if not self.fdm.run():
            raise RuntimeError("JSBSim stopped")
        return self.states()

    def _run_models(self, passes: int) -> None:
        """JSBSim's models run `passes` times with integration suspended: the state stays."""
        self.fdm.suspend_integration()
        for _ in range(passes):
            self.fdm.run()
        self.fdm.resume_integration()

    def derivatives(self, da_rad: float, dr_rad: float) -> np.ndarray:
        """[beta_dot, p_dot, r_dot, phi_dot] at the current state with these surfaces, the
        state left where it is (JSBSim's models run with integration suspended).

        Two passes: JSBSim's auxiliary model, which computes beta_dot from the body
        accelerations, runs before the accelerations model in a pass, so after one pass
        beta_dot is still the previous pass's (other surfaces). p_dot and r_dot are the
        accelerations model's own and phi_dot comes from the state: both current after one."""
        self.set_surfaces(da_rad, dr_rad)
        self._run_models(passes=2)
        return np.array([self.fdm[name] for name in DERIVATIVE_PROPERTIES])


class F16Plant:
    """`Plant`'s interface over JSBSim's F-16: our actuators and sensors, JSBSim's aircraft.

    The state keeps `Plant`'s 16-float layout (plant_node/plant.py, STATE_NAMES)."""

    implementation = "python"
    compiled = None

    def __init__(self, params: PlantParams):
        self.params = params
        self.dt_s = params.dt_s
        # Our sensors and noise: `Plant.measure` itself measures our state.
        self._ours = Plant(params, compiled=False)
        self.aileron = Actuator(params.aileron)
        self.rudder = Actuator(params.rudder)
        self.noise = self._ours.noise
        self._sensors = (self._ours._sensor_beta, self._ours._sensor_p, self._ours._sensor_r, self._ours._sensor_phi)
        self._jsbsim = F16Jsbsim(self.dt_s)
        self._initial = self._state_of(self._jsbsim.states())
        self._last = self._initial
        self._spare = F16Jsbsim(self.dt_s)  # trimmed and never stepped: for the next flight from trim
        self._retired: list[F16Jsbsim] = []  # the instance flown before the last flight from trim

    def _state_of(self, aircraft) -> tuple:
        filters = [s.steady_state(v) for s, v in zip(self._sensors, aircraft)]
        beta, p, r, phi = (f.tolist() for f in filters)
        # STATE_NAMES: the sensors' order is p, r, beta, phi.
        return (*aircraft, 0.0, 0.0, 0.0, 0.0, *p, *r, *beta, *phi)

    def initial_state(self) -> tuple:
        """The trimmed F-16 (the aircraft's four states as JSBSim trims them), surfaces centred,
        sensors at rest. A fresh trimmed FGFDMExec stands by for the flight from it."""
        if self._spare is None:
            self._spare = F16Jsbsim(self.dt_s)
        return self._initial

    def _actuator_derivatives(self, s, da_cmd, dr_cmd):
        return (*self.aileron.derivatives(s[0], s[1], da_cmd), *self.rudder.derivatives(s[2], s[3], dr_cmd))

    def _clamp(self, s: list) -> list:
        s[0], s[1] = self.aileron.clamp(s[0], s[1])
        s[2], s[3] = self.rudder.clamp(s[2], s[3])
        return s

    def step(self, x: tuple, command: tuple[float, float]) -> tuple:
        """x_{k+1} from x_k: JSBSim steps with the surfaces at x_k's positions; the actuators
        and the sensors integrate by Heun's method over the same 1 ms, the sensors' input
        the aircraft's states at both ends."""
        if x != self._last:
            if x != self._initial:
                raise RuntimeError("the JSBSim plant steps on from the state it returned last, or from trim")
            # The instance flown so far is kept, not freed: freeing a whole FGFDMExec takes
            # ~0.8 ms, which would fall inside the real-time loop's tick 0 (the warm-up's
            # flight is the one before it). One is kept: flights from trim may be many.
            self._retired = [self._jsbsim]
            self._jsbsim, self._spare = self._spare or F16Jsbsim(self.dt_s), None
        da_cmd = self.aileron.saturate_command(command[0])
        dr_cmd = self.rudder.saturate_command(command[1])
        actuators = heun_step(lambda s: self._actuator_derivatives(s, da_cmd, dr_cmd), x[4:8], self.dt_s, self._clamp)
        aircraft = self._jsbsim.step(x[4], x[6])
        h, half_h = self.dt_s, 0.5 * self.dt_s
        filters = []
        for i, sensor in enumerate(self._sensors):
            j = (12, 8, 10, 14)[i]  # where this sensor's two states sit in STATE_NAMES
            s1, s2 = x[j], x[j + 1]
            a1, a2 = sensor.derivatives(s1, s2, x[i])
            b1, b2 = sensor.derivatives(s1 + h * a1, s2 + h * a2, aircraft[i])
            filters.append((s1 + half_h * (a1 + b1), s2 + half_h * (a2 + b2)))
        beta_f, p_f, r_f, phi_f = filters
        self._last = (*aircraft, *actuators, *p_f, *r_f, *beta_f, *phi_f)
        return self._last

    def measure(self, x: tuple, tick: int):
        return self._ours.measure(x, tick)


def f16_params_for(scenario) -> PlantParams:
    return replace(plant_params_for(scenario), aileron=F16_AILERON, rudder=F16_RUDDER)


class F16PlantTask(PlantTask):
    """The plant task with JSBSim's F-16 as its aircraft; every other part the same."""

    surface_limits_deg = {"da": math.degrees(F16_AILERON.position_limit_rad),
                          "dr": math.degrees(F16_RUDDER.position_limit_rad)}  # fmt: skip
    # The steady roll rate full aileron holds on the linearisation: -B[p,da] / -lambda_roll * 0.375 rad
    # = 3.44 / 0.68 * 0.375 rad/s.
    max_roll_rate_dps = 109.0
    mode_reference = "linearization"  # the DMDc's mode errors against the F-16's own, not Table 4.4
    resumable = False  # JSBSim's state cannot be restored from a checkpoint (the study needs it)
    min_rate_hz = 1000
    min_rate_why = "JSBSim's F-16 is trimmed and linearised at the scenario's 1 ms step"

    def __init__(self, scenario, entry=None, **options):
        if scenario.change is not None:
            raise ValueError("the JSBSim F-16 plant flies no [change]")
        super().__init__(scenario, entry, **options)
        self.plant = F16Plant(f16_params_for(scenario))
        self.changed_plant = None

    @staticmethod
    def linearization() -> LinearModel:
        """The F-16's continuous lateral-directional linearisation at the trim (the DMDc's truth)."""
        return f16_linearization()


@lru_cache(maxsize=1)
def f16_linearization(step: float = 1e-5) -> LinearModel:
    """States [beta, p, r, phi], inputs [da, dr] (our signs), at the trim, without our
    actuators and sensors: A from JSBSim's own FGLinearization (its lateral block, with our
    surfaces held at zero), B by central differences of JSBSim's derivatives in the surfaces."""
    f16 = F16Jsbsim(0.001)
    lin = jsbsim.FGLinearization(f16.fdm)
    names = list(lin.x_names)
    rows = [names.index(n) for n in ("Beta", "P", "R", "Phi")]
    a = np.array(lin.system_matrix)[np.ix_(rows, rows)]
    b = np.zeros((4, 2))
    for j in range(2):
        du = np.zeros(2)
        du[j] = step
        b[:, j] = (f16.derivatives(*du) - f16.derivatives(*-du)) / (2 * step)
    return LinearModel(a, b, 0.0)
