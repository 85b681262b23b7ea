"""The classical control law (CLAW) of thesis sec. 4.6, the baseline the MPC is compared with.

Sign convention (the thesis's Figure 4.6 is not in the text): every gain multiplies
(command - measurement), the usual negative-feedback summing junction, and with the
signs of B at trim this makes each loop a negative feedback:
- roll rate: delta_a = k_p e_p + k_p_int int(e_p), e_p = p_com - p_m. With
  dp/d(delta_a) < 0, k_p = -0.8 opposes the error.
- yaw damper: delta_r += k_r (0 - r_m). With dr/d(delta_r) < 0, k_r = -0.5 gives
  delta_r = +0.5 r_m, which damps r.
- sideslip: delta_r += k_beta e_b + k_beta_int int(e_b), e_b = beta_com - beta_m:
  positive rudder yaws the nose left (r < 0), which raises beta, so k_beta = +0.8
  opposes the error. The integrator gain is not given; it defaults to k_beta, as the
  roll channel's integrator equals its proportional gain.
- aileron-rudder interconnect: delta_r += -k_ari delta_a_com. The ARI exists to supply
  the yaw rate of a stability-axis roll, r = p tan(alpha); a right roll (p > 0) needs
  delta_a < 0 and r > 0, i.e. delta_r < 0, so the aileron command must feed the rudder
  with a positive factor (+0.8 = -k_ari). With k_ari applied as a plain product the
  interconnect would fight the coordination and double the sideslip (checked in
  tests/test_claw.py).
Integrators use forward Euler at the loop's own period, like the MPC's (eq 3.25).
"""

from __future__ import annotations

from dataclasses import dataclass

from rt_target.core.signals import MpcCommand
from rt_target.core.task import Input, entry_of


@dataclass(frozen=True)
class ClawGains:
    k_p: float = -0.8
    k_p_int: float = -0.8
    k_r: float = -0.5
    k_beta: float = 0.8
    k_beta_int: float = 0.8
    k_ari: float = -0.8


@dataclass(frozen=True)
class ClawState:
    p_error_integral: float = 0.0
    beta_error_integral: float = 0.0


def parse_claw(cl) -> ClawGains:
    """The [claw] table (the gains of sec. 4.6) through a TableReader."""
    gains = ClawGains(*(cl.number(k) for k in ("k_p", "k_p_int", "k_r", "k_beta", "k_beta_int", "k_ari")))
    cl.done()
    return gains


class ClassicalControlLaw:
    def __init__(self, gains: ClawGains = ClawGains(), dt_s: float = 0.001):
        if not dt_s > 0:
            raise ValueError(f"dt_s = {dt_s}: the control law's period must be > 0")
        self.gains = gains
        self.dt_s = dt_s

    @staticmethod
    def initial_state() -> ClawState:
        return ClawState()

    def step(
        self, state: ClawState, p_m: float, r_m: float, beta_m: float, p_com: float, beta_com: float
    ) -> tuple[ClawState, tuple[float, float]]:
        """One period: measurements and commands in rad, rad/s -> (next state, (da_cmd, dr_cmd))."""
        g = self.gains
        e_p = p_com - p_m
        e_beta = beta_com - beta_m
        da_cmd = g.k_p * e_p + g.k_p_int * state.p_error_integral
        dr_cmd = (
            g.k_r * (0.0 - r_m)
            + g.k_beta * e_beta
            + g.k_beta_int * state.beta_error_integral
            - g.k_ari * da_cmd
        )
        next_state = ClawState(
            state.p_error_integral + self.dt_s * e_p,
            state.beta_error_integral + self.dt_s * e_beta,
        )
        return next_state, (da_cmd, dr_cmd)


class ClassicalLawTask:
    """The classical law as a task of its own, in a controller's place (`--controller claw`):
    at each release it reads the plant's sample and returns the command that acts one of
    its periods later, so it flies with the transport's delay where the plant's built-in
    law (controller "classic") has none. Its integrators run at its own period."""

    inputs = {"sample": Input("sample", "trigger")}
    outputs = {"command": "command"}
    config_table = "claw"
    thesis_counterpart = "CLAW"

    @staticmethod
    def parse_config(reader, entry, graph) -> ClawGains:
        return parse_claw(reader)

    def __init__(self, scenario, entry=None):
        entry = entry_of(scenario, ClassicalLawTask, entry)
        self.name, self.period_ticks = entry.name, entry.period_ticks
        self.law = ClassicalControlLaw(scenario.config_of(entry.name) or ClawGains(), entry.period_ticks * scenario.tick_s)
        self.control_start_tick = scenario.control_start_tick

    def initial_state(self) -> tuple[ClawState, int]:
        return self.law.initial_state(), 0

    def step(self, state, inputs):
        sample, release = inputs["sample"], inputs["release"]
        if release.effective_tick < self.control_start_tick:
            return state, {"command": None}
        claw, steps = state
        beta, p, r, _ = sample.y
        claw, command = self.law.step(claw, p, r, beta, sample.p_com, sample.beta_com)
        return (claw, steps + 1), {"command": MpcCommand(release.step, release.effective_tick, command)}

    @staticmethod
    def report(state) -> dict:
        claw, steps = state
        return {"commands": steps, "p_error_integral": claw.p_error_integral,
                "beta_error_integral": claw.beta_error_integral}  # fmt: skip
