"""The aircraft's pose for the 3-D view: where it goes and how it sits, from the lateral
states.

The lateral-directional model flies its trim: constant airspeed V, angle of attack α and
altitude, wings level at the start, pitch θ = α (level flight). Its states are the
sideslip β, the roll rate p, the yaw rate r and the bank φ. The view adds:
- the heading, integrated from the Euler-angle rate ψ' = (q sin φ + r cos φ) / cos θ with
  q = 0 (the model has no pitch rate);
- the position, flown at V along the track χ = ψ + β in the horizontal plane;
- the attitude: the rotation from the body axes (forward, right, down) to north-east-down,
  ψ then θ then φ.
What it leaves out: everything the longitudinal dynamics would change in a turn (a banked
aircraft at constant α loses lift and sinks; θ and V move), and wind. The picture is the
lateral model's, not the full aircraft's.
"""

from __future__ import annotations

import math

import numpy as np

from plant_node.aircraft import AircraftParams


class FlightPath:
    """Heading and position integrated sample by sample (the view's samples, `dt_s` apart)."""

    def __init__(self, params: AircraftParams = AircraftParams()):
        self.airspeed = params.airspeed_m_s
        self.theta = params.alpha_rad  # level flight at trim
        self.alpha = params.alpha_rad
        self.psi = 0.0
        self.position = np.zeros(3)  # north, east, down (m) from where the run began

    def update(self, dt_s, beta, r, phi) -> dict[str, np.ndarray]:
        """Per sample (`dt_s`: since the one before, each or all): `position` (n, 3) NED,
        `quaternion` (n, 4) x y z w (body to NED), and `velocity_body` (n, 3) the air
        velocity's direction in body axes (the sideslip)."""
        beta, r, phi = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (beta, r, phi))
        n = beta.size
        dts = np.broadcast_to(np.asarray(dt_s, dtype=float), (n,))
        positions, psis = np.empty((n, 3)), np.empty(n)
        cos_theta = math.cos(self.theta)
        for i in range(n):
            dt_s = float(dts[i])
            self.psi += r[i] * math.cos(phi[i]) / cos_theta * dt_s
            chi = self.psi + beta[i]
            self.position = self.position + self.airspeed * dt_s * np.array([math.cos(chi), math.sin(chi), 0.0])
            positions[i], psis[i] = self.position, self.psi
        velocity = np.column_stack([np.cos(beta) * math.cos(self.alpha), np.sin(beta), np.cos(beta) * math.sin(self.alpha)])
        return {"position": positions, "quaternion": euler_to_quaternion(phi, np.full(n, self.theta), psis),
                "velocity_body": velocity}  # fmt: skip


class LivePose:
    """The 3-D view's source: the plant's record rows (decimated) to poses, across batches."""

    def __init__(self, tick_s: float):
        self.tick_s = tick_s
        self.path = FlightPath()
        self.last_tick = None

    def update(self, rows: dict) -> dict[str, np.ndarray]:
        ticks = np.asarray(rows["step"], dtype=np.int64)
        before = ticks[0] if self.last_tick is None else self.last_tick
        dt = np.diff(np.concatenate([[before], ticks])) * self.tick_s
        self.last_tick = int(ticks[-1])
        state = np.asarray(rows["state"])
        return self.path.update(dt, state[:, 0], state[:, 2], state[:, 3])


def euler_to_quaternion(phi, theta, psi) -> np.ndarray:
    """(n, 4) x y z w of the rotation psi about z, then theta about y, then phi about x."""
    cr, sr = np.cos(np.asarray(phi) / 2), np.sin(np.asarray(phi) / 2)
    cp, sp = np.cos(np.asarray(theta) / 2), np.sin(np.asarray(theta) / 2)
    cy, sy = np.cos(np.asarray(psi) / 2), np.sin(np.asarray(psi) / 2)
    return np.column_stack([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ])  # fmt: skip


def airframe(span_m: float = AircraftParams().span_m) -> list[np.ndarray]:
    """A simple aircraft as line strips in body axes (forward, right, down; m): fuselage,
    swept wings, tailplane and fin, to the thesis aircraft's 12 m span."""
    s = span_m / 2
    return [
        np.array([[9.0, 0, 0], [-8.0, 0, 0]]),  # fuselage
        np.array([[2.0, 0, 0], [-3.0, -s, 0], [-4.5, -s, 0], [-3.0, 0, 0], [-4.5, s, 0], [-3.0, s, 0], [2.0, 0, 0]]),
        np.array([[-6.0, 0, 0], [-8.0, -2.5, 0], [-8.5, -2.5, 0], [-8.0, 0, 0], [-8.5, 2.5, 0], [-8.0, 2.5, 0],
                  [-6.0, 0, 0]]),  # tailplane
        np.array([[-5.0, 0, 0], [-8.0, 0, -3.5], [-8.8, 0, -3.5], [-8.0, 0, 0]]),  # fin (up is -z)
    ]  # fmt: skip
