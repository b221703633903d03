"""`send FILE --to URL`: put the logged raw packets back on a link with their original timing."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

from ..flight_log import FlightLog
from ..link import MavLink
from .progress import Progress
from .selection import TimeWindow

REPLAY_SOURCE_SYSTEM = 255  # the link needs ids; packets are sent as logged, with their own
REPLAY_SOURCE_COMPONENT = 190


@dataclass(frozen=True)
class SendResult:
    packets: int
    bytes: int
    elapsed_s: float
    max_lateness_s: float  # worst delay behind the scaled schedule


def send(
    log: FlightLog,
    topics: list[str],
    url: str,
    speed: float,
    window: TimeWindow,
    out: TextIO | None = None,
    retime: Callable[[int], int] | None = None,
) -> SendResult:
    """Send packets in logged order; packet k leaves at (t_k - t_0) / speed after the first
    (speed 0: as fast as possible), t on the clock `retime` maps log times onto (default the
    log time; `window` counts on it too). Raises LinkError if the link cannot be opened."""
    clock: Callable[[int], int] = retime if retime is not None else (lambda t: t)
    link = MavLink(
        url, source_system=REPLAY_SOURCE_SYSTEM, source_component=REPLAY_SOURCE_COMPONENT
    )
    total = sum(log.counts.get(t, 0) for t in topics)
    progress = Progress(f"send {log.path} -> {url}", total, out)
    sent = 0
    sent_bytes = 0
    lateness = 0.0
    first_ns: int | None = None
    start = time.monotonic()
    try:
        for message in log.messages(topics):
            t_ns = clock(message.log_time_ns)
            if (window.start_ns is not None and t_ns < window.start_ns) or (
                window.end_ns is not None and t_ns > window.end_ns
            ):
                continue
            if first_ns is None:
                first_ns = t_ns
                start = time.monotonic()
            if speed > 0:
                due = start + (t_ns - first_ns) / 1e9 / speed
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                else:
                    lateness = max(lateness, -wait)
            link.send_raw(message.data)
            sent += 1
            sent_bytes += len(message.data)
            progress.update(sent, f"{sent_bytes} bytes")
    finally:
        link.close()
    return SendResult(sent, sent_bytes, time.monotonic() - start, lateness)
