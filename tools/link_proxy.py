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
import asyncio
import json
import random
import signal
import time


class Link:
    def __init__(self, delay_s: float, jitter_s: float, loss: float, rto_s: float, cuts, seed: int = 1):
        self.delay_s, self.jitter_s, self.loss, self.rto_s = delay_s, jitter_s, loss, rto_s
        self.cuts = cuts  # [(start_s, end_s)] from t0
        self.t0 = time.monotonic()
        self.random = random.Random(seed)
        self.counts = {"chunks": 0, "bytes": 0, "lost": 0, "held_by_cut": 0}

    def due(self, now: float, previous_due: float) -> float:
        t = now + self.delay_s + self.random.uniform(0.0, self.jitter_s)
        if self.loss and self.random.random() < self.loss:
            t += self.rto_s
            self.counts["lost"] += 1
        for start, end in self.cuts:
            if start <= t - self.t0 < end:
                t = self.t0 + end
                self.counts["held_by_cut"] += 1
        return max(t, previous_due)  # a stream keeps its order

    async def pipe(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        queue: asyncio.Queue = asyncio.Queue()

        async def deliver():
            while True:
                due, data = await queue.get()
                if data is None:
                    break
                wait = due - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                writer.write(data)
                await writer.drain()

        sender = asyncio.create_task(deliver())
        last_due = 0.0
        try:
            while data := await reader.read(65536):
                last_due = self.due(time.monotonic(), last_due)
                self.counts["chunks"] += 1
                self.counts["bytes"] += len(data)
                queue.put_nowait((last_due, data))
        finally:
            queue.put_nowait((0.0, None))
            await sender
            writer.close()


async def serve(args) -> None:
    cuts = []
    for cut in args.cut or []:
        start, _, seconds = cut.partition(":")
        cuts.append((float(start), float(start) + float(seconds)))
    link = Link(args.delay_ms / 1e3, args.jitter_ms / 1e3, args.loss, args.rto_ms / 1e3, cuts, args.seed)
    target_host, target_port = args.target.rsplit(":", 1)

    async def on_client(reader, writer):
        up_reader, up_writer = await asyncio.open_connection(target_host, int(target_port))
        await asyncio.gather(link.pipe(reader, up_writer), link.pipe(up_reader, writer), return_exceptions=True)

    host, port = args.listen.rsplit(":", 1)
    server = await asyncio.start_server(on_client, host, int(port))
    print(json.dumps({"listening": args.listen, "target": args.target}), flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    async with server:
        await stop.wait()
    print(json.dumps(link.counts), flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--listen", required=True, metavar="HOST:PORT")
    parser.add_argument("--target", required=True, metavar="HOST:PORT")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay added to each direction")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="uniform extra delay, 0..this")
    parser.add_argument("--loss", type=float, default=0.0, help="probability a chunk is lost (and retransmitted)")
    parser.add_argument("--rto-ms", type=float, default=200.0, help="the retransmission timeout a loss costs (Linux's minimum: 200 ms)")
    parser.add_argument("--cut", action="append", metavar="START:SECONDS", help="no bytes pass for SECONDS from START s")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if not 0.0 <= args.loss < 1.0 or args.delay_ms < 0 or args.jitter_ms < 0:
        parser.error("--loss must lie in [0, 1) and the delays must be >= 0")
    asyncio.run(serve(args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
