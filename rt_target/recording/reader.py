"""Reading a run.mcap back, whole or truncated, with nothing but the mcap library and json.

A file closed normally has a summary and an index; one whose writer was killed has
neither. `read_recording` tries the indexed reader first and falls back to streaming
the file record by record, which yields every complete chunk of a truncated file. Only
regular files are read (a FIFO would block forever), and a file's tail of zero bytes (a
preallocated or sparse file whose writer died) ends the stream where the data end: MCAP
has no record of opcode 0, and stepping through zeros nine bytes at a time takes hours on
a large file.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


class RecordingError(ValueError):
    """A file that is not a readable MCAP recording; the message says why."""


@dataclass
class RecordedMessage:
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: dict


@dataclass
class Recording:
    path: Path
    truncated: bool
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[str, dict] = field(default_factory=dict)  # schema name -> JSON schema
    channel_schemas: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    views: dict[str, int] = field(default_factory=dict)  # topic -> messages, of the Foxglove views


def iter_messages(path: str | Path, recording: Recording | None = None) -> Iterator[RecordedMessage]:
    """Every message of the JSON channels in file order, decoded. Fills `recording` as it
    goes; the views in Foxglove's types (/foxglove/..., protobuf, made from the JSON
    channels) are counted in `recording.views`, not decoded."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a regular file (a recording is a run's run.mcap)")
    rec = recording if recording is not None else Recording(path, truncated=False)
    with open(path, "rb") as f:
        magic = f.read(8)
        if magic != b"\x89MCAP0\r\n":
            raise RecordingError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        f.seek(0)
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError, OSError):  # no footer or summary: truncated
            summary = None
        if summary is not None:
            try:
                for meta in reader.iter_metadata():
                    rec.metadata[meta.name] = dict(meta.metadata)
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    if (decoded := _decode(rec, schema, channel, message)) is not None:
                        yield decoded
            except (McapError, ValueError, EOFError, OSError) as exc:  # a damaged chunk: its bytes do not decompress
                if isinstance(exc, RecordingError):
                    raise
                raise RecordingError(f"{path}: damaged MCAP data ({type(exc).__name__}: {exc})") from None
            return
    rec.truncated = True
    yield from _stream(path, rec)


class Bounded(io.RawIOBase):
    """A file read up to `end` bytes only."""

    def __init__(self, f, end: int):
        self._f, self._left = f, end

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self._f.readinto(memoryview(buffer)[: max(0, min(len(buffer), self._left))])
        self._left -= n
        return n


def _last_extent_end(fd: int) -> int:
    """The end of a file's last data extent (its size where holes cannot be told apart)."""
    size = os.fstat(fd).st_size
    last = position = 0
    try:
        while True:
            position = os.lseek(fd, os.lseek(fd, position, os.SEEK_DATA), os.SEEK_HOLE)
            last = position
    except OSError:  # ENXIO: no data past `position`
        pass
    return last if last else size


def data_end(f) -> int:
    """Where a file's data end: past its last non-zero byte. Holes of a sparse file are
    skipped without reading them; a written zero tail is read backwards in 1 MiB blocks."""
    end = _last_extent_end(f.fileno())
    block = 1 << 20
    while end > 0:
        start = max(0, end - block)
        f.seek(start)
        chunk = f.read(end - start).rstrip(b"\0")
        if chunk:
            end = start + len(chunk)
            break
        end = start
    f.seek(0)
    return end


def _stream(path: Path, rec: Recording) -> Iterator[RecordedMessage]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb", buffering=0) as raw:
        f = io.BufferedReader(Bounded(raw, data_end(raw)))
        records = StreamReader(f, skip_magic=False, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, ValueError, EOFError, OSError, Exception):  # the cut-off tail
                return
            if isinstance(record, Metadata):
                rec.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is not None and (decoded := _decode(rec, schemas.get(channel.schema_id), channel, record)):
                    yield decoded


VIEW_PREFIX = "/foxglove/"


def _decode(rec: Recording, schema, channel, message) -> RecordedMessage | None:
    if channel.topic.startswith(VIEW_PREFIX) and channel.message_encoding != "json":
        rec.views[channel.topic] = rec.views.get(channel.topic, 0) + 1
        return None
    if schema is not None and schema.name not in rec.schemas:
        rec.schemas[schema.name] = json.loads(schema.data) if schema.encoding == "jsonschema" else {}
    if schema is not None:
        rec.channel_schemas[channel.topic] = schema.name
    if channel.message_encoding != "json":
        raise RecordingError(f"{rec.path}: channel {channel.topic} has encoding {channel.message_encoding!r}, not json")
    try:
        data = json.loads(message.data)
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{rec.path}: a message on {channel.topic} is not valid JSON ({exc})") from None
    return RecordedMessage(channel.topic, message.log_time, message.publish_time, message.sequence, data)


def read_recording(path: str | Path) -> tuple[Recording, dict[str, list[RecordedMessage]]]:
    """(file facts, messages by topic in file order)."""
    rec = Recording(Path(path), truncated=False)
    by_topic: dict[str, list[RecordedMessage]] = {}
    for message in iter_messages(path, rec):
        by_topic.setdefault(message.topic, []).append(message)
    if not by_topic and rec.truncated:
        raise RecordingError(f"{path}: no complete chunk could be read (the file is cut off before its first one)")
    return rec, by_topic
