"""Another host's CLOCK_MONOTONIC against ours, the way NTP measures it: offset, drift and
how sure we are.

Each host has its own monotonic clock: its zero is the host's boot, and its rate is the
host's oscillator. A run across hosts needs a time base. The plant's host is the master.
Every other host estimates its clock against the master's with round trips over zenoh and
releases its tasks in master time. One round trip gives four stamps:

    t1  we send a ping        (our clock)
    t2  the master gets it    (its clock)
    t3  the master answers    (its clock)
    t4  we get the answer     (our clock)

offset = ((t2 - t1) + (t3 - t4)) / 2  is master time minus ours, exact when the two legs
take as long; delay = (t4 - t1) - (t3 - t2)  is the time on the wire. Whatever the split
between the legs, the true offset lies within +-delay/2 of the estimate. So the
quickest round trips give the best estimates, and the largest of their half delays is
the bound (NTP's clock filter). Drift is the slope between the quickest round trips of the first and the
last window: two oscillators of the same nominal rate differ by some parts per million,
and a longer exchange measures that better (the bound is the half delays over the span).

`estimate(samples)` is pure arithmetic on stamps. `ClockServer` and `measure` carry the
stamps over a zenoh session (any transport the run uses: unix socket, TCP, TLS).
"""

from __future__ import annotations

import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

PING = struct.Struct("<qq")  # sequence, t1
PONG = struct.Struct("<qqqq")  # sequence, t1, t2, t3


@dataclass(frozen=True)
class ClockEstimate:
    offset_ns: float  # master minus ours, at `at_ns` of our clock
    uncertainty_ns: float  # the true offset lies within +- this
    drift_ppm: float  # how fast the master's clock gains on ours, parts per million
    drift_uncertainty_ppm: float  # the true drift lies within +- this
    at_ns: int  # our clock's time the offset refers to
    round_trips: int
    best_delay_ns: int
    median_delay_ns: float

    def master_time(self, ours_ns: int) -> float:
        """Our clock's reading turned into master time."""
        return ours_ns + self.offset_ns + self.drift_ppm * 1e-6 * (ours_ns - self.at_ns)

    def uncertainty_at(self, ours_ns: int) -> float:
        """The bound on `master_time(ours_ns)`: it grows with the drift's own uncertainty."""
        return self.uncertainty_ns + self.drift_uncertainty_ppm * 1e-6 * abs(ours_ns - self.at_ns)

    def to_dict(self) -> dict:
        return {"offset_ns": self.offset_ns, "uncertainty_ns": self.uncertainty_ns, "drift_ppm": self.drift_ppm,
                "drift_uncertainty_ppm": self.drift_uncertainty_ppm, "round_trips": self.round_trips,
                "best_delay_ns": self.best_delay_ns, "median_delay_ns": self.median_delay_ns}  # fmt: skip


def estimate(samples, windows: int = 4) -> ClockEstimate:
    """The offset, the drift and their bounds from round trips (t1, t2, t3, t4), in ns.

    The exchange is cut into `windows` windows; in each, the quickest round trip gives an
    offset good to its half delay. The drift is the slope through the first and last
    windows' picks, good to the sum of their half delays over the time between them. The
    offset is the last window's pick, carried to the end of the exchange by the drift."""
    s = np.asarray(samples, dtype=np.int64).reshape(-1, 4)
    if len(s) < 2:
        raise ValueError(f"{len(s)} round trips: at least 2 are needed to estimate a clock")
    t1, t2, t3, t4 = s.T
    delay = (t4 - t1) - (t3 - t2)
    if np.any(delay < 0):
        raise ValueError("a round trip with a negative delay: the stamps are not (t1, t2, t3, t4) of one exchange")
    offset = ((t2 - t1) + (t3 - t4)) / 2.0
    mid = (t1 + t4) // 2
    picks = [int(w[np.argmin(delay[w])]) for w in np.array_split(np.arange(len(s)), min(windows, len(s))) if len(w)]
    first, last = picks[0], picks[-1]
    span = float(mid[last] - mid[first])
    if span > 0:
        drift = (offset[last] - offset[first]) / span
        drift_bound = (delay[first] + delay[last]) / 2.0 / span
    else:
        drift, drift_bound = 0.0, 0.0
    at = int(mid[-1])
    carry = float(at - mid[last])
    return ClockEstimate(
        offset_ns=float(offset[last] + drift * carry),
        uncertainty_ns=float(delay[last] / 2.0 + drift_bound * carry),
        drift_ppm=float(drift * 1e6),
        drift_uncertainty_ppm=float(drift_bound * 1e6),
        at_ns=at,
        round_trips=len(s),
        best_delay_ns=int(delay.min()),
        median_delay_ns=float(np.median(delay)),
    )


