"""Which MPC step takes a model update from the DMDc, and whether it came late.

A model update is due at its effective tick: the MPC step released there takes it. If
that step has no sample it does not step the MPC, so the update waits for the next step
that does. If the update arrives after a step with a sample already went by at or past
its effective tick (the DMDc or the transport was held up), the next such step takes it
all the same, since a model is still worth having, and the update is counted late: from
its effective tick on, the MPC is no longer the lockstep simulation's.
"""

from __future__ import annotations


class ModelIntake:
    def __init__(self):
        self._waiting = None  # the newest update due, not yet taken
        self._last_sampled_tick = -1  # read tick of the last step that stepped the MPC

    def offer(self, due: list) -> None:
        """The updates now due (oldest first); the newest supersedes any still waiting."""
        if due:
            self._waiting = due[-1]

    def take(self, read_tick: int):
        """(update or None, late) for a step that has its sample and steps the MPC."""
        update, self._waiting = self._waiting, None
        late = update is not None and self._last_sampled_tick >= update.effective_tick
        self._last_sampled_tick = read_tick
        return update, late
