"""The tasks' per-step record columns, and the batches a task's node publishes of them.

A node keeps its per-step data in column arrays anyway. Every task but the clock task
publishes the new slice of each of its columns (`TASK_COLUMNS`: its timing, whether its
trigger was missing, how many outputs it published, its CPU time and preemptions; then the
spans of its timed phases, `task_columns`) every few steps, back to back, as raw
bytes: one memory copy per column, a few microseconds a batch. The clock task does not
publish: its columns (its own rows, `record_columns` of its class, and its timing) are a
file mapping the recorder reads (shared_columns.py), because even a batch every 50 ticks
cost that tick hundreds of microseconds in zenoh. The recorder rebuilds the columns and
writes one MCAP message per step; what a task's outputs were it records from the outputs
themselves.

Batch layout: i64 first step, u32 steps, then every column of the layout in order, each
`steps` values of its dtype and shape, little-endian. The key expression it comes on says
whose it is.
"""

from __future__ import annotations

import struct

import numpy as np

TIMING_COLUMNS = [("release_ns", "<i8", ()), ("wake_ns", "<i8", ()), ("start_ns", "<i8", ()), ("end_ns", "<i8", ())]
# Where a step's wall time went (rt_target.runtime.loop.ACCOUNTING): its thread's CPU time from
# wake-up to end, and how often something outranked it (an execution profile's preemptions).
ACCOUNT_COLUMNS = [("cpu_ns", "<i8", ()), ("involuntary_switches", "<i4", ())]
TASK_COLUMNS = [("ran", "?", ()), *TIMING_COLUMNS, ("trigger_missing", "?", ()), ("published", "<i4", ()),
                *ACCOUNT_COLUMNS]
_HEADER = struct.Struct("<qI")


def clock_columns(clock_cls) -> list:
    """The clock task's shared columns: its own rows, then its timing and accounting."""
    return [*clock_cls.record_columns, *TIMING_COLUMNS, *ACCOUNT_COLUMNS]


def task_columns(phases=()) -> list:
    """A task's batch layout: TASK_COLUMNS, then the first start, last end and total time
    (ns) of each of its timed phases per step (rt_target.runtime.phase_timer)."""
    return [*TASK_COLUMNS, *((f"phase_{phase}_{what}", "<i8", ()) for phase in phases
                             for what in ("start_ns", "end_ns", "total_ns"))]  # fmt: skip


def encode_batch(first_step: int, columns: list[np.ndarray], layout=TASK_COLUMNS) -> bytes:
    """`columns`: the slices of the node's columns, in `layout` order."""
    n = columns[0].shape[0]
    parts = [_HEADER.pack(first_step, n)]
    for (name, dtype, shape), column in zip(layout, columns, strict=True):
        if column.shape != (n, *shape):
            raise ValueError(f"column {name}: shape {column.shape}, expected {(n, *shape)}")
        parts.append(np.ascontiguousarray(column, dtype=dtype).tobytes())
    return b"".join(parts)


def decode_batch(payload: bytes, layout=TASK_COLUMNS) -> dict[str, np.ndarray]:
    """The columns of a batch, with a `step` column; ValueError for one that does not fit."""
    first, n = _HEADER.unpack_from(payload)
    columns = {"step": np.arange(first, first + n, dtype=np.int64)}
    offset = _HEADER.size
    for name, dtype, shape in layout:
        dt = np.dtype(dtype)
        count = n * int(np.prod(shape, dtype=np.int64))
        columns[name] = np.frombuffer(payload, dtype=dt, count=count, offset=offset).reshape((n, *shape))
        offset += count * dt.itemsize
    if offset != len(payload):
        raise ValueError(f"record batch: {len(payload) - offset} bytes left over")
    return columns


class BatchPublisher:
    """Publishes the steps [published, upto) of a node's columns every `every` steps."""

    def __init__(self, publisher, columns, every: int, key: bytes, layout=TASK_COLUMNS):
        """`columns(start, stop)` returns the node's column slices of steps [start, stop);
        `key`: the node's message key."""
        self._publisher, self._columns, self.every, self.key, self.layout = publisher, columns, every, key, layout
        self.published = 0

    def maybe_publish(self, upto: int) -> None:
        if upto - self.published >= self.every:
            self.publish(upto)

    def publish(self, upto: int) -> None:
        if upto <= self.published or self._publisher is None:
            return
        from rt_target.transport.wire import encode_record

        payload = encode_batch(self.published, self._columns(self.published, upto), self.layout)
        self._publisher.put(encode_record(upto, payload, self.key))
        self.published = upto
