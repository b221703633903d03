"""`FlightLogWriter`: every MAVLink packet of one process run, and application records, to MCAP.

Thread-safe (one lock around the MCAP writer); a background thread flushes the open chunk at
least every `flush_interval_s`, so a process killed with SIGKILL loses at most that much.
`close()` (also on interpreter exit, and on SIGINT/SIGTERM once `install_shutdown_handlers` was
called) finishes the file with its summary and index.

A write that fails (disk full, I/O error, file size limit) never reaches the caller: the flight
must go on. The writer says so at once on stderr (one line: the error and the time of the last
record the file holds), stops writing, counts what it drops (said again at most every
`FAILURE_REMINDER_EVERY_S`), and `failure` tells the program, which exits saying the log is
incomplete. Whatever was written stays readable up to the failure (`open_flight_log`).
"""

from __future__ import annotations

import atexit
import contextlib
import importlib
import json
import mimetypes
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType, TracebackType
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from ..errors import FlightLogError
from ..rate_limit import RateLimitedSay
from . import topics
from .jsonsafe import dumps_json
from .run_info import PACKAGE_DISTRIBUTION, run_metadata
from .schema import message_json_schema, message_record
from .stats import StatsCounters, WriterStats
from .topics import Direction
from .write_failure import LogWriteFailure, error_text

DEFAULT_FLUSH_INTERVAL_S = 0.5
DEFAULT_CHUNK_SIZE = 256 * 1024
SIGNAL_LOCK_TIMEOUT_S = 0.5
FAILURE_REMINDER_EVERY_S = 10.0
NO_CHANNEL = -1
_MAIN_THREAD = threading.main_thread()


def _load_dialect(dialect: str) -> ModuleType:
    try:
        return importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    except ImportError as exc:
        raise FlightLogError(f"unknown MAVLink dialect {dialect!r}: {exc}") from exc


def _media_type(name: str) -> str:
    if name.endswith(".toml"):
        return "application/toml"
    return mimetypes.guess_type(name)[0] or "application/octet-stream"


