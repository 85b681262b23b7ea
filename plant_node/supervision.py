"""What the plant takes from the MPC, what it flies when the MPC's commands stop coming,
and when a flight has departed: the plant's side of a flight-control computer's monitors.

- **Command check.** At each MPC effective tick of the control phase the command due then
  is taken only if both deflections are finite and within the actuators' position
  limits; anything else is dropped (counted as rejected) and the last command is held,
  exactly as for a command that did not come (counted as missing).
- **Reversion.** After `reversion_after` such ticks in a row the plant reverts: it flies
  the classical law (`reversion = "classic"`, its integrators starting at zero) or holds
  the last good command (`"hold"`), and records the tick and why.
- **Re-engagement.** While reverted, `reengage_after` valid MPC commands in a row hand the
  aircraft back to the MPC, the last of them flown at its tick (0: never, the reversion
  latches to the end of the run). The MPC re-plans from the command in effect at every
  sample (mpc_node/task.py), so the hand-back needs no extra transfer logic.
- **Departure.** A true state with |beta| or |p| beyond the stated limits, or a
  non-finite beta, p, r or phi, is a departure: the schedulers end the run at that tick.

All of it is a pure function of the commands seen, so the lockstep simulation and the
real-time plant revert, re-engage and depart at the same ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from rt_target.core.flight import REVERSION_MODES, SupervisionConfig


@dataclass(frozen=True)
class SupervisionState:
    bad_in_a_row: int = 0
    good_in_a_row: int = 0  # counted while reverted only
    reverted: bool = False
    missing: int = 0
    rejected: int = 0
    reversions: tuple = ()  # (tick, reason) of each reversion
    reengagements: tuple = ()  # tick of each hand-back to the MPC

    def to_dict(self) -> dict:
        return {"missing": self.missing, "rejected": self.rejected, "reversions": [list(r) for r in self.reversions],
                "reengagements": list(self.reengagements)}  # fmt: skip


class CommandSupervisor:
    """Takes (or refuses) the MPC command due at an effective tick; decides who flies."""

    def __init__(self, config: SupervisionConfig, position_limits_rad: tuple[float, float], source: str = "MPC"):
        if config.reversion not in REVERSION_MODES:
            raise ValueError(f"reversion = {config.reversion!r}: must be one of {', '.join(REVERSION_MODES)}")
        self.config = config
        self.source = source  # whose commands, for the reasons a reversion gives
        self.da_limit, self.dr_limit = position_limits_rad
        self.classic_when_reverted = config.reversion == "classic"
        self._beta_max = math.radians(config.departure_beta_deg)
        self._p_max = math.radians(config.departure_p_dps)

    @property
    def departure_limits(self) -> tuple[float, float]:
        """(|beta| limit rad, |p| limit rad/s), for the compiled plant tick."""
        return self._beta_max, self._p_max

    def initial_state(self) -> SupervisionState:
        return SupervisionState()

    def valid(self, command) -> bool:
        """Finite and within the position limits (a NaN fails every comparison)."""
        try:
            da, dr = command
        except (TypeError, ValueError):
            return False
        return abs(da) <= self.da_limit and abs(dr) <= self.dr_limit

    def take(self, state: SupervisionState, tick: int, command) -> tuple[SupervisionState, tuple | None]:
        """At an effective tick of the control phase: (next state, the command to fly or
        None to hold). `command` is what arrived for this tick, None if nothing did."""
        if command is not None and self.valid(command):
            taken = (float(command[0]), float(command[1]))
            if not state.reverted:  # the usual case: no new state object on the plant's tick
                return (state if state.bad_in_a_row == 0 else replace(state, bad_in_a_row=0)), taken
            good = state.good_in_a_row + 1
            if self.config.reengage_after and good >= self.config.reengage_after:
                state = replace(state, reverted=False, bad_in_a_row=0, good_in_a_row=0,
                                reengagements=state.reengagements + (tick,))  # fmt: skip
                return state, taken
            return replace(state, bad_in_a_row=0, good_in_a_row=good), None
        missing = command is None
        state = replace(
            state,
            bad_in_a_row=state.bad_in_a_row + 1,
            good_in_a_row=0,
            missing=state.missing + missing,
            rejected=state.rejected + (not missing),
        )
        if not state.reverted and state.bad_in_a_row >= self.config.reversion_after:
            why = f"{state.bad_in_a_row} {self.source} commands in a row {'missing' if missing else 'missing or rejected'}"
            state = replace(state, reverted=True, reversions=state.reversions + ((tick, why),))
        return state, None

    def flies_classic(self, state: SupervisionState) -> bool:
        return state.reverted and self.classic_when_reverted

    def departure(self, x) -> str | None:
        """Why the true state x (beta, p, r, phi first) has departed, or None."""
        beta, p, r, phi = x[0], x[1], x[2], x[3]
        if abs(beta) <= self._beta_max and abs(p) <= self._p_max and abs(r) < math.inf and abs(phi) < math.inf:
            return None
        if not all(math.isfinite(v) for v in (beta, p, r, phi)):
            return "the aircraft state is not finite"
        if not abs(beta) <= self._beta_max:
            return f"|beta| {math.degrees(abs(beta)):.2f} deg > {self.config.departure_beta_deg:g} deg"
        return f"|p| {math.degrees(abs(p)):.2f} deg/s > {self.config.departure_p_dps:g} deg/s"
