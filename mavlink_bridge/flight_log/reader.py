"""`open_flight_log`: read a flight log, complete or truncated (writer killed before finish).

The stock seeking reader needs the summary at the end of the file; a killed writer leaves none.
This reader streams the records from the start (like `NonSeekingReader(log_time_order=False)`)
and stops at the first incomplete record, so every complete chunk is recovered. Messages come
in file order, which is the order the writer logged them.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from ..errors import FlightLogError
from . import topics

# A torn file fails in many ways: mcap's EndOfFile/McapError, zstandard's ZstdError, a CRC
# mismatch, struct.error or UnicodeDecodeError in a half-written record. All mean "stop here".
_TRUNCATION_ERRORS: tuple[type[Exception], ...] = (McapError, Exception)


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
    complete: bool
    error: str  # why reading stopped early ("" when complete)
    bytes_read: int  # up to the end of the last complete record
    file_size: int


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
    """A flight log opened for reading. `truncated` and `recovery_message` say how much of a
    damaged file could be read; `messages()` iterates (again, from the file) in logged order."""

    def __init__(self, path: Path) -> None:
        self.path = path
        scan = _scan(path)
        self.channels = scan.channels
        self.counts = scan.counts
        self.metadata = scan.metadata
        self.attachments = scan.attachments
        self.truncated = not scan.complete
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
    def recovery_message(self) -> str:
        if not self.truncated:
            return f"{self.path}: complete, {self.message_count} messages, {self.duration_s:.3f} s"
        lost = self.file_size - self.bytes_read
        return (
            f"{self.path}: TRUNCATED (the writer did not finish: killed, crashed or still "
            f"running). Recovered {self.message_count} messages over {self.duration_s:.3f} s "
            f"from every complete chunk; the last {lost} of {self.file_size} bytes could not "
            f"be read ({self.error})"
        )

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


def _records(stream: IO[bytes]) -> Iterator[tuple[Any, int]]:
    """(record, bytes consumed so far) until the footer or the first unreadable record."""
    reader = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 31)
    for record in reader.records:
        yield record, stream.tell()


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
    ...) in file order, up to the end or the first unreadable record (a truncated file):
    what a tool needs to copy a log record by record."""
    with _open(Path(path)) as stream:
        try:
            for record, _ in _records(stream):
                yield record
        except _TRUNCATION_ERRORS:
            return


def _iter_messages(path: Path) -> Iterator[tuple[Message, ChannelInfo]]:
    scan = _Scan()
    with _open(path) as stream:
        try:
            for record, _ in _records(stream):
                if _register(scan, record):
                    continue
                if isinstance(record, Message):
                    channel = scan.channels.get(record.channel_id)
                    if channel is not None:
                        yield record, channel
        except _TRUNCATION_ERRORS:
            return


def _scan(path: Path) -> ScanResult:
    scan = _Scan()
    counts: Counter[str] = Counter()
    first: int | None = None
    last: int | None = None
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    footer_seen = False
    error = ""
    bytes_read = 0
    with _open(path) as stream:
        file_size = stream.seek(0, 2)
        stream.seek(0)
        try:
            for record, position in _records(stream):
                bytes_read = position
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
                elif isinstance(record, Footer):
                    footer_seen = True
        except _TRUNCATION_ERRORS as exc:
            error = _describe(exc)
    complete = footer_seen and not error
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
    )


def _describe(exc: Exception) -> str:
    if isinstance(exc, EndOfFile | struct.error):
        return "the file ends inside a record"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def open_flight_log(path: str | Path) -> FlightLog:
    """Open a flight log for reading (complete or truncated). Raises FlightLogError if the file
    cannot be opened or is not MCAP at all."""
    return FlightLog(Path(path))