SYNC_DAEMONS = ("ptp4l", "phc2sys", "chronyd", "ntpd", "systemd-timesyn")  # /proc/*/comm is cut at 15 characters


def time_sync_service() -> str:
    """Which clock synchronisation runs on this host (PTP, chrony, ntpd, timesyncd), or
    "none found". It steers CLOCK_MONOTONIC's rate, and so how little two hosts drift."""
    from pathlib import Path

    found = set()
    for comm in Path("/proc").glob("[0-9]*/comm"):
        try:
            name = comm.read_text().strip()
        except OSError:
            continue
        if name in SYNC_DAEMONS:
            found.add(name)
    return ", ".join(sorted(found)) or "none found"


def _open(secret: bytes | None, purpose: str, data: bytes) -> bytes | None:
    """A ping's or pong's bytes: as they came without `secret`, else unsealed (None if
    they are not sealed with it: rt_target.transport.agent_auth)."""
    if secret is None:
        return data
    from rt_target.transport.agent_auth import AgentAuthError, unseal

    try:
        return unseal(secret, purpose, data)[1]
    except AgentAuthError:
        return None


def _close(secret: bytes | None, purpose: str, data: bytes) -> bytes:
    if secret is None:
        return data
    from rt_target.transport.agent_auth import seal

    return seal(secret, purpose, 0, data)


class ClockServer:
    """The master's side: answers every ping on `key`/ping with its stamps on `key`/pong.
    With `secret` (an agent key) it answers only pings sealed with it and seals its pongs,
    so that nobody else on the link can answer for it and skew the offset."""

    def __init__(self, session, key: str, clock=time.monotonic_ns, secret: bytes | None = None):
        self.clock, self.key, self.secret = clock, key, secret
        self.publisher = session.declare_publisher(f"{key}/pong", express=True)
        self.subscriber = session.declare_subscriber(f"{key}/ping", self._on_ping)
        self.answered = 0

    def _on_ping(self, sample) -> None:
        t2 = self.clock()
        data = _open(self.secret, f"ping {self.key}", sample.payload.to_bytes())
        try:
            seq, t1 = PING.unpack(data)
        except (struct.error, TypeError):
            return  # not a ping (or not ours): ignored
        self.publisher.put(_close(self.secret, f"pong {self.key}", PONG.pack(seq, t1, t2, self.clock())))
        self.answered += 1

    def close(self) -> None:
        self.subscriber.undeclare()
        self.publisher.undeclare()


class ClockProbe:
    """Our side of the exchange with a `ClockServer` on `key`: pings, and the round trips
    that came back. `ping_until` sends them one at a time; `watch` keeps pinging in a
    thread (a run's whole length: the drift over minutes, good to a fraction of a ppm)."""

    def __init__(self, session, key: str, clock=time.monotonic_ns, secret: bytes | None = None):
        """`secret`: the agent key both sides hold; then only a pong sealed with it, for a
        ping we sent (its t1 echoed), counts."""
        self.clock, self.key, self.secret = clock, key, secret
        self.sent: dict[int, int] = {}  # sequence -> t1
        self.samples: dict[int, tuple] = {}
        self._got = threading.Condition()
        self._seq = 0
        self._stop = threading.Event()
        self._thread = None
        self.subscriber = session.declare_subscriber(f"{key}/pong", self._on_pong)
        self.publisher = session.declare_publisher(f"{key}/ping", express=True)

    def _on_pong(self, sample) -> None:
        t4 = self.clock()
        data = _open(self.secret, f"pong {self.key}", sample.payload.to_bytes())
        try:
            seq, t1, t2, t3 = PONG.unpack(data)
        except (struct.error, TypeError):
            return
        with self._got:
            if self.secret is not None and (self.sent.get(seq) != t1 or seq in self.samples):
                return  # not the answer to a ping of ours (a replay)
            self.samples[seq] = (t1, t2, t3, t4)
            self._got.notify_all()

    def ping(self, timeout_s: float) -> bool:
        """One round trip; whether it came back within `timeout_s`."""
        seq, self._seq = self._seq, self._seq + 1
        t1 = self.clock()
        with self._got:
            self.sent[seq] = t1
        self.publisher.put(_close(self.secret, f"ping {self.key}", PING.pack(seq, t1)))
        with self._got:
            return self._got.wait_for(lambda: seq in self.samples, timeout=timeout_s)

    def ping_until(self, round_trips: int, interval_s: float, timeout_s: float) -> None:
        for _ in range(round_trips):
            self.ping(timeout_s)
            time.sleep(interval_s)

    def watch(self, interval_s: float = 0.1, timeout_s: float = 0.5) -> None:
        def loop():
            while not self._stop.wait(interval_s):
                self.ping(timeout_s)

        self._thread = threading.Thread(target=loop, name="clock-probe", daemon=True)
        self._thread.start()

    def estimate(self, since: int = 0) -> ClockEstimate:
        """From the round trips of sequence `since` on."""
        with self._got:
            picked = [self.samples[k] for k in sorted(self.samples) if k >= since]
        return estimate(picked)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.subscriber.undeclare()
        self.publisher.undeclare()


