"""`open_flight_log`: read a flight log, complete, truncated (writer killed before finish, or
its disk full) or corrupted (a damaged chunk).

The stock seeking reader needs the summary at the end of the file; a killed writer leaves none.
This reader walks the records from the start (`record_walk.walk_records`: mcap's own record
classes, one record at a time), so every complete chunk of a truncated file is recovered, and
a damaged chunk is stepped over (by its length, or with the summary's chunk index) and
reported (`corrupted`: which chunk, its time range, how many messages) while the rest is read.
Messages come in file order, which is the order the writer logged them.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema

from ..errors import FlightLogError
from . import topics
from .record_walk import CorruptChunk, walk_records
from .write_failure import utc_text


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    message_encoding: str
    schema_name: str  # "" for schema-less (raw) channels
    schema: dict[str, Any] | None  # parsed JSON Schema, None if schema-less
    metadata: dict[str, str]


@dataclass(frozen=True)
class LogMessage:
    """One logged message: its channel, times [ns since the Unix epoch] and exact data."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    channel: ChannelInfo

    def json(self) -> Any:
        """The decoded JSON record (decoded MAVLink and application channels)."""
        if self.channel.message_encoding != topics.JSON_MESSAGE_ENCODING:
            raise FlightLogError(f"channel {self.topic} holds binary data, not JSON")
        return json.loads(self.data)


@dataclass(frozen=True)
class ScanResult:
    """Everything but the messages, from one pass over the file."""

    channels: dict[int, ChannelInfo]
    counts: Counter[str]  # messages per topic
    first_ns: int | None
    last_ns: int | None
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    complete: bool  # read to the footer
    error: str  # why reading stopped early ("" when complete)
    bytes_read: int  # up to the end of the last complete record
    file_size: int
    corrupted: tuple[CorruptChunk, ...]  # damaged chunks stepped over


@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)


def _channel_info(record: Channel, schemas: dict[int, Schema]) -> ChannelInfo:
    schema = schemas.get(record.schema_id) if record.schema_id else None
    parsed: dict[str, Any] | None = None
    if schema is not None and schema.encoding == topics.JSON_SCHEMA_ENCODING:
        try:
            parsed = json.loads(schema.data)
        except ValueError:
            parsed = None
    return ChannelInfo(
        id=record.id,
        topic=record.topic,
        message_encoding=record.message_encoding,
        schema_name=schema.name if schema is not None else "",
        schema=parsed,
        metadata=dict(record.metadata),
    )


