"""A MAVLink 2 link chosen by URL, with every packet handed to an optional packet log.

URLs are pymavlink's: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to),
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a serial device (``/dev/ttyUSB0[,BAUD]``).
The same interface serves a live link and a replayed log (see `replay`).
"""

from __future__ import annotations

import contextlib
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from .dialect import mavlink, mavutil
from .errors import LinkError

Direction = Literal["rx", "tx"]
MAVLINK_V1_MAGIC = 0xFE


class PacketLog(Protocol):
    """What a link reports each packet to (implemented by the MCAP flight log)."""

    def packet(self, direction: Direction, data: bytes, t_ns: int, msg: Any | None) -> None: ...


@dataclass
class LinkStats:
    rx_packets: int = 0
    rx_bad: int = 0  # garbage, bad CRC, truncated frames (pymavlink BAD_DATA)
    rx_mavlink1: int = 0
    tx_packets: int = 0


class MavLink:
    """A MAVLink connection: `send()` messages, `poll()` for received ones.

    Every received packet (also BAD_DATA, as its raw bytes) and every sent packet is passed
    to `log` with its wall-clock time in ns. Messages are returned parsed; BAD_DATA is
    counted in `stats` and not returned.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        log: PacketLog | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.url = url
        self.log = log
        self._clock_ns = clock_ns
        self.stats = LinkStats()
        _check_host(url)
        try:
            self.conn = mavutil.mavlink_connection(
                url,
                source_system=source_system,
                source_component=source_component,
                robust_parsing=True,
                autoreconnect=True,
                dialect="common",
            )
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/serial errors
            raise LinkError(
                f"cannot open MAVLink link {url!r}: {exc}. Expected udpin:HOST:PORT, "
                "udpout:HOST:PORT, tcp:HOST:PORT or a serial device path"
            ) from exc
        self.conn.mav.robust_parsing = True
        self.mav: mavlink.MAVLink = self.conn.mav

    # -- sending -----------------------------------------------------------------------------
    def send(self, msg: Any) -> bytes:
        """Encode and send one message (MAVLink 2, this link's system/component ids)."""
        mav = self.conn.mav
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        if self.log is not None:
            self.log.packet("tx", buf, self._clock_ns(), msg)
        self.conn.write(buf)
        self.stats.tx_packets += 1
        return buf

    def send_raw(self, data: bytes) -> None:
        """Send bytes as they are (used by replay); logged as tx without a decoded message."""
        if self.log is not None:
            self.log.packet("tx", data, self._clock_ns(), None)
        self.conn.write(data)
        self.stats.tx_packets += 1

    # -- receiving ---------------------------------------------------------------------------
    def poll(self, timeout_s: float = 0.0, max_messages: int = 1000) -> list[Any]:
        """Return the messages that have arrived, waiting up to `timeout_s` for the first.

        At most `max_messages` frames (good or bad) are read per call, so a flood of garbage
        cannot keep the caller's loop here."""
        out: list[Any] = []
        deadline = time.monotonic() + timeout_s
        frames = 0
        while frames < max_messages:
            msg = self.conn.recv_msg()
            if msg is None:
                if out:
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._wait_readable(remaining)
                continue
            frames += 1
            t_ns = self._clock_ns()
            if msg.get_type() == "BAD_DATA":
                self.stats.rx_bad += 1
                if self.log is not None:
                    self.log.packet("rx", bytes(msg.data), t_ns, None)
                continue
            raw = bytes(msg.get_msgbuf())
            self.stats.rx_packets += 1
            if raw and raw[0] == MAVLINK_V1_MAGIC:
                self.stats.rx_mavlink1 += 1
            if self.log is not None:
                self.log.packet("rx", raw, t_ns, msg)
            out.append(msg)
        return out

    def _wait_readable(self, timeout_s: float) -> None:
        fd = getattr(self.conn, "fd", None)
        if fd is None:
            time.sleep(min(timeout_s, 0.001))
            return
        try:
            select.select([fd], [], [], min(timeout_s, 0.05))
        except (OSError, ValueError):
            time.sleep(min(timeout_s, 0.001))

    def fileno(self) -> int | None:
        return getattr(self.conn, "fd", None)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


_NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


def _check_host(url: str) -> None:
    """pymavlink silently drops packets to a host it cannot resolve: refuse such a URL."""
    if not url.startswith(_NETWORK_PREFIXES):
        return
    host = url.split(":", 1)[1].rsplit(":", 1)[0]
    if not host:
        return
    try:
        socket.getaddrinfo(host, None)
    except OSError as exc:
        raise LinkError(
            f"cannot resolve the host {host!r} of MAVLink link {url!r} ({exc}); use an IP "
            "address such as 127.0.0.1 or a name this machine can resolve"
        ) from None
