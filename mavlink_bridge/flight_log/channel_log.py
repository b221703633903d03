"""What a process needs of a flight log to record its own (non-MAVLink) channels.

`FlightLogWriter` implements it; the plant's truth log and the offboard's diagnostics write
through it, so neither depends on the writer class (and tests can pass a list-backed fake).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol


class ChannelLog(Protocol):
    def register_channel(
        self, topic: str, schema_name: str, json_schema: dict[str, Any]
    ) -> None: ...

    def write(self, topic: str, record: Mapping[str, Any], t_ns: int) -> None: ...