class FlightLogWriter:
    """One MCAP flight log. See `docs/flight-log.md` for the channel layout."""

    def __init__(
        self,
        path: str | Path,
        *,
        process: str,
        link_name: str,
        dialect: str = "common",
        metadata: Mapping[str, str] | None = None,
        records: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Mapping[str, bytes] | None = None,
        decode: bool = True,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        clock_ns: Callable[[], int] = time.time_ns,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        if flush_interval_s <= 0:
            raise FlightLogError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        self.path = Path(path)
        self.process = process
        self.link_name = link_name
        self.dialect = dialect
        self._decode = decode
        self._parser = _load_dialect(dialect).MAVLink(None)
        self._parser.robust_parsing = True
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise FlightLogError(f"cannot create flight log {self.path}: {exc.strerror}") from exc
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._lock = threading.Lock()
        self._closed = False
        self._dirty = False
        self._counters = StatsCounters()
        self._sequences: dict[int, int] = {}
        self._raw_channels: dict[str, int] = {}
        self._bad_channels: dict[str, int] = {}
        self._decoded_channels: dict[tuple[str, str], int] = {}
        self._mavlink_schemas: dict[str, int] = {}
        self._app_channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, schema json)
        self._pending_signal: int | None = None
        self._failure: LogWriteFailure | None = None
        self._first_ns: int | None = None
        self._last_added_ns: int | None = None
        self._last_flushed_ns: int | None = None
        self._warn = RateLimitedSay(warn or _to_stderr, every_s=FAILURE_REMINDER_EVERY_S)
        self._signal_callback: Callable[[int], None] | None = None
        try:
            self._start(metadata or {}, records or {}, attachments or {}, clock_ns())
        except OSError as exc:
            with contextlib.suppress(OSError):  # the buffered bytes fail the same way
                self._file.close()
            raise FlightLogError(f"cannot write flight log {self.path}: {error_text(exc)}") from exc
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_loop, args=(flush_interval_s,), name="flight-log-flush", daemon=True
        )
        self._flusher.start()
        atexit.register(self.close)

    # -- setup -------------------------------------------------------------------------------
    def _start(
        self,
        metadata: Mapping[str, str],
        records: Mapping[str, Mapping[str, str]],
        attachments: Mapping[str, bytes],
        now: int,
    ) -> None:
        self._mcap.start(profile="", library=f"{PACKAGE_DISTRIBUTION} flight_log")
        run = run_metadata(process=self.process, link_name=self.link_name, dialect=self.dialect)
        self._mcap.add_metadata(topics.RUN_METADATA_NAME, run)
        if metadata:
            config = {str(k): str(v) for k, v in metadata.items()}
            self._mcap.add_metadata(topics.CONFIG_METADATA_NAME, config)
        for name, record in records.items():  # further named metadata records (e.g. "mission")
            self._mcap.add_metadata(name, {str(k): str(v) for k, v in record.items()})
        for name, data in attachments.items():
            self._mcap.add_attachment(
                create_time=now, log_time=now, name=name, media_type=_media_type(name), data=data
            )
        for direction in topics.DIRECTIONS:
            self._raw_channels[direction] = self._register_binary(topics.raw_topic(direction))
        self._mcap.flush()

    def _channel_metadata(self, direction: Direction | None) -> dict[str, str]:
        meta = {"link": self.link_name, "process": self.process, "dialect": self.dialect}
        if direction is not None:
            meta["direction"] = direction
        return meta

    def _register_binary(self, topic: str) -> int:
        direction, _ = topics.parse_mavlink_topic(topic) or (None, "")
        meta = self._channel_metadata(direction)
        meta["content"] = "MAVLink frames, exact bytes as on the wire, one packet per message"
        return self._mcap.register_channel(
            topic=topic, message_encoding=topics.RAW_MESSAGE_ENCODING, schema_id=0, metadata=meta
        )

    # -- locking -----------------------------------------------------------------------------
    @contextmanager
    def _locked(self) -> Iterator[None]:
        with self._lock:
            yield
        if self._pending_signal is not None and threading.current_thread() is _MAIN_THREAD:
            signum, self._pending_signal = self._pending_signal, None
            if self._signal_callback is not None:
                self._signal_callback(signum)

    def _next_sequence(self, channel_id: int) -> int:
        seq = self._sequences.get(channel_id, 0)
        self._sequences[channel_id] = (seq + 1) & 0xFFFFFFFF
        return seq

    def _add(self, channel_id: int, t_ns: int, data: bytes) -> bool:
        """Add one message; False (and the failure recorded) if the file cannot be written."""
        try:
            self._mcap.add_message(
                channel_id=channel_id,
                log_time=t_ns,
                data=data,
                publish_time=t_ns,
                sequence=self._next_sequence(channel_id),
            )
        except OSError as exc:  # a chunk was due and could not be written
            self._fail(exc)
            return False
        self._dirty = True
        if self._first_ns is None:
            self._first_ns = t_ns
        self._last_added_ns = t_ns
        return True

    # -- write failures ----------------------------------------------------------------------
    def _fail(self, exc: BaseException) -> None:
        """Record the first write failure and say it; the writer writes nothing after it."""
        if self._failure is None:
            self._failure = LogWriteFailure(
                path=str(self.path),
                error=error_text(exc),
                failed_at_ns=time.time_ns(),
                first_ns=self._first_ns,
                last_written_ns=self._last_flushed_ns,
            )
            self._warn(self._failure.describe(), kind="failed")
            self._warn.hold("dropped")  # the first reminder FAILURE_REMINDER_EVERY_S later

    def _dropped(self) -> bool:
        """True (counted, and a reminder said at most every FAILURE_REMINDER_EVERY_S) when a
        record cannot be written because of an earlier failure (lock held)."""
        if self._failure is None:
            return False
        self._counters.dropped_after_failure += 1
        self._warn(
            f"flight log {self.path}: not writing since the failure ({self._failure.error}); "
            f"{self._counters.dropped_after_failure} records dropped so far "
            f"(the log: {self._failure.where_it_ends()})",
            kind="dropped",
        )
        return True

    @property
    def failure(self) -> LogWriteFailure | None:
        """The first write failure (None while every write succeeded)."""
        return self._failure

    # -- MAVLink packets (PacketLog protocol) ------------------------------------------------
    def packet(self, direction: Direction, data: bytes, t_ns: int, msg: Any | None) -> None:
        """Log one packet: its exact bytes on `/mavlink/<dir>/raw` and, if it decodes, a JSON
        record on `/mavlink/<dir>/<MESSAGE>`. rx with msg=None is bad data (`/mavlink/rx/bad`)."""
        start = time.perf_counter_ns()
        data = bytes(data)
        is_bad = (msg is None and direction == "rx") or (msg is not None and _is_bad(msg))
        if not is_bad and msg is None and self._decode:
            msg = self._parse(data)
        decoded = self._decoded(msg) if self._decode and not is_bad else None
        with self._locked():
            if self._closed:
                self._counters.dropped_after_close += 1
                return
            if self._dropped():
                return
            if is_bad:
                bad_channel = self._bad_channel(direction)
                if bad_channel is None or not self._add(bad_channel, t_ns, data):
                    return
                self._counters.bad_packets += 1
            else:
                if not self._add(self._raw_channels[direction], t_ns, data):
                    return
                if direction == "rx":
                    self._counters.rx_packets += 1
                else:
                    self._counters.tx_packets += 1
                if decoded is None:
                    self._counters.undecoded_packets += 1
                else:
                    message_class, payload = decoded
                    channel_id = self._decoded_channel(direction, message_class)
                    if channel_id is None or not self._add(channel_id, t_ns, payload):
                        return
                    self._counters.decoded_records += 1
            self._counters.raw_bytes += len(data)
            self._counters.packet_cost_ns.append(time.perf_counter_ns() - start)

    def _parse(self, data: bytes) -> Any | None:
        try:
            return self._parser.decode(bytearray(data))
        except Exception:  # pymavlink raises MAVError, struct.error, IndexError on bad frames
            return None

    @staticmethod
    def _decoded(msg: Any | None) -> tuple[Any, bytes] | None:
        if msg is None or not getattr(type(msg), "fieldtypes", None):
            return None  # unknown message id (pymavlink MAVLink_unknown) or no fields
        try:
            return type(msg), dumps_json(message_record(msg))
        except (TypeError, ValueError, AttributeError):
            return None

    def _bad_channel(self, direction: Direction) -> int | None:
        # A registration goes into the open chunk and may complete it, so it can meet a full
        # disk like a message: None then (the failure recorded).
        channel_id = self._bad_channels.get(direction)
        if channel_id is None:
            try:
                channel_id = self._register_binary(topics.bad_topic(direction))
            except OSError as exc:
                self._fail(exc)
                return None
            self._bad_channels[direction] = channel_id
        return channel_id

    def _decoded_channel(self, direction: Direction, message_class: Any) -> int | None:
        name: str = message_class.msgname
        channel_id = self._decoded_channels.get((direction, name))
        if channel_id is not None:
            return channel_id
        try:
            channel_id = self._register_decoded(direction, message_class)
        except OSError as exc:
            self._fail(exc)
            return None
        self._decoded_channels[(direction, name)] = channel_id
        return channel_id

    def _register_decoded(self, direction: Direction, message_class: Any) -> int:
        name: str = message_class.msgname
        schema_id = self._mavlink_schemas.get(name)
        if schema_id is None:
            schema = message_json_schema(message_class, self.dialect)
            schema_id = self._mcap.register_schema(
                name=topics.mavlink_schema_name(self.dialect, name),
                encoding=topics.JSON_SCHEMA_ENCODING,
                data=json.dumps(schema).encode(),
            )
            self._mavlink_schemas[name] = schema_id
        meta = self._channel_metadata(direction)
        meta["message_id"] = str(message_class.id)
        channel_id = self._mcap.register_channel(
            topic=topics.decoded_topic(direction, name),
            message_encoding=topics.JSON_MESSAGE_ENCODING,
            schema_id=schema_id,
            metadata=meta,
        )
        return channel_id

    # -- application channels ----------------------------------------------------------------
    def register_channel(self, topic: str, schema_name: str, json_schema: dict[str, Any]) -> None:
        """Declare an application channel (JSON records with a JSON Schema). Registering the
        same topic again with the same schema is a no-op; with another schema it is an error."""
        if topic.startswith(topics.MAVLINK_PREFIX):
            raise FlightLogError(
                f"{self.path}: topic {topic!r} is reserved for MAVLink packets; "
                "use another prefix (e.g. /offboard/..., /sim/...)"
            )
        schema_text = json.dumps({**json_schema, "title": json_schema.get("title", schema_name)})
        with self._locked():
            known = self._app_channels.get(topic)
            if known is not None:
                if known[1] != schema_text:
                    raise FlightLogError(
                        f"{self.path}: channel {topic!r} already registered with another schema"
                    )
                return
            if self._closed:
                raise FlightLogError(f"{self.path}: flight log is closed")
            channel_id = NO_CHANNEL  # after a write failure: known, so `write` only drops
            if self._failure is None:
                try:
                    channel_id = self._register_app(topic, schema_name, schema_text)
                except OSError as exc:
                    self._fail(exc)
            self._app_channels[topic] = (channel_id, schema_text)

    def _register_app(self, topic: str, schema_name: str, schema_text: str) -> int:
        schema_id = self._mcap.register_schema(
            name=schema_name, encoding=topics.JSON_SCHEMA_ENCODING, data=schema_text.encode()
        )
        return self._mcap.register_channel(
            topic=topic,
            message_encoding=topics.JSON_MESSAGE_ENCODING,
            schema_id=schema_id,
            metadata=self._channel_metadata(None),
        )

    def write(self, topic: str, record: Mapping[str, Any], t_ns: int) -> None:
        """Write one JSON record to a registered application channel (NaN/inf -> null)."""
        start = time.perf_counter_ns()
        known = self._app_channels.get(topic)
        if known is None:
            raise FlightLogError(
                f"{self.path}: channel {topic!r} is not registered; call register_channel first"
            )
        payload = dumps_json(dict(record))
        with self._locked():
            if self._closed:
                self._counters.dropped_after_close += 1
                return
            if self._dropped() or not self._add(known[0], t_ns, payload):
                return
            self._counters.app_records += 1
            self._counters.write_cost_ns.append(time.perf_counter_ns() - start)

    # -- flushing and closing ----------------------------------------------------------------
    def flush(self) -> None:
        """Write the open chunk to the file now (the background thread does this regularly)."""
        with self._locked():
            self._flush_unlocked()

    def _flush_unlocked(self) -> None:
        if self._closed or not self._dirty or self._failure is not None:
            return
        start = time.perf_counter_ns()
        try:
            self._mcap.flush()
        except OSError as exc:  # disk full, I/O error, file size limit: said at once
            self._fail(exc)
            return
        self._dirty = False
        self._last_flushed_ns = self._last_added_ns
        self._counters.flushes += 1
        self._counters.flush_cost_ns.append(time.perf_counter_ns() - start)

    def _flush_loop(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            try:
                self.flush()
            except ValueError:  # the file was closed under us (interpreter exit)
                return

    @property
    def stats(self) -> WriterStats:
        with self._lock:
            return self._counters.snapshot(str(self.path), self._closed)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Finish the file (summary, indexes, statistics); idempotent."""
        self._stop.set()
        if self._flusher.is_alive() and threading.current_thread() is not self._flusher:
            self._flusher.join(timeout=5.0)
        with self._lock:
            self._finish_unlocked()

    def _finish_unlocked(self) -> None:
        """Write the summary and index (unless a write failed before) and close the file. A
        failure here is recorded like any other (`failure`), never raised."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            if self._failure is None:
                stats = self._counters.snapshot(str(self.path), closed=True)
                self._mcap.add_metadata(topics.STATS_METADATA_NAME, stats.as_metadata())
                self._mcap.finish()
                self._file.flush()
        except OSError as exc:
            self._fail(exc)
        finally:
            try:
                self._file.close()
            except OSError as exc:  # the last buffered bytes: the same failure again
                self._fail(exc)

    def close_from_signal(self, signum: int) -> bool:
        """Close if the lock can be taken; False (deferred to the end of the current write)
        when the signal interrupted this thread inside the writer."""
        self._stop.set()
        if not self._lock.acquire(timeout=SIGNAL_LOCK_TIMEOUT_S):
            self._pending_signal = signum
            return False
        try:
            self._finish_unlocked()
        finally:
            self._lock.release()
        return True

    def set_signal_callback(self, callback: Callable[[int], None] | None) -> None:
        """What to call (in the main thread) for a signal whose handling had to be deferred."""
        self._signal_callback = callback

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _to_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _is_bad(msg: Any) -> bool:
    get_type = getattr(msg, "get_type", None)
    return callable(get_type) and get_type() == "BAD_DATA"
