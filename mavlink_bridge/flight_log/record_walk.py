"""`walk_records`: every readable MCAP record of a file, stepping over damaged chunks.

MCAP frames each record as opcode (1 byte) + length (8 bytes) + body, and a finished file
ends with a summary whose chunk indexes give each chunk's offset, length and time range
(`mcap.records.ChunkIndex`). So one damaged chunk (a flipped byte: a CRC mismatch or a
zstd error) need not cost the rest of the file:

- the walk parses one record at a time with mcap's own `StreamReader` (CRCs validated);
- a record that does not parse is stepped over: by its own length when that is believable
  (it ends inside the file and the next record starts with a known opcode), else to the next
  chunk the summary's index knows; the damage is reported as a `CorruptChunk` (which chunk,
  its time range from the index, how many messages it held, from its message indexes);
- the walk ends at the footer, or where the file ends inside a record (truncated: the writer
  was killed), or at damage it cannot step over (no index to say where to go on).
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import MAGIC_SIZE, breakup_chunk, read_magic
from mcap.summary import Summary

from .write_failure import utc_text

_FRAME = struct.Struct("<BQ")  # opcode, body length
_OPCODES = frozenset(int(op) for op in Opcode)
_RECORDS: dict[int, type[McapRecord]] = {
    Opcode.ATTACHMENT: Attachment,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.CHANNEL: Channel,
    Opcode.CHUNK: Chunk,
    Opcode.CHUNK_INDEX: ChunkIndex,
    Opcode.DATA_END: DataEnd,
    Opcode.FOOTER: Footer,
    Opcode.HEADER: Header,
    Opcode.MESSAGE_INDEX: MessageIndex,
    Opcode.METADATA: Metadata,
    Opcode.METADATA_INDEX: MetadataIndex,
    Opcode.SCHEMA: Schema,
    Opcode.STATISTICS: Statistics,
    Opcode.SUMMARY_OFFSET: SummaryOffset,
}


@dataclass(frozen=True)
class CorruptChunk:
    """A damaged stretch of the file that was stepped over."""

    number: int | None  # the chunk's place in the file (0-based), None if not a known chunk
    offset: int  # where the damaged record starts [bytes]
    length: int  # bytes stepped over
    start_ns: int | None  # the chunk's message time range (from the index), if known
    end_ns: int | None
    messages_lost: int | None  # from the chunk's message indexes (None: unknown)
    error: str

    def describe(self) -> str:
        what = f"chunk {self.number}" if self.number is not None else "a record"
        span = ""
        if self.start_ns is not None and self.end_ns is not None:
            span = f", logged {utc_text(self.start_ns)} .. {utc_text(self.end_ns)}"
        lost = "an unknown number of" if self.messages_lost is None else str(self.messages_lost)
        return (
            f"{what} at byte {self.offset} ({self.length} bytes{span}): {lost} messages "
            f"lost ({self.error})"
        )


@dataclass(frozen=True)
class WalkEnd:
    """How the walk ended: at the footer (`complete`) or early (`error` says why)."""

    complete: bool
    truncated: bool  # the file ends inside a record (or the damage could not be stepped over)
    error: str
    bytes_read: int  # up to the end of the last record read


def read_summary(stream: IO[bytes]) -> Summary | None:
    """The file's summary section (schemas, channels, chunk indexes), None if it has none or
    it cannot be read (a truncated file)."""
    try:
        stream.seek(0)
        summary = SeekingReader(stream, validate_crcs=True).get_summary()
    except Exception:  # no footer (truncated), a damaged summary: read without it
        summary = None
    stream.seek(0)
    return summary


def describe_error(exc: BaseException) -> str:
    if isinstance(exc, EOFError | struct.error) or type(exc).__name__ == "EndOfFile":
        return "the file ends inside a record"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _parse(opcode: int, body: bytes) -> list[Any]:
    """The records of one record's body, with mcap's own record classes (a chunk gives the
    records inside it, its CRC checked); [] for an opcode this reader does not know."""
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.MESSAGE:
        return [Message.read(stream, len(body))]
    kind = _RECORDS.get(opcode)
    if kind is None:
        return []
    record = kind.read(stream)  # type: ignore[attr-defined]
    if isinstance(record, Chunk):
        return list(breakup_chunk(record, validate_crc=True))
    return [record]


class _Walk:
    def __init__(self, stream: IO[bytes], file_size: int, summary: Summary | None) -> None:
        self.stream = stream
        self.file_size = file_size
        self.chunks: list[ChunkIndex] = sorted(
            summary.chunk_indexes if summary is not None else [],
            key=lambda c: c.chunk_start_offset,
        )
        self.chunk_number = 0  # chunks seen so far (their place in the file)
        self.visited: set[int] = set()  # offsets of the chunks read or stepped over
        self.damage: list[CorruptChunk] = []
        self.end = WalkEnd(False, True, "", 0)

    def _frame_at(self, pos: int) -> tuple[int, int] | None:
        self.stream.seek(pos)
        head = self.stream.read(_FRAME.size)
        if len(head) < _FRAME.size:
            return None
        opcode, length = _FRAME.unpack(head)
        return opcode, length

    def _believable(self, pos: int, length: int) -> bool:
        """A record of `length` at `pos` ends inside the file, before another framed record."""
        end = pos + _FRAME.size + length
        if end > self.file_size:
            return False
        nxt = self._frame_at(end)
        return nxt is not None and nxt[0] in _OPCODES

    def _chunk_covering(self, pos: int) -> tuple[int, ChunkIndex] | None:
        for number, chunk in enumerate(self.chunks):
            if chunk.chunk_start_offset <= pos < chunk.chunk_start_offset + chunk.chunk_length:
                return number, chunk
        return None

    def _next_chunk_after(self, pos: int) -> ChunkIndex | None:
        return next((c for c in self.chunks if c.chunk_start_offset > pos), None)

    def _step_over(self, pos: int, opcode: int, length: int, error: str) -> int | None:
        """Where to go on after a record at `pos` that does not parse (None: nowhere)."""
        known = self._chunk_covering(pos)
        if known is not None:
            number, chunk = known
            self.visited.add(chunk.chunk_start_offset)
            self.chunk_number = number + 1
            self.damage.append(
                CorruptChunk(number, chunk.chunk_start_offset, chunk.chunk_length,
                             chunk.message_start_time, chunk.message_end_time, None, error)
            )  # fmt: skip
            return chunk.chunk_start_offset + chunk.chunk_length
        if opcode in _OPCODES and self._believable(pos, length):
            place = None
            if opcode == Opcode.CHUNK:
                place, self.chunk_number = self.chunk_number, self.chunk_number + 1
            self.damage.append(
                CorruptChunk(place, pos, _FRAME.size + length, None, None, None, error)
            )
            return pos + _FRAME.size + length
        following = self._next_chunk_after(pos)
        if following is None:
            return None
        skipped = following.chunk_start_offset - pos
        self.damage.append(CorruptChunk(None, pos, skipped, None, None, None, error))
        return following.chunk_start_offset

    def _count_lost(self, record: MessageIndex) -> None:
        """The message indexes after a damaged chunk say how many messages it held."""
        last = self.damage[-1]
        entries = len(record.records)
        times = [t for t, _ in record.records]
        start = last.start_ns if last.start_ns is not None else min(times, default=None)
        end = last.end_ns if last.end_ns is not None else max(times, default=None)
        self.damage[-1] = CorruptChunk(
            last.number, last.offset, last.length, start, end,
            (last.messages_lost or 0) + entries, last.error,
        )  # fmt: skip

    def _missed_chunks(self) -> None:
        """Chunks the index knows that the walk never met (their records were unreadable)."""
        for number, chunk in enumerate(self.chunks):
            if chunk.chunk_start_offset not in self.visited:
                self.damage.append(
                    CorruptChunk(number, chunk.chunk_start_offset, chunk.chunk_length,
                                 chunk.message_start_time, chunk.message_end_time, None,
                                 "not found where the index puts it")
                )  # fmt: skip

    def records(self) -> Iterator[Any]:
        self.stream.seek(0)
        try:
            read_magic(ReadDataStream(self.stream))
        except Exception as exc:
            self.end = WalkEnd(False, True, describe_error(exc), 0)
            return
        pos = MAGIC_SIZE
        after_damage = False
        while True:
            frame = self._frame_at(pos)
            if frame is None:
                self.end = WalkEnd(False, True, "the file ends inside a record", pos)
                return
            opcode, length = frame
            end = pos + _FRAME.size + length
            error = ""
            parsed: list[Any] = []
            if end > self.file_size:
                error = "the file ends inside a record"
                if self.chunks:  # a finished file: the length itself is damaged
                    error = f"a damaged record length ({length} bytes: past the end of the file)"
            elif opcode not in _OPCODES and self._chunk_covering(pos) is not None:
                error = f"unknown record type 0x{opcode:02x} where the index has a chunk"
            else:
                body = self.stream.read(length)
                try:
                    parsed = _parse(opcode, body)
                except Exception as exc:  # CRC mismatch, zstd error, a torn field: damage
                    error = describe_error(exc)
            if error:
                if end > self.file_size and not self.chunks:
                    self.end = WalkEnd(False, True, error, pos)  # truncated: no way on
                    return
                resume = self._step_over(pos, opcode, length, error)
                if resume is None:
                    self.end = WalkEnd(False, True, error, pos)
                    return
                pos, after_damage = resume, True
                continue
            if opcode == Opcode.CHUNK:
                self.chunk_number += 1
                self.visited.add(pos)
                after_damage = False
            for record in parsed:
                if isinstance(record, MessageIndex) and after_damage and self.damage:
                    self._count_lost(record)
                yield record
                if isinstance(record, Footer):
                    self._missed_chunks()
                    self.end = WalkEnd(True, False, "", end)
                    return
            if opcode not in (Opcode.MESSAGE_INDEX, Opcode.CHUNK):
                after_damage = False
            pos = end


def walk_records(stream: IO[bytes], file_size: int) -> tuple[Iterator[Any], _Walk]:
    """(records, walk): iterate `records`; afterwards `walk.end` says how the walk ended and
    `walk.damage` lists the damaged chunks stepped over."""
    walk = _Walk(stream, file_size, read_summary(stream))
    return walk.records(), walk
