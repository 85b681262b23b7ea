"""A node's record columns in a file mapping shared with the recorder: records without messages.

The plant writes every tick's row into its column arrays anyway. When those arrays live in
a file mapping that the recorder maps too, the recorder reads new rows straight from it,
and recording costs the plant's tick nothing: publishing the same rows as a batch over
zenoh every 50 ticks made that tick 200-350 us long (p50), and it was the tick of nearly
every plant overrun that no machine stall explained (docs/recording.md).

Layout: a 64-byte header (magic, steps the file holds, steps complete, steps whose task
rows are written), then each column of its layout (records.clock_columns) as one contiguous block of
all its steps. A step's task rows (state, measurement, ...) are written within the step,
its timing once it has ended: the plant's I/O process reads the former as soon as they are
there, the recorder whole steps. The writer stores a step's rows, then the count; x86-64
keeps stores in order, and between a tick's rows and the next count the writer sleeps, a
context switch, itself a barrier.
A node killed mid-run leaves the file behind: every step it completed is still read.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np


MAGIC = b"RTCOLS01"
_HEADER = struct.Struct("<8sqq")  # magic, steps held, steps complete
HEADER_BYTES = 64
_COMPLETE_OFFSET = 16
_ROWS_WRITTEN_OFFSET = 24
_ALIGN = 64


def layout(columns, n_steps: int) -> tuple[dict[str, int], int]:
    """(byte offset of each column, file size) for `n_steps` steps of `columns`."""
    offsets, offset = {}, HEADER_BYTES
    for name, dtype, shape in columns:
        offsets[name] = offset
        offset += -(-n_steps * int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize // _ALIGN) * _ALIGN
    return offsets, offset


class SharedColumns:
    """`columns` ((name, dtype, shape) each) for `n_steps` steps; `path` None keeps them in private memory."""

    def __init__(self, columns, n_steps: int, path: str | Path | None = None, create: bool = True):
        """`create` False: open the file a node created (the recorder), read-only."""
        self.spec = list(columns)
        offsets, size = layout(self.spec, n_steps)
        if path is None:
            self._buffer = np.zeros(size, dtype=np.uint8)
        elif create:
            _allocate(Path(path), size, n_steps)
            self._buffer = np.memmap(path, dtype=np.uint8, mode="r+", shape=(size,))
        else:
            _check_header(Path(path), n_steps)
            self._buffer = np.memmap(path, dtype=np.uint8, mode="r", shape=(size,))
        self.n_steps = n_steps
        self.columns = {name: np.ndarray((n_steps, *shape), dtype, self._buffer, offsets[name])
                        for name, dtype, shape in self.spec}  # fmt: skip
        self._complete = np.ndarray((1,), np.int64, self._buffer, _COMPLETE_OFFSET)
        self._rows_written = np.ndarray((1,), np.int64, self._buffer, _ROWS_WRITTEN_OFFSET)
        if path is None or create:
            self._complete[0] = self._rows_written[0] = 0
        self.taken = 0

    # The writer's side (the node).
    def mark_complete(self, steps: int) -> None:
        """Steps [0, steps) are written in full."""
        self._complete[0] = steps

    def mark_rows_written(self, steps: int) -> None:
        """The task rows of steps [0, steps) are written (their timing may not be yet)."""
        self._rows_written[0] = steps

    # The readers' side (the recorder, the plant's I/O process).
    @property
    def complete(self) -> int:
        return int(self._complete[0])

    @property
    def rows_written(self) -> int:
        return int(self._rows_written[0])

    def take(self, at_least: int = 1) -> dict[str, np.ndarray] | None:
        """The rows completed since the last take, with a `step` column (a copy), or None
        when fewer than `at_least` are new."""
        stop = min(self.complete, self.n_steps)
        if stop - self.taken < max(at_least, 1):
            return None
        start, self.taken = self.taken, stop
        rows = {"step": np.arange(start, stop, dtype=np.int64)}
        for name, column in self.columns.items():
            rows[name] = np.array(column[start:stop])
        return rows


def _allocate(path: Path, size: int, n_steps: int) -> None:
    """Create the file with its blocks reserved now: a full tmpfs then fails here, with a
    message, instead of killing the node with SIGBUS at the tick that first touches a page."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        try:
            os.posix_fallocate(fd, 0, size)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot reserve {size / 2**20:.0f} MiB for the record columns in "
                                     f"{path.parent} ({exc.strerror}); free space there or shorten the run") from None  # fmt: skip
        os.pwrite(fd, _HEADER.pack(MAGIC, n_steps, 0), 0)
    finally:
        os.close(fd)


def _check_header(path: Path, n_steps: int) -> None:
    with open(path, "rb") as f:
        head = f.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise ValueError(f"{path}: {len(head)} bytes, shorter than a record-columns header")
    magic, held, _ = _HEADER.unpack(head)
    if magic != MAGIC:
        raise ValueError(f"{path}: not a record-columns file (magic {magic!r}, expected {MAGIC!r})")
    if held != n_steps:
        raise ValueError(f"{path}: holds {held} steps, the run has {n_steps}")
