"""The choice behind the Foxglove channels, measured: three ways to write the aircraft's pose
as foxglove.FrameTransform, each timed per message in the same process, and what Rerun's
MCAP import then shows of each.

    python tools/foxglove_bench.py [--messages 20000]

  json      hand-written JSON of Foxglove's FrameTransform (a %-template, as the other
            channels are), through mcap's Writer
  protobuf  foxglove-sdk's message classes encode, mcap's Writer writes (what the recorder does)
  sdk       foxglove-sdk's own MCAP writer (its channel's log())

For each: microseconds per message (encode and write, zstd chunks of 64 KiB as the
recorder's), and the Rerun components its import made of /foxglove/tf (`rerun mcap
convert`, then `rerun rrd print`): Transform3D:* where Rerun understood it, McapMessage:data
where it kept the bytes as an opaque blob.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

CHUNK = 64 * 1024
_JSON = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"ned","child_frame_id":"aircraft",'
         '"translation":{"x":%r,"y":%r,"z":0.0},"rotation":{"x":0.0,"y":0.0,"z":%r,"w":%r}}')  # fmt: skip


def _pose(i: int) -> tuple[int, float, float, float, float]:
    return 1_000_000_000 + i * 10_000_000, 180.0 * i * 0.01, 0.3 * i, 0.01 * (i % 50), 0.9999


def write_json(path: Path, n: int) -> float:
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=CHUNK, compression=CompressionType.ZSTD)
        w.start()
        schema = w.register_schema("foxglove.FrameTransform", "jsonschema", b'{"type":"object"}')
        channel = w.register_channel("/foxglove/tf", "json", schema)
        t = time.perf_counter()
        for i in range(n):
            ns, x, y, qz, qw = _pose(i)
            w.add_message(channel, ns, (_JSON % (ns // 10**9, ns % 10**9, x, y, qz, qw)).encode(), ns)
        dt = time.perf_counter() - t
        w.finish()
    return dt / n


def write_protobuf(path: Path, n: int) -> float:
    import foxglove.messages as m

    with open(path, "wb") as f:
        w = Writer(f, chunk_size=CHUNK, compression=CompressionType.ZSTD)
        w.start()
        s = m.FrameTransform.get_schema()
        channel = w.register_channel("/foxglove/tf", "protobuf", w.register_schema(s.name, s.encoding, bytes(s.data)))
        t = time.perf_counter()
        for i in range(n):
            ns, x, y, qz, qw = _pose(i)
            message = m.FrameTransform(timestamp=m.Timestamp(ns // 10**9, ns % 10**9), parent_frame_id="ned",
                                       child_frame_id="aircraft", translation=m.Vector3(x=x, y=y, z=0.0),
                                       rotation=m.Quaternion(x=0.0, y=0.0, z=qz, w=qw))  # fmt: skip
            w.add_message(channel, ns, message.encode(), ns)
        dt = time.perf_counter() - t
        w.finish()
    return dt / n


def write_sdk(path: Path, n: int) -> float:
    import foxglove
    import foxglove.messages as m
    from foxglove.channels import FrameTransformChannel

    writer = foxglove.open_mcap(str(path), allow_overwrite=True)
    channel = FrameTransformChannel("/foxglove/tf")
    t = time.perf_counter()
    for i in range(n):
        ns, x, y, qz, qw = _pose(i)
        channel.log(m.FrameTransform(timestamp=m.Timestamp(ns // 10**9, ns % 10**9), parent_frame_id="ned",
                                     child_frame_id="aircraft", translation=m.Vector3(x=x, y=y, z=0.0),
                                     rotation=m.Quaternion(x=0.0, y=0.0, z=qz, w=qw)), log_time=ns)  # fmt: skip
    dt = time.perf_counter() - t
    writer.close()
    return dt / n


def rerun_components(path: Path) -> list[str]:
    rerun = Path(sys.executable).with_name("rerun")
    rrd = path.with_suffix(".rrd")
    subprocess.run([str(rerun), "mcap", "convert", str(path), "-o", str(rrd)], check=True, capture_output=True)
    printed = subprocess.run([str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True).stdout
    found = set()
    for line in printed.splitlines():
        if line.startswith("Chunk(") and "/foxglove/tf" in line:
            found.update(c for c in re.findall(r"(\w+:\w+)", line.split("data columns:")[-1])
                         if not c.startswith(("McapChannel", "McapSchema")))  # fmt: skip
    return sorted(found)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=20000, help="poses written each way (default 20000)")
    args = parser.parse_args(argv)
    ways = {"json": write_json, "protobuf": write_protobuf, "sdk": write_sdk}
    print(f"{'way':<10}{'us/message':>12}  what Rerun's import shows of /foxglove/tf")
    with tempfile.TemporaryDirectory() as tmp:
        for name, write in ways.items():
            path = Path(tmp) / f"{name}.mcap"
            best = min(write(path, args.messages) for _ in range(3))
            print(f"{name:<10}{best * 1e6:>12.2f}  {', '.join(rerun_components(path)) or 'nothing'}")
    print("(the quickest of 3 passes each)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
