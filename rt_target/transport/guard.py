"""The one door of an agent's zenoh session to the network: a listener that bounds what any
connection may cost, so that a flood of junk costs the flooder, not the run.

Zenoh's own TLS listener sleeps 100 ms after every handshake that fails (its accept loop
takes a failed handshake for a full descriptor table: eclipse-zenoh/zenoh#2685), so a few
thousand junk connections in 3 s kept an agent deaf for minutes, their descriptors held
meanwhile. Here the agent's session listens on a unix socket in a private directory
(0700), and this guard alone listens on the network, in a thread of its own:

- a connection must finish its TLS handshake (mutual: a certificate of the run's CA) within
  `handshake_timeout_s`, or, in the clear (`tls=None`), draw zenoh's first answer within
  it (a zenoh handshake begun); until then it is *pending*;
- at most `max_pending` are pending: past that, the oldest pending one of the peer address
  with the most pending is closed, so a flooder evicts its own connections first and a
  launcher's few, whose handshake takes milliseconds, go through;
- at most `max_links` pass at once; one more is closed after its handshake;
- every connection is closed on every path: a failed handshake, a timeout, an eviction,
  either side's end.

A connection that passes is piped byte for byte to the session's socket: zenoh's own
handshake, lease and keep-alive then run over it as over a direct link.
"""

from __future__ import annotations

import asyncio
import socket
import ssl
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass

HANDSHAKE_TIMEOUT_S = 3.0
MAX_PENDING = 64
MAX_LINKS = 32


@dataclass
class GuardCounts:
    accepted: int = 0  # TCP connections taken
    passed: int = 0  # handshakes completed and piped to the session
    failed: int = 0  # handshakes that failed (junk, no certificate, another CA's) or ended early
    timed_out: int = 0  # handshakes not done within the timeout
    evicted: int = 0  # pending connections closed to make room
    refused: int = 0  # past max_links
    pending: int = 0  # now
    links: int = 0  # now


class _Link(asyncio.Protocol):
    """One side of a piped connection: what it receives goes to its peer's transport, and
    it stops reading while its peer cannot keep up."""

    def __init__(self, on_lost):
        self.transport = None
        self.peer: _Link | None = None
        self.buffer: list[bytes] = []  # what came before the peer was connected
        self.on_lost = on_lost
        self.got_data = asyncio.get_running_loop().create_future()

    def connection_made(self, transport) -> None:
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        if not self.got_data.done():
            self.got_data.set_result(True)
        if self.peer is not None and self.peer.transport is not None:
            self.peer.transport.write(data)
        else:
            self.buffer.append(data)

    def eof_received(self):
        return False  # close: zenoh's links end whole

    def connection_lost(self, exc) -> None:
        if not self.got_data.done():
            self.got_data.set_result(False)
        self.on_lost()

    def pause_writing(self) -> None:
        if self.peer is not None and self.peer.transport is not None:
            self.peer.transport.pause_reading()

    def resume_writing(self) -> None:
        if self.peer is not None and self.peer.transport is not None:
            self.peer.transport.resume_reading()

    def abort(self) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.abort()


class _Connection:
    def __init__(self, peer: str, link: _Link):
        self.peer, self.link, self.since = peer, link, time.monotonic()
        self.evicted = False
        self.up: _Link | None = None
        self.ended = asyncio.get_running_loop().create_future()

    def end(self) -> None:
        if not self.ended.done():
            self.ended.set_result(None)

    def abort(self) -> None:
        self.link.abort()
        if self.up is not None:
            self.up.abort()
        self.end()


