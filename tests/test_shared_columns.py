"""The plant's record columns shared with the recorder: what is marked complete is read, once, in order."""

import errno
import os

import numpy as np
import pytest

from plant_node.task import PlantTask
from rt_target.runtime import shared_columns
from rt_target.runtime.records import clock_columns
from rt_target.runtime.shared_columns import SharedColumns, layout

PLANT = clock_columns(PlantTask)


def fill(columns: dict, start: int, stop: int) -> None:
    for name, column in columns.items():
        steps = np.arange(start, stop)
        column[start:stop] = steps.reshape((-1,) + (1,) * (column.ndim - 1)) % (2 if column.dtype == bool else 100)


def test_the_reader_takes_each_completed_step_once_and_in_order(tmp_path):
    path = tmp_path / "plant.columns"
    writer = SharedColumns(PLANT, 1000, path)
    reader = SharedColumns(PLANT, 1000, path, create=False)
    assert reader.take() is None
    taken, written = [], 0
    for stop in (3, 3, 40, 41, 1000):
        fill(writer.columns, written, stop)
        writer.mark_complete(written := stop)
        if (rows := reader.take()) is not None:
            taken.append(rows)
    steps = np.concatenate([t["step"] for t in taken])
    assert np.array_equal(steps, np.arange(1000))
    for name, _, shape in PLANT:
        got = np.concatenate([t[name] for t in taken])
        assert got.shape == (1000, *shape)
        assert np.array_equal(got, writer.columns[name]), name
    assert writer.columns["state"][999, 5] == 99 and writer.columns["mpc_applied"][999]


def test_take_waits_for_enough_new_steps_and_copies_them(tmp_path):
    path = tmp_path / "plant.columns"
    writer = SharedColumns(PLANT, 100, path)
    reader = SharedColumns(PLANT, 100, path, create=False)
    writer.mark_complete(10)
    assert reader.take(at_least=50) is None
    writer.columns["state"][:60] = 7.0
    writer.mark_complete(60)
    rows = reader.take(at_least=50)
    assert list(rows["step"][[0, -1]]) == [0, 59]
    writer.columns["state"][:60] = -1.0  # the taken rows are the recorder's own
    assert rows["state"][0, 0] == 7.0


def test_private_columns_need_no_file():
    columns = SharedColumns(PLANT, 10)
    columns.columns["end_ns"][:] = 5
    columns.mark_complete(10)
    assert columns.take()["end_ns"].tolist() == [5] * 10


def test_each_column_starts_on_a_cache_line_and_the_file_has_the_layout_size(tmp_path):
    offsets, size = layout(PLANT, 1001)
    assert all(offset % 64 == 0 for offset in offsets.values())
    SharedColumns(PLANT, 1001, tmp_path / "p")
    assert os.path.getsize(tmp_path / "p") == size


def test_a_file_of_another_kind_or_length_is_refused_by_name(tmp_path):
    (tmp_path / "junk").write_bytes(b"not columns at all, but long enough to hold a header")
    with pytest.raises(ValueError, match="junk: not a record-columns file"):
        SharedColumns(PLANT, 10, tmp_path / "junk", create=False)
    SharedColumns(PLANT, 10, tmp_path / "p")
    with pytest.raises(ValueError, match="holds 10 steps, the run has 20"):
        SharedColumns(PLANT, 20, tmp_path / "p", create=False)


def test_no_room_for_the_columns_is_one_clear_error_before_the_run(tmp_path, monkeypatch):
    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(shared_columns.os, "posix_fallocate", full)
    with pytest.raises(OSError, match=r"cannot reserve \d+ MiB for the record columns in .*No space left"):
        SharedColumns(PLANT, 2_000_000, tmp_path / "p")


def test_rows_written_and_steps_complete_are_two_counts_both_readers_see(tmp_path):
    # The plant's I/O process sends a tick's sample once its rows are written, within the tick; the
    # recorder takes a tick once its timing is written too, at the start of the next.
    path = tmp_path / "plant.columns"
    writer = SharedColumns(PLANT, 100, path)
    reader = SharedColumns(PLANT, 100, path, create=False)
    assert (reader.rows_written, reader.complete) == (0, 0)
    writer.mark_rows_written(11)
    writer.mark_complete(10)
    assert (reader.rows_written, reader.complete) == (11, 10)
    assert len(reader.take()["step"]) == 10  # whole steps only
