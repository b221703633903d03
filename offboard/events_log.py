"""The `/offboard/events` channel of the flight log: what the autopilot said, and why we stopped.

One JSON record per text or event from the autopilot (as decoded and printed; the raw packets
are in the rx channels too) and one per message of the offboard process that ends or refuses
a flight (the stop reason, an engagement error), with the autopilot's reasons in its text.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from mavlink_bridge.flight_log.channel_log import ChannelLog
from mavlink_bridge.vehicle_client import VehicleNotice

TOPIC = "/offboard/events"
SCHEMA_NAME = "slung_load.OffboardEvents"
SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "What the autopilot said, and why the offboard process stopped",
    "properties": {
        "source": {
            "type": "string",
            "enum": ["text", "event", "offboard"],
            "description": "an autopilot status text, a PX4 event, or the offboard's own message",
        },
        "severity": {
            "type": ["integer", "null"],
            "description": "syslog level (0 emergency .. 4 warning .. 7 debug); null: ours",
        },
        "text": {"type": "string", "description": "in plain words"},
    },
    "required": ["source", "severity", "text"],
}


class EventsLog:
    def __init__(self, log: ChannelLog, clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.log = log
        self._clock_ns = clock_ns
        log.register_channel(TOPIC, SCHEMA_NAME, SCHEMA)

    def vehicle(self, notice: VehicleNotice) -> None:
        record = {"source": notice.source, "severity": notice.severity, "text": notice.text}
        self.log.write(TOPIC, record, self._clock_ns())

    def offboard(self, text: str) -> None:
        self.log.write(
            TOPIC, {"source": "offboard", "severity": None, "text": text}, self._clock_ns()
        )
