"""Several MAVLink links of one vehicle, as PX4 SITL serves them (14540 for the offboard
computer, 14550 for a ground station), each its own `MavLink` with its own sequence numbers.

`send()` goes to every link (telemetry, status texts, events); `send_to(index, ...)` to one
(the answer to a request, on the link it came from); `poll_from()` says which link each
message came from. The flight log records every packet received on any link and every
answer, but a broadcast only as the primary link (index 0) sent it, so a log of a
one-link run and of a several-link run read the same.

With a `SigningSession` every link signs (link id = its index, as the spec keys a sender's
streams by link) and refuses what is not signed with the key.
"""

from __future__ import annotations

import select
import time
from collections.abc import Sequence
from typing import Any

from .link import Address, Direction, LinkStats, MavLink, PacketLog
from .signing import SigningSession


class _GatedLog:
    """Passes a secondary link's packets to the log, except the copies of broadcasts."""

    def __init__(self, log: PacketLog) -> None:
        self.log = log
        self.log_tx = True

    def packet(self, direction: Direction, data: bytes, t_ns: int, msg: Any | None) -> None:
        if direction == "rx" or self.log_tx:
            self.log.packet(direction, data, t_ns, msg)


class MultiLink:
    def __init__(
        self,
        urls: Sequence[str],
        *,
        source_system: int,
        source_component: int,
        log: PacketLog | None = None,
        signing: SigningSession | None = None,
    ) -> None:
        if not urls:
            raise ValueError("at least one link URL is needed")
        self.urls = tuple(urls)
        self._gates: list[_GatedLog | None] = []
        self.links: list[MavLink] = []
        try:
            for i, url in enumerate(self.urls):
                gate = _GatedLog(log) if log is not None and i > 0 else None
                self._gates.append(gate)
                link_log: PacketLog | None = log if i == 0 else gate
                self.links.append(
                    MavLink(
                        url,
                        source_system=source_system,
                        source_component=source_component,
                        log=link_log,
                        signing=signing,
                        link_id=i,
                    )
                )
        except BaseException:
            self.close()
            raise

    @property
    def url(self) -> str:
        return self.urls[0]

    @property
    def mav(self) -> Any:
        """The primary link's pymavlink MAVLink object (message constructors)."""
        return self.links[0].mav

    @property
    def stats(self) -> LinkStats:
        total = LinkStats()
        for link in self.links:
            total.add(link.stats)
        return total

    @staticmethod
    def source_of(msg: Any) -> Address | None:
        """The (host, port) a message came from (UDP links), None where there is none."""
        return MavLink.source_of(msg)

    @staticmethod
    def sender_of(msg: Any) -> tuple[Address | None, int, int]:
        """Who sent a message: (host, port) or None, system id, component id."""
        return MavLink.source_of(msg), int(msg.get_srcSystem()), int(msg.get_srcComponent())

    def send(self, msg: Any) -> None:
        """To every link; logged once (the primary link's copy)."""
        for link, gate in zip(self.links, self._gates, strict=True):
            if gate is None:
                link.send(msg)
                continue
            gate.log_tx = False
            try:
                link.send(msg)
            finally:
                gate.log_tx = True

    def route(self, frame: bytes, msg: Any) -> None:
        """Another system's frame, as it is, to every link (a vehicle routing the frames of a
        system behind it); logged once, like a broadcast."""
        for link, gate in zip(self.links, self._gates, strict=True):
            if gate is None:
                link.send_raw(frame, msg)
                continue
            gate.log_tx = False
            try:
                link.send_raw(frame, msg)
            finally:
                gate.log_tx = True

    def send_to(self, index: int, msg: Any) -> None:
        """To one link (an answer to the link its request came from); logged."""
        self.links[index].send(msg)

    def poll_from(self, timeout_s: float = 0.0, max_messages: int = 1000) -> list[tuple[int, Any]]:
        """(link index, message) of what has arrived on any link, waiting up to `timeout_s`
        for the first; at most `max_messages` frames per link."""
        if len(self.links) == 1:
            return [(0, m) for m in self.links[0].poll(timeout_s, max_messages)]
        out = self._poll_all(max_messages)
        if out or timeout_s <= 0:
            return out
        fds = [fd for link in self.links if (fd := link.fileno()) is not None]
        try:
            if len(fds) == len(self.links):
                select.select(fds, [], [], timeout_s)
            else:
                time.sleep(min(timeout_s, 0.001))
        except (OSError, ValueError):
            time.sleep(min(timeout_s, 0.001))
        return self._poll_all(max_messages)

    def _poll_all(self, max_messages: int) -> list[tuple[int, Any]]:
        return [(i, m) for i, link in enumerate(self.links) for m in link.poll(0.0, max_messages)]

    def close(self) -> None:
        for link in self.links:
            link.close()
