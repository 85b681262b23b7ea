"""A link with delay, jitter, loss and cuts, in user space: a TCP proxy between two hosts.

This kernel has no `netem` qdisc, so the link is emulated where the bytes pass: the proxy
accepts on LISTEN and forwards each direction to TARGET, holding every chunk it reads
until its due time, in order.
- The due time is the read time plus `delay` plus a uniform `jitter`.
- A TCP stream hides loss as a retransmission: the lost segment and everything behind it
  wait for the retransmission timeout. So with probability `loss` a chunk is held
  `rto` longer, and the chunks behind it with it.
- During a cut (`--cut START:SECONDS`, from the proxy's start) nothing is forwarded; what
  was read waits, as a TCP stream would over a dead link, and flows once the cut ends.

    python tools/link_proxy.py --listen 10.77.0.2:7448 --target 10.77.0.1:7447 \\
        --delay-ms 0.2 --jitter-ms 0.05 --loss 0.001 [--cut 55:2]

It prints one JSON line when it listens and one with its counts when stopped (SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import queue
import random
import signal
import socket
import threading
import time


class Link:
    def __init__(self, delay_s: float, jitter_s: float, loss: float, rto_s: float, cuts, seed: int = 1):
        self.delay_s, self.jitter_s, self.loss, self.rto_s = delay_s, jitter_s, loss, rto_s
        self.cuts = cuts  # [(start_s, end_s)] from t0
        self.t0 = time.monotonic()
        self.random = random.Random(seed)
        self.lock = threading.Lock()
        self.counts = {"chunks": 0, "bytes": 0, "lost": 0, "held_by_cut": 0, "late_us_max": 0.0}

    def due(self, now: float, previous_due: float) -> float:
        with self.lock:
            t = now + self.delay_s + self.random.uniform(0.0, self.jitter_s)
            if self.loss and self.random.random() < self.loss:
                t += self.rto_s
                self.counts["lost"] += 1
            for start, end in self.cuts:
                if start <= t - self.t0 < end:
                    t = self.t0 + end
                    self.counts["held_by_cut"] += 1
        return max(t, previous_due)  # a stream keeps its order

    def pipe(self, source: socket.socket, sink: socket.socket) -> None:
        """One direction: a reader stamps each chunk's due time, a writer sends it then.
        Threads, not an event loop: epoll waits in whole milliseconds, and a delay of 0.2 ms
        must be 0.2 ms (time.sleep is good to tens of microseconds)."""
        chunks: queue.Queue = queue.Queue()

        def deliver():
            while (item := chunks.get())[1] is not None:
                due, data = item
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                late_us = (time.monotonic() - due) * 1e6
                with self.lock:
                    self.counts["late_us_max"] = max(self.counts["late_us_max"], late_us)
                try:
                    sink.sendall(data)
                except OSError:
                    break
            try:
                sink.shutdown(socket.SHUT_WR)
            except OSError:
                pass

        writer = threading.Thread(target=deliver, daemon=True)
        writer.start()
        last_due = 0.0
        try:
            while data := source.recv(65536):
                last_due = self.due(time.monotonic(), last_due)
                with self.lock:
                    self.counts["chunks"] += 1
                    self.counts["bytes"] += len(data)
                chunks.put((last_due, data))
        except OSError:
            pass
        finally:
            chunks.put((0.0, None))
            writer.join()


def _address(spec: str) -> tuple[str, int]:
    host, _, port = spec.rpartition(":")
    return host.strip("[]"), int(port)


def forward(link: Link, listen: str, target: str) -> socket.socket:
    server = socket.create_server(_address(listen), reuse_port=False)

    def accept():
        while True:
            try:
                client, _ = server.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(_address(target))
            except OSError:
                client.close()
                continue
            for s in (client, upstream):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            threading.Thread(target=link.pipe, args=(client, upstream), daemon=True).start()
            threading.Thread(target=link.pipe, args=(upstream, client), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    return server


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--listen", required=True, action="append", metavar="HOST:PORT",
                        help="repeatable: the i-th --listen forwards to the i-th --target")
    parser.add_argument("--target", required=True, action="append", metavar="HOST:PORT")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay added to each direction")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="uniform extra delay, 0..this")
    parser.add_argument("--loss", type=float, default=0.0, help="probability a chunk is lost (and retransmitted)")
    parser.add_argument("--rto-ms", type=float, default=200.0, help="the retransmission timeout a loss costs (Linux's minimum: 200 ms)")
    parser.add_argument("--cut", action="append", metavar="START:SECONDS", help="no bytes pass for SECONDS from START s")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if not 0.0 <= args.loss < 1.0 or args.delay_ms < 0 or args.jitter_ms < 0:
        parser.error("--loss must lie in [0, 1) and the delays must be >= 0")
    if len(args.listen) != len(args.target):
        parser.error(f"{len(args.listen)} --listen but {len(args.target)} --target: give them in pairs")
    cuts = []
    for cut in args.cut or []:
        start, _, seconds = cut.partition(":")
        cuts.append((float(start), float(start) + float(seconds)))
    link = Link(args.delay_ms / 1e3, args.jitter_ms / 1e3, args.loss, args.rto_ms / 1e3, cuts, args.seed)
    stop = {signal.SIGTERM, signal.SIGINT}
    signal.pthread_sigmask(signal.SIG_BLOCK, stop)  # the threads inherit it; the main thread waits for it
    servers = [forward(link, listen, target) for listen, target in zip(args.listen, args.target)]
    print(json.dumps({"listening": args.listen, "target": args.target}), flush=True)
    signal.sigwait(stop)
    for server in servers:
        server.close()
    print(json.dumps(link.counts), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
