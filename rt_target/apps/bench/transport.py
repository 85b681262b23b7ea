"""Zenoh one-way latency between two processes on loopback, as a run uses zenoh.

Two child processes join a private "run" through the same `NodeRuntime` a node uses:
the sender as the plant (its CPU, SCHED_FIFO priority, spin tail, memory lock; zenoh's
I/O threads off its CPU), the receiver as the MPC, linked by the run's session config
(unix-domain socket in a private directory, no scouting, low-latency transport). The
sender publishes real wire messages at 1 kHz on a `FixedRateLoop`, like the plant: an
MPC sample (85 B) and a DMDc frame of 100 rows (4825 B), in turn, one block of each per
repeat. The receiver blocks on its subscriber and stamps each arrival; one-way latency
is arrival - the header's sender_time_ns (CLOCK_MONOTONIC is one clock for every process
of the machine), so it covers encoding, `put`, the socket, zenoh's threads and the wake-up
of the receiving Python thread. (A real node polls its subscriber at its own release
instead of blocking; that wait is part of the end-to-end delay, not of this figure.)

    python -m rt_target.apps.bench.transport --role pub|sub --config RUN_JSON ...   (the children)
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import secrets
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from rt_target.apps.bench import BenchError
from rt_target.apps.bench.timing import spread_of
from rt_target.core.signals import DmdcFrame, MpcSample
from rt_target.transport.wire import KIND_FRAME, KIND_SAMPLE, decode_header, encode_frame, encode_sample

SIZES = ("sample", "frame")
KINDS = {"sample": KIND_SAMPLE, "frame": KIND_FRAME}
REPEAT_STRIDE = 1_000_000  # tick = repeat * stride + sequence number
STOP_TICK = -2
START_MARGIN_NS = 300_000_000


def encoders(key: bytes, frame_rows: int = 100) -> dict:
    rows = np.zeros((frame_rows, 6))
    return {
        "sample": lambda tick: encode_sample(MpcSample(tick, 0, (0.0,) * 4, (0.0, 0.0), 0.0, 0.0), key),
        "frame": lambda tick: encode_frame(DmdcFrame(tick, 0, rows), key),
    }


def message_bytes() -> dict:
    return {size: len(encode(0)) for size, encode in encoders(b"").items()}


# ---------------------------------------------------------------- the two children


def _keys(prefix: str) -> dict:
    return {**{size: f"{prefix}/bench/{size}" for size in SIZES}, "stop": f"{prefix}/bench/stop"}


def publisher_main(config_path: str, repeats: int, count: int, warmup: int) -> int:
    from rt_target.runtime.loop import FixedRateLoop
    from rt_target.runtime.node import NodeRuntime

    rt = NodeRuntime("plant", config_path)
    session = rt.open_transport()
    keys = _keys(rt.topics.prefix)
    publishers = {name: session.declare_publisher(key, express=True) for name, key in keys.items()}
    rt.wait_for_subscribers(publishers)
    encode = encoders(rt.key)
    for size in SIZES:  # the transport allocates its buffers on the first message of each size
        publishers[size].put(encode[size](-1))
    rt.go_realtime()
    t0_ns = rt.ready_and_wait_start()
    blocks = [(r, size) for r in range(repeats) for size in SIZES]
    per_block = warmup + count
    total = len(blocks) * per_block
    loop = rt.loop = FixedRateLoop(t0_ns, 1_000_000, total + 1, spin_ns=rt.settings.spin_us * 1000, policy="catch_up")
    put_ns = np.zeros(total, dtype=np.int64)
    for step, _release, wake in loop.steps():
        if step == total:
            publishers["stop"].put(encode["sample"](STOP_TICK))
        else:
            block, i = divmod(step, per_block)
            r, size = blocks[block]
            tick = -1 if i < warmup else r * REPEAT_STRIDE + (i - warmup)
            start = time.monotonic_ns()
            publishers[size].put(encode[size](tick))
            put_ns[step] = time.monotonic_ns() - start
        loop.finished(step, wake)
    sizes = np.array([SIZES.index(blocks[s // per_block][1]) for s in range(total)], dtype=np.int8)
    warm = np.array([s % per_block < warmup for s in range(total)])
    rt.finish({"put_ns": put_ns, "size_index": sizes, "warmup": warm,
               **{f"timing_{k}": v for k, v in loop.log.arrays().items()}}, {"sent": int(total)})  # fmt: skip
    return 0


def subscriber_main(config_path: str, repeats: int, count: int) -> int:
    from rt_target.runtime.node import NodeRuntime

    rt = NodeRuntime("mpc", config_path)
    session = rt.open_transport()
    subscriber = session.declare_subscriber(f"{rt.topics.prefix}/bench/**")
    rt.go_realtime()
    rt.ready_and_wait_start()
    n = repeats * len(SIZES) * count
    kind = np.zeros(n, dtype=np.int16)
    tick = np.zeros(n, dtype=np.int64)
    sent_ns = np.zeros(n, dtype=np.int64)
    received_ns = np.zeros(n, dtype=np.int64)
    nbytes = np.zeros(n, dtype=np.int32)
    i = 0
    while True:
        sample = subscriber.recv()
        now = time.monotonic_ns()
        data = sample.payload.to_bytes()
        header = decode_header(data)
        if header.tick == STOP_TICK:
            break
        if header.tick < 0 or i >= n:
            continue
        kind[i], tick[i], sent_ns[i] = header.kind, header.tick, header.sender_time_ns
        received_ns[i], nbytes[i] = now, len(data)
        i += 1
    rt.finish({"kind": kind[:i], "tick": tick[:i], "sent_ns": sent_ns[:i], "received_ns": received_ns[:i],
               "bytes": nbytes[:i]}, {"received": i})  # fmt: skip
    return 0


# ---------------------------------------------------------------- the parent


class _Child:
    def __init__(self, role: str, config_path: Path, args: list[str], log_path: Path):
        from rt_target.runtime.spawn import child_env

        env = child_env()
        self.role = role
        self.log_path = log_path
        self.process = subprocess.Popen(
            [sys.executable, "-m", "rt_target.apps.bench.transport", "--role", role, "--config", str(config_path), *args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=open(log_path, "w"), text=True,
            start_new_session=True, env=env,
        )  # fmt: skip
        self.lines: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stdout:
            if line.startswith("{"):
                try:
                    self.lines.put(json.loads(line))
                except json.JSONDecodeError:
                    pass

    def wait_for(self, key: str, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                message = self.lines.get(timeout=0.05)
            except queue.Empty:
                if self.process.poll() is not None:
                    self._reader.join(5.0)  # it may still hold the last lines the process printed
                    if self.lines.empty():
                        break
                continue
            if key in message:
                return message
        tail = self.log_path.read_text().strip().splitlines()[-5:] if self.log_path.exists() else []
        raise BenchError(f"transport benchmark: the {self.role} process sent no '{key}' within {timeout_s:.0f} s "
                           f"(status {self.process.poll()}); its log: {' | '.join(tail)}")  # fmt: skip

    def send(self, obj: dict) -> None:
        self.process.stdin.write(json.dumps(obj) + "\n")
        self.process.stdin.flush()

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()


def _write_config(private_dir: str, realtime: bool) -> Path:
    from rt_target.transport import credentials
    from rt_target.runtime.heartbeat import Heartbeat
    from rt_target.runtime.launch import plan_nodes
    from rt_target.runtime.run_config import RunConfig
    from rt_target.config.scenario import load_scenario
    from rt_target.transport.sessions import Endpoints

    scenario = load_scenario()
    planned, _warnings = plan_nodes(scenario, realtime, record=False)
    nodes = {name: planned[name] for name in ("plant", "mpc")}  # the sender on the plant's CPU, the receiver on the MPC's
    endpoints = Endpoints.plan(private_dir, ("plant", "mpc"), "unix")
    config = RunConfig(f"bench-{secrets.token_hex(4)}", private_dir, private_dir, None, "mpc", scenario.noise.case,
                       scenario.noise.seed, 0, endpoints.listen, nodes, realtime, record=False)  # fmt: skip
    Heartbeat(config.heartbeat_path, len(nodes), create=True)
    credentials.create(private_dir, ("plant", "mpc"))
    path = Path(private_dir) / "run.json"
    config.save(path)
    return path


def measure(repeats: int, count: int, warmup: int = 100, realtime: bool = True) -> dict:
    """One sender and one receiver process; every repeat sends `count` messages of each size."""
    from rt_target.runtime.run_config import make_private_dir

    private_dir = make_private_dir("rt-bench-")
    children = []
    try:
        config_path = _write_config(private_dir, realtime)
        counts = ["--repeats", str(repeats), "--count", str(count)]
        sub = _Child("sub", config_path, counts, Path(private_dir) / "sub.log")
        children.append(sub)
        pub = _Child("pub", config_path, [*counts, "--warmup", str(warmup)], Path(private_dir) / "pub.log")
        children.append(pub)
        ready = {child.role: child.wait_for("ready", 60.0) for child in children}
        t0_ns = time.monotonic_ns() + START_MARGIN_NS
        for child in children:
            child.send({"start_ns": t0_ns})
        seconds = repeats * len(SIZES) * (count + warmup) / 1000.0
        pub.wait_for("done", seconds * 3 + 30.0)
        sub.wait_for("done", 15.0)
        for child in children:
            child.process.wait(10)
        with np.load(Path(private_dir) / "mpc.npz") as received, np.load(Path(private_dir) / "plant.npz") as sent:
            rx = {k: received[k] for k in received.files}
            tx = {k: sent[k] for k in sent.files}
    finally:
        for child in children:
            child.stop()
        shutil.rmtree(private_dir, ignore_errors=True)
    return summarise(rx, tx, repeats, count, {c: r.get("realtime") for c, r in ready.items()})


def summarise(rx: dict, tx: dict, repeats: int, count: int, realtime: dict) -> dict:
    sizes_bytes = message_bytes()
    latency_us = (rx["received_ns"] - rx["sent_ns"]) / 1e3
    out = {"rate_hz": 1000, "messages_per_repeat": count, "sizes": {}, "realtime": realtime}
    for index, size in enumerate(SIZES):
        per_repeat = []
        for r in range(repeats):
            mask = (rx["kind"] == KINDS[size]) & (rx["tick"] // REPEAT_STRIDE == r)
            values = latency_us[mask]
            per_repeat.append({
                "received": int(mask.sum()),
                "p50": float(np.percentile(values, 50)) if values.size else None,
                "p99": float(np.percentile(values, 99)) if values.size else None,
                "max": float(values.max()) if values.size else None,
            })  # fmt: skip
        put_us = tx["put_ns"][(tx["size_index"] == index) & ~tx["warmup"]] / 1e3
        out["sizes"][size] = {
            "bytes": sizes_bytes[size],
            "one_way_us": {stat: spread_of(per_repeat, stat) for stat in ("p50", "p99", "max")},
            "lost": int(repeats * count - sum(p["received"] for p in per_repeat)),
            "sender_put_us_p50": float(np.median(put_us)) if put_us.size else None,
        }
    ticks = tx["timing_release_ns"].size
    lateness_us = (tx["timing_wake_ns"] - tx["timing_release_ns"]) / 1e3
    out["sender_release_latency_us"] = {"p50": float(np.median(lateness_us)), "p99": float(np.percentile(lateness_us, 99)),
                                        "ticks": int(ticks)}  # fmt: skip
    return out


def run(repeats: int, count: int, warmup: int = 100, progress=None) -> dict:
    if progress:
        progress(f"transport: {repeats} repeats x {count} messages of each size at 1 kHz between two processes")
    return measure(repeats, count, warmup)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="a child of the transport benchmark")
    parser.add_argument("--role", choices=("pub", "sub"), required=True)
    parser.add_argument("--config", required=True)
    parser.add_argument("--repeats", type=int, required=True)
    parser.add_argument("--count", type=int, required=True)
    parser.add_argument("--warmup", type=int, default=100)
    args = parser.parse_args(argv)
    if args.role == "pub":
        return publisher_main(args.config, args.repeats, args.count, args.warmup)
    return subscriber_main(args.config, args.repeats, args.count)


if __name__ == "__main__":
    sys.exit(main())
