"""`dump FILE`: the JSON channels of a log (decoded MAVLink and the processes' application
channels) as JSON lines or CSV (like mavlogdump).

JSON lines: `{"t_s", "log_time_ns", "topic", "direction", "type", "msg"}`; for an application
channel `direction` is "" and `type` its topic. CSV: the log's own columns first, prefixed so
that no message field can overwrite them (HEARTBEAT has a field `type`, `/sim/truth` a field
`t_s`): `log_t_s, log_time_ns, log_topic, log_direction, log_type, hdr_src_system,
hdr_src_component, hdr_seq`, then the union of the message fields by their own names; arrays
are flattened as `q[0]`..`q[3]` (`predicted_states[0][1]`), objects as `metrics.rms_x_m`.
"""

from __future__ import annotations

import csv
import json
import sys
from collections.abc import Callable, Iterable
from typing import Any, TextIO

from ..flight_log import FlightLog, LogMessage, parse_mavlink_topic
from ..flight_log.schema import HEADER_KEY
from .progress import Progress
from .selection import TimeWindow

HEADER_COLUMNS = ("hdr_src_system", "hdr_src_component", "hdr_seq")
_HEADER_FIELDS = ("src_system", "src_component", "seq")
META_COLUMNS = ("log_t_s", "log_time_ns", "log_topic", "log_direction", "log_type")
LEADING_COLUMNS = (*META_COLUMNS, *HEADER_COLUMNS)

Retime = Callable[[int], int]


def flatten(record: Any, prefix: str, out: dict[str, Any]) -> None:
    """Scalars by name; lists as name[i]; objects as name.key (recursively)."""
    if isinstance(record, dict):
        for key, value in record.items():
            flatten(value, f"{prefix}.{key}" if prefix else str(key), out)
    elif isinstance(record, list):
        for i, value in enumerate(record):
            flatten(value, f"{prefix}[{i}]", out)
    else:
        out[prefix] = record


def _columns_of_schema(schema: dict[str, Any] | None) -> list[str]:
    """CSV columns of one MAVLink message type: scalars by name, arrays flattened as name[i]."""
    if schema is None:
        return []
    columns: list[str] = []
    for name, prop in schema.get("properties", {}).items():
        if name == HEADER_KEY:
            continue
        if prop.get("type") == "array":
            columns.extend(f"{name}[{i}]" for i in range(int(prop.get("maxItems", 0))))
        else:
            columns.append(name)
    return columns


def csv_columns(log: FlightLog, selected: Iterable[str]) -> list[str]:
    """The leading columns, then each selected channel's fields: MAVLink types from their
    schemas, application channels from their records (one pass over them)."""
    columns = list(LEADING_COLUMNS)
    seen = set(columns)

    def add(names: Iterable[str]) -> None:
        for column in names:
            if column not in seen:
                seen.add(column)
                columns.append(column)

    by_topic = {c.topic: c for c in log.channels.values()}
    app = []
    for topic in selected:
        if parse_mavlink_topic(topic) is not None:
            add(_columns_of_schema(by_topic[topic].schema))
        else:
            app.append(topic)
    if app:
        for message in log.messages(app):
            fields: dict[str, Any] = {}
            flatten(message.json(), "", fields)
            add(fields)
    return columns


def _meta(message: LogMessage) -> tuple[str, str]:
    parsed = parse_mavlink_topic(message.topic)
    return parsed if parsed is not None else ("", message.topic)


def _row(message: LogMessage, origin_ns: int, retime: Retime) -> dict[str, Any]:
    direction, name = _meta(message)
    record = message.json()
    header = record.pop(HEADER_KEY, {}) if isinstance(record, dict) else {}
    row: dict[str, Any] = {
        "log_t_s": round((retime(message.log_time_ns) - origin_ns) / 1e9, 9),
        "log_time_ns": message.log_time_ns,
        "log_topic": message.topic,
        "log_direction": direction,
        "log_type": name,
    }
    for column, key in zip(HEADER_COLUMNS, _HEADER_FIELDS, strict=True):
        row[column] = header.get(key)
    flatten(record, "", row)
    return row


def _json_line(message: LogMessage, origin_ns: int, retime: Retime) -> str:
    direction, name = _meta(message)
    line = {
        "t_s": round((retime(message.log_time_ns) - origin_ns) / 1e9, 9),
        "log_time_ns": message.log_time_ns,
        "topic": message.topic,
        "direction": direction,
        "type": name,
        "msg": message.json(),
    }
    return json.dumps(line, separators=(",", ":"))


def dump(
    log: FlightLog,
    selected: list[str],
    window: TimeWindow,
    fmt: str,
    out: TextIO | None = None,
    retime: Retime | None = None,
) -> int:
    """Write the selected JSON channels; returns the number of messages written. `retime`
    maps a log time onto the clock `t_s` and `window` count on (default: the log time)."""
    out = out if out is not None else sys.stdout
    clock: Retime = retime if retime is not None else (lambda t: t)
    origin = clock(log.first_time_ns or 0)
    total = sum(log.counts.get(t, 0) for t in selected)
    progress = Progress(f"dump {log.path}", total)
    writer: csv.DictWriter[str] | None = None
    if fmt == "csv":
        writer = csv.DictWriter(out, fieldnames=csv_columns(log, selected), lineterminator="\n")
        writer.writeheader()
    written = 0
    for message in log.messages(selected):
        t = clock(message.log_time_ns)
        if (window.start_ns is not None and t < window.start_ns) or (
            window.end_ns is not None and t > window.end_ns
        ):
            continue
        if writer is not None:
            writer.writerow(_row(message, origin, clock))
        else:
            out.write(_json_line(message, origin, clock) + "\n")
        written += 1
        progress.update(written)
    return written
