"""Taking a slow task's input from its zenoh subscriber at the task's release.

Messages are tagged with the plant tick they belong to. At step j the task wants the
message of tick j*N exactly: older ones are stale (counted, dropped), a newer one is kept
for its own step, and if the wanted one has not arrived yet the task waits for it,
sleeping in short slices so that the I/O threads sharing its CPU can deliver it.
Messages with a negative tick are the senders' warm-up traffic and are ignored, and so
are those of ticks that are not this task's releases (the clock task's I/O process puts
a sample on one key for every reader, each at its own releases).
"""

from __future__ import annotations

import time

from rt_target.runtime.realtime import sleep_until_ns

POLL_NS = 50_000


class Mailbox:
    def __init__(self, subscriber, decode, kind: int, tick_of=lambda message: message.tick, period_ticks: int = 1):
        self._subscriber = subscriber
        self._tick_of = tick_of
        self._decode = decode
        self._kind = kind
        self._period = period_ticks
        self._held: dict[int, object] = {}
        self.stale = 0

    def _drain(self) -> None:
        while (sample := self._subscriber.try_recv()) is not None:
            message = self._decode(sample, self._kind)
            if message is None:
                continue
            tick = self._tick_of(message)
            if tick >= 0 and tick % self._period == 0:
                self._held[tick] = message

    def take_all_until(self, tick: int) -> list:
        """Every held message up to and including `tick`, in tick order."""
        self._drain()
        due = sorted(t for t in self._held if t <= tick)
        return [self._held.pop(t) for t in due]

    def take(self, tick: int, deadline_ns: int, stop=lambda: False):
        """The message of `tick`, waiting for it until `deadline_ns`; None if it never came."""
        while True:
            self._drain()
            for old in [t for t in self._held if t < tick]:
                del self._held[old]
                self.stale += 1
            if tick in self._held:
                return self._held.pop(tick)
            now = time.monotonic_ns()
            if now >= deadline_ns or stop():
                return None
            sleep_until_ns(min(now + POLL_NS, deadline_ns))
