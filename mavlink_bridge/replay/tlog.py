"""`export FILE --tlog OUT.tlog`: the MAVLink traffic as a telemetry log (.tlog).

The format MAVProxy and QGroundControl record and pymavlink, MAVExplorer and mavlogdump read:
for each packet, its time as 8 bytes big-endian microseconds since the Unix epoch, then the
packet's exact bytes. Packets are written in logged order (rx and tx interleaved, as a ground
station records both directions); bad data is left out.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

from ..errors import FlightLogError
from ..flight_log import FlightLog
from .progress import Progress
from .selection import TimeWindow

_STAMP = struct.Struct(">Q")


def export_tlog(
    log: FlightLog,
    topics: list[str],
    out_path: Path,
    window: TimeWindow,
    retime: Callable[[int], int],
) -> int:
    """Write the raw packets of `topics` to `out_path`; returns how many. `retime` maps a log
    time onto the clock stamped into the file (and that `window` counts on)."""
    total = sum(log.counts.get(t, 0) for t in topics)
    progress = Progress(f"export {log.path}", total)
    written = 0
    try:
        with out_path.open("wb") as out:
            for message in log.messages(topics):
                t_ns = retime(message.log_time_ns)
                if (window.start_ns is not None and t_ns < window.start_ns) or (
                    window.end_ns is not None and t_ns > window.end_ns
                ):
                    continue
                out.write(_STAMP.pack(max(0, t_ns) // 1000))
                out.write(message.data)
                written += 1
                progress.update(written)
    except OSError as exc:
        raise FlightLogError(f"cannot write {out_path}: {exc.strerror}") from exc
    return written
