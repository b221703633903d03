"""Which channels and time span of a flight log a subcommand works on."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from ..errors import FlightLogError
from ..flight_log import FlightLog, parse_mavlink_topic
from ..flight_log.topics import BAD_SUFFIX, RAW_SUFFIX, Direction, is_decoded_suffix

DIRECTION_CHOICES = ("rx", "tx", "both")


@dataclass(frozen=True)
class TimeWindow:
    """[start_ns, end_ns] from --start/--end seconds relative to the first message."""

    start_ns: int | None
    end_ns: int | None

    @staticmethod
    def of(log: FlightLog, start_s: float | None, end_s: float | None) -> TimeWindow:
        origin = log.first_time_ns or 0
        return TimeWindow(
            start_ns=None if start_s is None else origin + round(start_s * 1e9),
            end_ns=None if end_s is None else origin + round(end_s * 1e9),
        )


def directions(choice: str) -> tuple[Direction, ...]:
    if choice == "rx":
        return ("rx",)
    if choice == "tx":
        return ("tx",)
    return ("rx", "tx")


def decoded_topics(
    log: FlightLog, types: Iterable[str] | None, wanted: tuple[Direction, ...]
) -> list[str]:
    """Decoded MAVLink topics of the given message types (all if None) and directions.
    Raises FlightLogError naming the file if a requested type is not in the log."""
    requested = {t.upper() for t in types} if types else None
    found: list[str] = []
    present: set[str] = set()
    for topic in log.topics():
        parsed = parse_mavlink_topic(topic)
        if parsed is None or not is_decoded_suffix(parsed[1]):
            continue
        direction, name = parsed
        present.add(name)
        if direction in wanted and (requested is None or name in requested):
            found.append(topic)
    if requested is not None:
        missing = sorted(requested - present)
        if missing:
            raise FlightLogError(
                f"{log.path}: no message of type {', '.join(missing)} in the log "
                f"(types present: {', '.join(sorted(present)) or 'none'})"
            )
    return found


def application_topics(log: FlightLog) -> list[str]:
    """The processes' own JSON channels (/sim/truth, /offboard/diagnostics, ...)."""
    return [
        c.topic
        for c in sorted(log.channels.values(), key=lambda c: c.topic)
        if parse_mavlink_topic(c.topic) is None and c.message_encoding == "json"
    ]


def json_topics(
    log: FlightLog,
    types: Iterable[str] | None,
    topics: Iterable[str] | None,
    wanted: tuple[Direction, ...],
) -> list[str]:
    """What `dump` writes: the decoded MAVLink topics of `types` (and directions) plus the
    named `topics` (any JSON channel); with neither, every JSON channel of the log (decoded
    MAVLink in the wanted directions, and every application channel)."""
    if not types and not topics:
        return decoded_topics(log, None, wanted) + application_topics(log)
    found = decoded_topics(log, types, wanted) if types else []
    if topics:
        present = {c.topic for c in log.channels.values() if c.message_encoding == "json"}
        missing = [t for t in topics if t not in present]
        if missing:
            raise FlightLogError(
                f"{log.path}: no JSON channel {', '.join(missing)} in the log (channels: "
                f"{', '.join(application_topics(log)) or 'none'} and /mavlink/<rx|tx>/<TYPE>)"
            )
        found += [t for t in dict.fromkeys(topics) if t not in found]
    return found


def raw_topics(log: FlightLog, wanted: tuple[Direction, ...], include_bad: bool) -> list[str]:
    suffixes = {RAW_SUFFIX, BAD_SUFFIX} if include_bad else {RAW_SUFFIX}
    out = []
    for topic in log.topics():
        parsed = parse_mavlink_topic(topic)
        if parsed is not None and parsed[0] in wanted and parsed[1] in suffixes:
            out.append(topic)
    return out
