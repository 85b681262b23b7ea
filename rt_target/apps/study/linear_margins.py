"""The classical law's margins by linear analysis at trim: a cross-check of the simulated ones.

The plant (aircraft, actuators and sensors: 16 states) is linearised at trim by central
differences and closed with the classical law (linear: PI roll rate, yaw damper, PI
sideslip, interconnect; zero references). The loop is broken at one actuator input:
L(jw) = -K_i (jw I - A_i)^-1 b_i with A_i the closed loop without that input's feedback.
Gain margins from the phase crossovers, the delay margin as phase margin / crossover
frequency at each gain crossover (the smallest). Position and rate limits, the 1 kHz
sampling and the nonlinear terms are left out, so this holds at trim: flying the rolls
the simulated margin can be smaller (docs/study.md).
"""

from __future__ import annotations

import math

import numpy as np

from plant_node.claw import ClawGains
from plant_node.linearize import jacobian
from plant_node.plant import Plant, PlantParams

SURFACES = ("da", "dr")


def closed_loop(gains: ClawGains, broken: int | None = None):
    """(A of the closed loop, without the feedback into actuator `broken`), B, and the
    feedback row of every actuator input, over states [plant (16), int e_p, int e_beta]."""
    plant = Plant(PlantParams())
    A, B = jacobian(lambda x, u: np.array(plant.derivatives(tuple(x), u[0], u[1])), np.zeros(16), np.zeros(2))

    def measured(x):
        m = plant.measure(tuple(x), 0)
        return np.array([m.beta, m.p, m.r])

    C = np.zeros((3, 16))
    for j in range(16):
        dx = np.zeros(16)
        dx[j] = 1e-6
        C[:, j] = (measured(dx) - measured(-dx)) / 2e-6
    c_beta, c_p, c_r = C
    # da = k_p e_p + k_pi int e_p; dr = k_r (-r) + k_b e_b + k_bi int e_b - k_ari da; e = -measurement.
    da_row = np.concatenate([-gains.k_p * c_p, [gains.k_p_int, 0.0]])
    dr_row = np.concatenate([-gains.k_r * c_r - gains.k_beta * c_beta, [0.0, gains.k_beta_int]]) - gains.k_ari * da_row
    K = np.vstack([da_row, dr_row])
    n = 18
    A_cl = np.zeros((n, n))
    A_cl[:16, :16] = A
    A_cl[16, :16], A_cl[17, :16] = -c_p, -c_beta
    B_full = np.zeros((n, 2))
    B_full[:16] = B
    for i in range(2):
        if i != broken:
            A_cl += np.outer(B_full[:, i], K[i])
    return A_cl, B_full, K


def loop_margins(gains: ClawGains = ClawGains(), w_rad_s=None) -> dict:
    """Per surface: upper/lower gain margins (dB) and the delay margin (s) of the linear loop."""
    w = np.logspace(-2, 2.5, 8_000) if w_rad_s is None else np.asarray(w_rad_s)
    out = {}
    for i, name in enumerate(SURFACES):
        A_i, B, K = closed_loop(gains, broken=i)
        L = np.array([-(K[i] @ np.linalg.solve(1j * wk * np.eye(A_i.shape[0]) - A_i, B[:, i])) for wk in w])
        mag, phase = np.abs(L), np.angle(L)
        crossings = np.flatnonzero((np.diff(np.sign(np.sin(phase))) != 0) & (np.cos(phase[:-1]) < 0))
        gm = [-20 * math.log10(mag[k]) for k in crossings]
        dms = []
        for k in np.flatnonzero(np.diff(np.sign(mag - 1.0))):
            pm = (math.pi + phase[k] + math.pi) % (2 * math.pi) - math.pi
            if pm > 0:
                dms.append(pm / w[k])
        out[name] = {
            "gm_upper_db": min((float(g) for g in gm if g > 0), default=None),
            "gm_lower_db": max((float(g) for g in gm if g < 0), default=None),
            "dm_s": None if not dms else float(min(dms)),
        }
    return out