def wait_for_peer(session, link_timeout_s: float) -> bool:
    """Whether a peer joined the session within `link_timeout_s` (a TLS handshake takes a few ms)."""
    deadline = time.monotonic() + link_timeout_s
    while not list(session.info.peers_zid()):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def measure(session, key: str, round_trips: int = 200, interval_s: float = 0.005, timeout_s: float = 0.5,
            clock=time.monotonic_ns, link_timeout_s: float = 10.0) -> ClockEstimate:  # fmt: skip
    """Our clock against the master's that a `ClockServer` on `key` serves: `round_trips`
    pings, one every `interval_s`; a pong later than `timeout_s` is not waited for."""
    wait_for_peer(session, link_timeout_s)
    probe = ClockProbe(session, key, clock)
    time.sleep(0.1)  # the declarations reach the master before the first ping
    try:
        probe.ping_until(round_trips, interval_s, timeout_s)
    finally:
        probe.close()
    if len(probe.samples) < 2:
        raise TimeoutError(f"{len(probe.samples)} of {round_trips} pings answered on {key}: is the master's clock served?")
    return probe.estimate()


def main(argv=None) -> int:
    """`serve --listen LOCATOR` (the master's clock) or `measure --connect LOCATOR` (ours
    against it, printed as JSON): the clock exchange on its own, between two hosts. Off
    loopback the link must be TLS (`--tls DIR --node NAME`: the run's certificates,
    rt_target.transport.tls) unless `--insecure`."""
    import argparse
    import json
    import signal
    import sys

    import zenoh

    from rt_target.transport.sessions import session_config
    from rt_target.transport.tls import insecure_warning, link_policy, tls_section

    parser = argparse.ArgumentParser(prog="python -m rt_target.transport.clock_sync")
    parser.add_argument("role", choices=["serve", "measure"])
    parser.add_argument("--listen", default=None, metavar="LOCATOR")
    parser.add_argument("--connect", default=None, metavar="LOCATOR")
    parser.add_argument("--key", default="rt/clock")
    parser.add_argument("--round-trips", type=int, default=200)
    parser.add_argument("--link-timeout", type=float, default=10.0, metavar="S", help="wait this long for the link")
    parser.add_argument("--tls", metavar="DIR", help="the run's certificates (ca.pem, NODE.pem, NODE.key)")
    parser.add_argument("--node", default=None, help="whose certificate to show (with --tls)")
    parser.add_argument("--insecure", action="store_true", help="allow a link off loopback in the clear")
    args = parser.parse_args(argv)
    listen = [args.listen] if args.listen else []
    connect = [args.connect] if args.connect else []
    refusal = link_policy(listen + connect, args.insecure)
    if refusal:
        print(f"clock_sync: {refusal}", file=sys.stderr)
        return 2
    if args.insecure and insecure_warning(listen + connect):
        print(f"clock_sync: {insecure_warning(listen + connect)}", file=sys.stderr)
    config = session_config(listen, connect)
    if args.tls:
        config.insert_json5("transport/link/tls", json.dumps(tls_section(args.tls, args.node or args.role)))
    session = zenoh.open(config)
    try:
        if args.role == "serve":
            server = ClockServer(session, args.key)
            print(json.dumps({"serving": args.key, "clock_ns": time.monotonic_ns()}), flush=True)
            stop = {signal.SIGTERM, signal.SIGINT}
            signal.pthread_sigmask(signal.SIG_BLOCK, stop)
            signal.sigwait(stop)
            server.close()
        else:
            try:
                print(json.dumps(measure(session, args.key, args.round_trips, link_timeout_s=args.link_timeout).to_dict()), flush=True)
            except TimeoutError as exc:
                print(f"clock_sync: {exc}", file=sys.stderr)
                return 1
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
