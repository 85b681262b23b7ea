"""The nodes' per-step record columns, and the batches the MPC and the DMDc publish of them.

A node keeps its per-step data in column arrays anyway (`COLUMNS`). The MPC and the DMDc
publish the new slice of each column every few steps, back to back, as raw bytes: one
memory copy per column, a few microseconds a batch. The plant does not publish: its
columns are a file mapping the recorder reads (shared_columns.py), because even a batch
every 50 ticks cost that tick hundreds of microseconds in zenoh. The recorder rebuilds
the columns and writes one MCAP message per step.

Batch layout: u8 node code, i64 first step, u32 steps, then every column of the node's
schema in order, each `steps` values of its dtype and shape, little-endian.
"""

from __future__ import annotations

import struct

import numpy as np

TIMING_COLUMNS = [("release_ns", "<i8", ()), ("wake_ns", "<i8", ()), ("start_ns", "<i8", ()), ("end_ns", "<i8", ())]

COLUMNS = {
    "plant": [("phase", "i1", ()), ("mpc_applied", "?", ()), ("state", "<f8", (16,)), ("measurement", "<f8", (6,)),
              ("command", "<f8", (2,)), ("reference", "<f8", (2,)), *TIMING_COLUMNS],
    "mpc": [("ran", "?", ()), *TIMING_COLUMNS, ("has_command", "?", ()), ("command", "<f8", (2,)),
            ("fallback", "?", ()), ("sample_missing", "?", ())],
    "dmdc": [("ran", "?", ()), *TIMING_COLUMNS, ("frames", "<i8", ()), ("published", "?", ())],
}  # fmt: skip
NODE_CODES = {"plant": 1, "mpc": 2, "dmdc": 3}
_HEADER = struct.Struct("<BqI")


def encode_batch(node: str, first_step: int, columns: list[np.ndarray]) -> bytes:
    """`columns`: the slices of the node's columns, in `COLUMNS[node]` order."""
    n = columns[0].shape[0]
    parts = [_HEADER.pack(NODE_CODES[node], first_step, n)]
    for (name, dtype, shape), column in zip(COLUMNS[node], columns, strict=True):
        if column.shape != (n, *shape):
            raise ValueError(f"{node} column {name}: shape {column.shape}, expected {(n, *shape)}")
        parts.append(np.ascontiguousarray(column, dtype=dtype).tobytes())
    return b"".join(parts)


def decode_batch(payload: bytes) -> tuple[str, dict[str, np.ndarray]]:
    """(node, columns) with a `step` column (the plant's steps are its ticks)."""
    code, first, n = _HEADER.unpack_from(payload)
    node = next((k for k, v in NODE_CODES.items() if v == code), None)
    if node is None:
        raise ValueError(f"record batch of unknown node code {code}")
    columns = {"step": np.arange(first, first + n, dtype=np.int64)}
    offset = _HEADER.size
    for name, dtype, shape in COLUMNS[node]:
        dt = np.dtype(dtype)
        count = n * int(np.prod(shape, dtype=np.int64))
        columns[name] = np.frombuffer(payload, dtype=dt, count=count, offset=offset).reshape((n, *shape))
        offset += count * dt.itemsize
    if offset != len(payload):
        raise ValueError(f"{node} record batch: {len(payload) - offset} bytes left over")
    return node, columns


class BatchPublisher:
    """Publishes the steps [published, upto) of a node's columns every `every` steps."""

    def __init__(self, node: str, publisher, columns, every: int, key: bytes):
        """`columns(start, stop)` returns the node's column slices of steps [start, stop);
        `key`: the node's message key."""
        self.node, self._publisher, self._columns, self.every, self.key = node, publisher, columns, every, key
        self.published = 0

    def maybe_publish(self, upto: int) -> None:
        if upto - self.published >= self.every:
            self.publish(upto)

    def publish(self, upto: int) -> None:
        if upto <= self.published or self._publisher is None:
            return
        from rt_target.transport.wire import encode_record

        payload = encode_batch(self.node, self.published, self._columns(self.published, upto))
        self._publisher.put(encode_record(upto, payload, self.key))
        self.published = upto
