"""`export FILE --parquet OUT.parquet`: the decoded channels as one Parquet table.

The rows and columns are the CSV dump's (`dump.csv_columns`, `dump._row`: log meta columns
`log_*` / `hdr_*`, then every field of every selected type, nested records flattened), so a
notebook reads the same table as the CSV. pyarrow is optional: without it the command says
how to get it. A column whose values are all numbers (or booleans) keeps them; a column that
mixes kinds (a field that is a number in one message type and text in another) is text.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import FlightLogError
from ..flight_log import FlightLog
from .dump import Retime, _row, csv_columns
from .selection import TimeWindow


def _column_kind(values: list[Any]) -> str:
    kinds = {type(v) for v in values if v is not None}
    if not kinds:
        return "null"
    if kinds <= {bool}:
        return "bool"
    if kinds <= {int}:
        return "int"
    if kinds <= {int, float}:
        return "float"
    return "text"


def export_parquet(
    log: FlightLog,
    selected: list[str],
    out: Path,
    window: TimeWindow,
    retime: Retime | None = None,
) -> int:
    """Write the selected JSON channels to `out`; returns the number of rows."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise FlightLogError(
            "Parquet export needs pyarrow: `pip install pyarrow` (or export CSV with `dump "
            "--format csv`)"
        ) from None
    clock: Retime = retime if retime is not None else (lambda t: t)
    origin = clock(log.first_time_ns or 0)
    columns = csv_columns(log, selected)
    rows: list[dict[str, Any]] = []
    for message in log.messages(selected):
        t = clock(message.log_time_ns)
        if (window.start_ns is not None and t < window.start_ns) or (
            window.end_ns is not None and t > window.end_ns
        ):
            continue
        rows.append(_row(message, origin, clock))
    data: dict[str, list[Any]] = {}
    for name in columns:
        values = [row.get(name) for row in rows]
        kind = _column_kind(values)
        if kind == "float":
            values = [None if v is None else float(v) for v in values]
        elif kind == "text":
            values = [None if v is None else str(v) for v in values]
        data[name] = values
    try:
        pq.write_table(pa.table(data), out)
    except OSError as exc:
        raise FlightLogError(f"cannot write {out}: {exc}") from None
    return len(rows)
