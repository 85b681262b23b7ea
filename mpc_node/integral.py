"""The integral action added to the MPC's output (thesis sec. 3.4, eq 3.25, Figure 3.3).

u_int(n) = u_int(n-1) + K_I [t(n) - t(n-1)] e(n), e = reference - measured output, by
forward Euler at the MPC task's own period. Each integral feeds one input from one
output's error: beta -> rudder, p -> aileron. The sign of K_I is the sign of the
model's B entry for that (output, input) pair, so that the integral pushes the output
towards its reference whatever the discovered model's sign convention; the magnitude
comes from the scenario. The integral is outside the QP: the MPC's prediction does
not see it, which is what lets it remove the offset the MPC's model leaves (an MPC that
predicted the integral's input would plan it away).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BETA, P_RATE = 0, 1  # output indices (states [beta, p, r, phi])
AILERON, RUDDER = 0, 1  # input indices ([da, dr])


@dataclass(frozen=True)
class IntegralLoop:
    output: int
    input: int
    gain: float  # signed K_I, input units per (output units * s)


@dataclass(frozen=True)
class IntegralAction:
    loops: tuple[IntegralLoop, ...]
    dt_s: float
    limits: np.ndarray  # (nu,) |u_int| never exceeds the input's amplitude limit (anti-windup)

    @classmethod
    def from_model(cls, B, gain_p: float, gain_beta: float, dt_s: float, limits) -> "IntegralAction":
        """Signed gains from the discrete B: K_I(beta->dr) ~ sign B[0,1], K_I(p->da) ~ sign B[1,0].

        A zero B entry means the model sees no effect of that input on that output: the
        loop's gain is then 0 (an integral through a zero gain could only wind up).
        """
        B = np.asarray(B, dtype=float)
        if B.shape[0] < 2 or B.shape[1] < 2:
            raise ValueError(f"B has shape {B.shape}: the integral loops need outputs beta, p and inputs da, dr")
        if not dt_s > 0:
            raise ValueError(f"dt_s = {dt_s}: the integration period must be > 0")
        loops = (
            IntegralLoop(P_RATE, AILERON, float(np.sign(B[P_RATE, AILERON])) * abs(gain_p)),
            IntegralLoop(BETA, RUDDER, float(np.sign(B[BETA, RUDDER])) * abs(gain_beta)),
        )
        return cls(loops, float(dt_s), np.asarray(limits, dtype=float))

    @property
    def gains(self) -> dict[str, float]:
        return {"p->da": self.loops[0].gain, "beta->dr": self.loops[1].gain}

    def step(self, u_int, reference, measured) -> np.ndarray:
        """The next integral outputs (nu,) from the errors reference - measured."""
        return np.array(self.step_values(u_int, reference, measured))

    def step_values(self, u_int, reference, measured) -> list[float]:
        """`step` as a list of floats: the controller's own path (numpy's elementwise
        results, without numpy's per-call cost on two elements)."""
        u_next = [float(v) for v in u_int]
        for loop in self.loops:
            error = reference[loop.output] - measured[loop.output]
            u_next[loop.input] += loop.gain * self.dt_s * error
        limits = self.limits
        for i, v in enumerate(u_next):  # np.clip(u_next, -limits, limits)
            lo, hi = -limits[i], limits[i]
            v = v if v > lo else lo
            u_next[i] = float(v if v < hi else hi)
        return u_next
