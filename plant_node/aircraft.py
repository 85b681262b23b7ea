"""The lateral-directional rigid-body aircraft of thesis chapter 4 (docs/model.md, section 1).

State x = [beta, p, r, phi] in rad and rad/s, inputs u = [delta_a, delta_r] in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

STATE_NAMES = ("beta", "p", "r", "phi")
INPUT_NAMES = ("da", "dr")

# ISA troposphere (thesis sec. 4.2).
ISA_T0_K = 288.15
ISA_LAPSE_K_PER_M = 0.0065
ISA_RHO0_KG_M3 = 1.225
ISA_G0_M_S2 = 9.80665
ISA_R_J_KG_K = 287.053
ISA_TROPOPAUSE_M = 11_000.0


def isa_density(altitude_m: float) -> float:
    """Air density of the ISA troposphere, rho0 (T/T0)^(g0/(L R) - 1).

    The thesis's eq 4.4 also prints the stratosphere's exponential factor; below the
    tropopause that factor is 1, so it is left out rather than evaluated wrongly.
    """
    if not 0.0 <= altitude_m <= ISA_TROPOPAUSE_M:
        raise ValueError(
            f"altitude_m = {altitude_m}: the ISA troposphere model covers 0 to "
            f"{ISA_TROPOPAUSE_M:.0f} m"
        )
    temperature_k = ISA_T0_K - ISA_LAPSE_K_PER_M * altitude_m
    exponent = ISA_G0_M_S2 / (ISA_LAPSE_K_PER_M * ISA_R_J_KG_K) - 1.0
    return ISA_RHO0_KG_M3 * (temperature_k / ISA_T0_K) ** exponent


@dataclass(frozen=True)
class AeroCoefficients:
    """One row of Table 4.2: C = c_b3 b^3 + c_b2 b^2 + c_b b + c_p p b/2V + c_r r b/2V + c_da da + c_dr dr."""

    beta3: float
    beta2: float
    beta: float
    p: float
    r: float
    da: float
    dr: float


@dataclass(frozen=True)
class AircraftParams:
    """Flight condition (thesis sec. 4.5) and Table 4.2/4.3 data."""

    altitude_m: float = 10_000.0
    airspeed_m_s: float = 150.0
    alpha_rad: float = math.radians(20.0)
    mass_kg: float = 30_000.0
    ixx_kg_m2: float = 50_000.0
    izz_kg_m2: float = 450_000.0
    wing_area_m2: float = 72.0
    span_m: float = 12.0
    g_m_s2: float = 9.81
    cy: AeroCoefficients = field(
        default_factory=lambda: AeroCoefficients(5.083, 0.009, -0.315, 0.1, 0.4, 0.0213, 0.254)
    )
    cl: AeroCoefficients = field(
        default_factory=lambda: AeroCoefficients(-1.904, -0.0024, -0.0463, -0.25, 0.065, -0.073, 0.02)
    )
    cn: AeroCoefficients = field(
        default_factory=lambda: AeroCoefficients(-3.386, -0.009, 0.112, -0.035, -0.3, -0.0063, -0.09)
    )
    nonlinear: bool = True
    """False drops the beta^2, beta^3 terms and uses the small-angle kinematics (eqs 4.26-4.29)."""

    def changed(self, airspeed_m_s: float | None = None, aileron_effectiveness: float = 1.0) -> "AircraftParams":
        """The aircraft after a change in flight (rt_target.core.flight.AircraftChange): the
        airspeed replaced (the coefficients stay, the dynamic pressure and b/2V scale with
        it; alpha stays 20 deg: no longitudinal re-trim), the aileron's three derivatives
        C_Y,da, C_l,da, C_n,da scaled by its effectiveness."""
        scale = lambda c: replace(c, da=c.da * aileron_effectiveness)  # noqa: E731
        return replace(self, airspeed_m_s=self.airspeed_m_s if airspeed_m_s is None else airspeed_m_s,
                       cy=scale(self.cy), cl=scale(self.cl), cn=scale(self.cn))  # fmt: skip

    @property
    def density_kg_m3(self) -> float:
        return isa_density(self.altitude_m)

    @property
    def dynamic_pressure_pa(self) -> float:
        return 0.5 * self.density_kg_m3 * self.airspeed_m_s**2


class AircraftDynamics:
    """Right-hand side of eqs 4.22-4.25 with every constant folded in once.

    Written in scalar float arithmetic because it runs twice per 1 ms plant step and
    numpy's per-call overhead on 4-element arrays would dominate.
    """

    def __init__(self, params: AircraftParams = AircraftParams()):
        self.params = params
        qbar = params.dynamic_pressure_pa
        v = params.airspeed_m_s
        self._k_side = qbar * params.wing_area_m2 / (params.mass_kg * v)
        self._k_roll = qbar * params.wing_area_m2 * params.span_m / params.ixx_kg_m2
        self._k_yaw = qbar * params.wing_area_m2 * params.span_m / params.izz_kg_m2
        self._rate_scale = params.span_m / (2.0 * v)
        self._sin_a = math.sin(params.alpha_rad)
        self._cos_a = math.cos(params.alpha_rad)
        self._tan_a = math.tan(params.alpha_rad)
        self._g_cos_a_over_v = params.g_m_s2 * self._cos_a / v
        self._nonlinear = params.nonlinear

    def _coefficient(self, c: AeroCoefficients, beta, p, r, da, dr):
        linear = c.beta * beta + (c.p * p + c.r * r) * self._rate_scale + c.da * da + c.dr * dr
        if self._nonlinear:
            return linear + (c.beta3 * beta + c.beta2) * beta * beta
        return linear

    def derivatives(self, beta: float, p: float, r: float, phi: float, da: float, dr: float):
        """(beta_dot, p_dot, r_dot, phi_dot) in rad/s and rad/s^2."""
        prm = self.params
        cy = self._coefficient(prm.cy, beta, p, r, da, dr)
        cl = self._coefficient(prm.cl, beta, p, r, da, dr)
        cn = self._coefficient(prm.cn, beta, p, r, da, dr)
        if self._nonlinear:
            gravity = self._g_cos_a_over_v * math.sin(phi)
            phi_dot = p + r * self._tan_a * math.cos(phi)
        else:
            gravity = self._g_cos_a_over_v * phi
            phi_dot = p + r * self._tan_a
        beta_dot = self._k_side * cy - r * self._cos_a + p * self._sin_a + gravity
        return beta_dot, self._k_roll * cl, self._k_yaw * cn, phi_dot

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Vector form, x = [beta, p, r, phi], u = [da, dr], for linearisation and tests."""
        return np.array(self.derivatives(*map(float, x), *map(float, u)))