class FlightLog:
    """A flight log opened for reading. `truncated` (the file ends early), `corrupted` (damaged
    chunks stepped over) and `recovery_message` say how much of a damaged file could be read;
    `messages()` iterates (again, from the file) in logged order."""

    def __init__(self, path: Path) -> None:
        self.path = path
        scan = _scan(path)
        self.channels = scan.channels
        self.counts = scan.counts
        self.metadata = scan.metadata
        self.attachments = scan.attachments
        self.truncated = not scan.complete
        self.corrupted = scan.corrupted
        self.first_time_ns = scan.first_ns
        self.last_time_ns = scan.last_ns
        self.bytes_read = scan.bytes_read
        self.file_size = scan.file_size
        self.error = scan.error
        self.message_count = sum(scan.counts.values())

    @property
    def duration_s(self) -> float:
        if self.first_time_ns is None or self.last_time_ns is None:
            return 0.0
        return (self.last_time_ns - self.first_time_ns) / 1e9

    @property
    def damaged(self) -> bool:
        """Truncated or corrupted: some of what was logged could not be read."""
        return self.truncated or bool(self.corrupted)

    @property
    def messages_lost(self) -> int | None:
        """Messages in the corrupted chunks (None if a damaged stretch had no index to say)."""
        counts = [c.messages_lost for c in self.corrupted]
        return None if None in counts else sum(c or 0 for c in counts)

    @property
    def recovery_message(self) -> str:
        if not self.damaged:
            return f"{self.path}: complete, {self.message_count} messages, {self.duration_s:.3f} s"
        parts: list[str] = []
        if self.corrupted:
            lost = self.messages_lost
            parts.append(
                f"{self.path}: CORRUPTED: {len(self.corrupted)} damaged chunk(s) skipped, "
                f"{'an unknown number of' if lost is None else lost} messages lost: "
                + "; ".join(c.describe() for c in self.corrupted)
                + f". Read on past the damage: recovered {self.message_count} messages over "
                f"{self.duration_s:.3f} s"
            )
        if self.truncated:
            lost_bytes = self.file_size - self.bytes_read
            parts.append(
                f"{self.path}: TRUNCATED (the writer did not finish: killed, crashed, its disk "
                f"full or still running). Recovered {self.message_count} messages over "
                f"{self.duration_s:.3f} s from every complete chunk, the last at "
                f"{_seconds(self.last_time_ns)}; the last {lost_bytes} of {self.file_size} "
                f"bytes could not be read ({self.error})"
            )
        return "\n".join(parts)

    def topics(self) -> list[str]:
        return sorted({c.topic for c in self.channels.values()})

    def messages(
        self,
        topics_: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[LogMessage]:
        """Messages in logged (file) order, optionally only some topics and log_time in
        [start_ns, end_ns]. Stops quietly at the end of the readable part of the file."""
        wanted = set(topics_) if topics_ is not None else None
        for msg, channel in _iter_messages(self.path):
            if wanted is not None and channel.topic not in wanted:
                continue
            if start_ns is not None and msg.log_time < start_ns:
                continue
            if end_ns is not None and msg.log_time > end_ns:
                continue
            yield LogMessage(
                topic=channel.topic,
                log_time_ns=msg.log_time,
                publish_time_ns=msg.publish_time,
                sequence=msg.sequence,
                data=bytes(msg.data),
                channel=channel,
            )


def _open(path: Path) -> IO[bytes]:
    try:
        return open(path, "rb")
    except OSError as exc:
        raise FlightLogError(f"cannot open flight log {path}: {exc.strerror}") from exc


def _seconds(t_ns: int | None) -> str:
    return "n/a" if t_ns is None else utc_text(t_ns)


def _file_size(stream: IO[bytes]) -> int:
    size = stream.seek(0, 2)
    stream.seek(0)
    return size


def _register(scan: _Scan, record: Any) -> bool:
    """Keep a schema or channel record in `scan`; True if `record` was one."""
    if isinstance(record, Schema):
        scan.schemas[record.id] = record
    elif isinstance(record, Channel):
        scan.channels[record.id] = _channel_info(record, scan.schemas)
    else:
        return False
    return True


def iter_records(path: str | Path) -> Iterator[Any]:
    """Every MCAP record of the file (Header, Schema, Channel, Message, Attachment, Metadata,
    ...) in file order, up to the end or where a truncated file ends, stepping over damaged
    chunks: what a tool needs to copy a log record by record."""
    with _open(Path(path)) as stream:
        records, _ = walk_records(stream, _file_size(stream))
        yield from records


def _iter_messages(path: Path) -> Iterator[tuple[Message, ChannelInfo]]:
    scan = _Scan()
    with _open(path) as stream:
        records, _ = walk_records(stream, _file_size(stream))
        for record in records:
            if _register(scan, record):
                continue
            if isinstance(record, Message):
                channel = scan.channels.get(record.channel_id)
                if channel is not None:
                    yield record, channel


def _scan(path: Path) -> ScanResult:
    scan = _Scan()
    counts: Counter[str] = Counter()
    first: int | None = None
    last: int | None = None
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    with _open(path) as stream:
        file_size = _file_size(stream)
        records, walk = walk_records(stream, file_size)
        for record in records:
            if _register(scan, record):
                continue
            if isinstance(record, Message):
                channel = scan.channels.get(record.channel_id)
                if channel is not None:
                    counts[channel.topic] += 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = record.log_time if last is None else max(last, record.log_time)
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                attachments[record.name] = bytes(record.data)
    end = walk.end
    complete, error, bytes_read = end.complete, end.error, end.bytes_read
    if bytes_read == 0 and not complete:
        raise FlightLogError(f"{path} is not a flight log (MCAP): {error or 'empty file'}")
    return ScanResult(
        channels=scan.channels,
        counts=counts,
        first_ns=first,
        last_ns=last,
        metadata=metadata,
        attachments=attachments,
        complete=complete,
        error=error,
        bytes_read=bytes_read,
        file_size=file_size,
        corrupted=tuple(walk.damage),
    )


def open_flight_log(path: str | Path) -> FlightLog:
    """Open a flight log for reading (complete or truncated). Raises FlightLogError if the file
    cannot be opened or is not MCAP at all."""
    return FlightLog(Path(path))