class Guard:
    """Listens on `address`:`port` (TCP) and pipes each connection that passes to the unix
    socket `upstream`; `tls`: the server context that checks the peer's certificate
    (rt_target.transport.tls.server_context), None in the clear."""

    def __init__(self, address: str, port: int, upstream: str, tls: ssl.SSLContext | None = None, *,
                 handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S, max_pending: int = MAX_PENDING,
                 max_links: int = MAX_LINKS):  # fmt: skip
        self.upstream, self.tls = upstream, tls
        self.handshake_timeout_s, self.max_pending, self.max_links = handshake_timeout_s, max_pending, max_links
        self.counts = GuardCounts()
        self._pending: dict[int, _Connection] = {}  # in arrival order
        self._open: set[_Connection] = set()
        family = socket.AF_INET6 if ":" in address else socket.AF_INET
        sock = socket.create_server((address.strip("[]"), port), family=family, backlog=4096)
        self.port = sock.getsockname()[1]
        self.loop = asyncio.new_event_loop()
        self.server = self.loop.run_until_complete(self.loop.create_server(self._accepted, sock=sock))
        self.thread = threading.Thread(target=self.loop.run_forever, name="agent-guard", daemon=True)
        self.thread.start()

    def _accepted(self) -> _Link:
        holder = {}
        link = _Link(lambda: holder["c"].end() if "c" in holder else None)
        original = link.connection_made

        def made(transport):
            original(transport)
            peer = (transport.get_extra_info("peername") or ("?",))[0]
            connection = holder["c"] = _Connection(peer, link)
            self.counts.accepted += 1
            self._open.add(connection)
            self._admit(connection)
            asyncio.ensure_future(self._serve(connection))

        link.connection_made = made
        return link

    # ------------------------------------------------------------------ pending
    def _admit(self, connection: _Connection) -> None:
        self._pending[id(connection)] = connection
        while len(self._pending) > self.max_pending:
            by_peer = Counter(c.peer for c in self._pending.values())
            busiest = by_peer.most_common(1)[0][0]
            victim = next(c for c in self._pending.values() if c.peer == busiest)
            del self._pending[id(victim)]
            victim.evicted = True
            self.counts.evicted += 1
            victim.abort()
        self.counts.pending = len(self._pending)

    def _settle(self, connection: _Connection) -> bool:
        """No longer pending; False if it was evicted or ended meanwhile."""
        self._pending.pop(id(connection), None)
        self.counts.pending = len(self._pending)
        return not connection.evicted and not connection.ended.done()

    # -------------------------------------------------------------- connections
    async def _serve(self, connection: _Connection) -> None:
        loop = asyncio.get_running_loop()
        link = connection.link
        linked = False
        try:
            if self.tls is not None:
                raw = link.transport
                raw.pause_reading()
                try:
                    secured = await loop.start_tls(raw, link, self.tls, server_side=True,
                                                   ssl_handshake_timeout=self.handshake_timeout_s)  # fmt: skip
                except (asyncio.TimeoutError, TimeoutError):
                    self.counts.timed_out += 1
                    return
                except (OSError, ssl.SSLError, EOFError, ConnectionError, RuntimeError):
                    if not connection.evicted:
                        self.counts.failed += 1
                    return
                if secured is None or secured.is_closing():
                    if not connection.evicted:
                        self.counts.failed += 1
                    return
                link.transport = secured
                if not self._settle(connection):
                    return
                if self.counts.links >= self.max_links:
                    self.counts.refused += 1
                    return
            up = connection.up = _Link(connection.end)
            link.transport.pause_reading()
            await loop.create_unix_connection(lambda: up, self.upstream)
            link.peer, up.peer = up, link
            for data in link.buffer:
                up.transport.write(data)
            link.buffer.clear()
            link.transport.resume_reading()
            if self.tls is None:
                # In the clear: pending until the session has answered (a zenoh handshake begun).
                try:
                    answered = await asyncio.wait_for(asyncio.shield(up.got_data), self.handshake_timeout_s)
                except asyncio.TimeoutError:
                    self.counts.timed_out += 1
                    return
                if not answered or not self._settle(connection):
                    if not connection.evicted:
                        self.counts.failed += 1
                    return
                if self.counts.links >= self.max_links:
                    self.counts.refused += 1
                    return
            self.counts.passed += 1
            self.counts.links += 1
            linked = True
            await connection.ended
        except (OSError, ssl.SSLError, EOFError, ConnectionError):
            if not connection.evicted:
                self.counts.failed += 1
        finally:
            if linked:
                self.counts.links -= 1
            self._settle(connection)
            self._open.discard(connection)
            connection.abort()

    # ------------------------------------------------------------------ control
    def snapshot(self) -> dict:
        return asdict(self.counts)

    def close(self) -> None:
        async def shut():
            self.server.close()
            for connection in list(self._open):
                connection.abort()
            others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for task in others:
                task.cancel()
            await asyncio.gather(*others, return_exceptions=True)

        if self.loop.is_running():
            asyncio.run_coroutine_threadsafe(shut(), self.loop).result(5.0)
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(5.0)
        self.loop.close()
