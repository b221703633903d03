"""A MAVLink 2 link chosen by URL, with every packet handed to an optional packet log.

URLs are pymavlink's: ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to),
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a serial device (``/dev/ttyUSB0[,BAUD]``).
The same interface serves a live link and a replayed log (see `replay`).

A ``tcpin:HOST:PORT`` link is a TCP server, as ArduPilot SITL serves its SERIAL0 / SERIAL1
(5760, 5762): one client at a time per port; when the client goes, the port listens again
for the next (pymavlink would keep the dead socket until a write fails). Several ports are
several links (`MultiLink`).

Who is talking (docs/security.md): a ``udpin`` socket is bound exclusively (pymavlink sets
SO_REUSEADDR, which lets a second process bind the same port and receive its traffic; here a
second bind fails with "port in use by another process"); on UDP every received message
carries the address of the datagram it came from (`source_of`), and `pin_peer` sends from
then on to that one address only (pymavlink's udpin answers every address that ever sent).
With a `SigningSession` every frame sent is signed and every frame received must be signed
with the same key; the refused ones are counted by reason in `stats`.
"""

from __future__ import annotations

import contextlib
import errno
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from .dialect import mavlink, mavutil
from .errors import LinkError
from .signing import Signer, SigningSession, Verdict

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
    rx_unsigned: int = 0  # with signing: refused, no signature (or MAVLink 1)
    rx_bad_signature: int = 0  # with signing: refused, signed with another key or altered
    rx_replayed: int = 0  # with signing: refused, a timestamp already used (a replay)

    @property
    def rx_refused(self) -> int:
        """Frames refused by the signing check, whatever the reason."""
        return self.rx_unsigned + self.rx_bad_signature + self.rx_replayed

    def add(self, other: LinkStats) -> None:
        for name in (
            "rx_packets", "rx_bad", "rx_mavlink1", "tx_packets",
            "rx_unsigned", "rx_bad_signature", "rx_replayed",
        ):  # fmt: skip
            setattr(self, name, getattr(self, name) + getattr(other, name))


Address = tuple[str, int]
_SOURCE_ATTR = "_slung_source_address"
PORT_IN_USE = "port in use by another process"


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
        signing: SigningSession | None = None,
        link_id: int = 0,
    ) -> None:
        self.url = url
        self.log = log
        self._clock_ns = clock_ns
        self.stats = LinkStats()
        self._pinned: Address | None = None
        self._rx_address: Address | None = None
        _check_host(url)
        _check_udpin_free(url)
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
        self._udp_socket: socket.socket | None = None
        if isinstance(self.conn, mavutil.mavudp):  # not TCP, serial or a log
            self._udp_socket = self.conn.port
        if self._udp_socket is not None:
            if getattr(self.conn, "udp_server", False):
                # bound: from now on no other socket can bind this port (see module docstring)
                self._udp_socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
            self.conn.recv = self._recv_datagram  # remembers each datagram's sender
        if isinstance(self.conn, mavutil.mavtcpin):
            self.conn.recv = self._recv_tcp_server  # back to listening when a client goes
        self.signing = signing
        self.signer: Signer | None = None
        if signing is not None:
            self.signer = signing.signer(link_id)
            self.signer.attach(self.conn.mav)

    # -- who is talking ----------------------------------------------------------------------
    def _recv_datagram(self, n: int | None = None) -> bytes:
        """pymavlink's UDP receive, keeping the sender: one datagram's bytes are never
        parsed together with another sender's (a partial frame left by one is dropped)."""
        sock = self._udp_socket
        assert sock is not None
        try:
            data, address = sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b""
        address = (str(address[0]), int(address[1]))
        mav = self.conn.mav
        if address != self._rx_address and mav.buf_len() > 0:
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self._rx_address = address
        if self.conn.udp_server and self._pinned is None:
            self.conn.clients.add(address)
            self.conn.clients_last_alive[address] = time.time()
        return data

    def _recv_tcp_server(self, n: int | None = None) -> bytes:
        """pymavlink's TCP-server receive, but a client that closes its end (EOF) frees the
        port for the next client at once, and its partial frame is dropped."""
        conn = self.conn
        if conn.port is None:
            try:
                conn.port, _ = conn.listen.accept()
            except OSError:
                return b""
            conn.port.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.port.setblocking(False)
            conn.fd = conn.port.fileno()
        try:
            data = conn.port.recv(n or 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # the client closed (or reset) the connection
            self._drop_tcp_client()
        return bytes(data)

    def _drop_tcp_client(self) -> None:
        conn = self.conn
        with contextlib.suppress(OSError):
            conn.port.close()
        conn.port = None
        conn.fd = conn.listen.fileno()
        mav = conn.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    @property
    def has_peer(self) -> bool:
        """False for a TCP server with no client connected (what it sends is dropped)."""
        if isinstance(self.conn, mavutil.mavtcpin):
            return self.conn.port is not None
        return True

    @staticmethod
    def source_of(msg: Any) -> Address | None:
        """The (host, port) a message came from (UDP links), None where there is none."""
        address = getattr(msg, _SOURCE_ATTR, None)
        return address if isinstance(address, tuple) else None

    def pin_peer(self, address: Address | None) -> None:
        """Send to `address` only from now on (a udpin link's engaged peer)."""
        self._pinned = address
        if address is not None and getattr(self.conn, "udp_server", False):
            self.conn.clients = {address}
            self.conn.clients_last_alive = {address: time.time()}

    @property
    def pinned_peer(self) -> Address | None:
        return self._pinned

    # -- sending -----------------------------------------------------------------------------
    def send(self, msg: Any) -> bytes:
        """Encode and send one message (MAVLink 2, this link's system/component ids)."""
        mav = self.conn.mav
        if self.signer is not None:
            self.signer.before_send()
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        if self.log is not None:
            self.log.packet("tx", buf, self._clock_ns(), msg)
        self._write(buf)
        self.stats.tx_packets += 1
        if self.signing is not None:
            self.signing.save_if_due()
        return buf

    def _write(self, buf: bytes) -> None:
        if self._pinned is not None and self._udp_socket is not None:
            with contextlib.suppress(OSError):
                self._udp_socket.sendto(buf, self._pinned)
            return
        if isinstance(self.conn, mavutil.mavtcpin):
            self._write_tcp_server(buf)
            return
        self.conn.write(buf)

    def _write_tcp_server(self, buf: bytes) -> None:
        """To the connected client, if any; a client gone (reset, broken pipe) frees the port.
        A client too slow to take the bytes loses them (the socket is non-blocking), as a
        radio link would."""
        port = self.conn.port
        if port is None:
            return
        try:
            port.send(buf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop_tcp_client()

    def send_raw(self, data: bytes, msg: Any | None = None) -> None:
        """Send bytes as they are (replay; another system's frames a vehicle routes); logged
        as tx, with `msg` as its decoded message if given."""
        if self.log is not None:
            self.log.packet("tx", data, self._clock_ns(), msg)
        self._write(data)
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
                self._count_bad(msg)
                if self.log is not None:
                    self.log.packet("rx", bytes(msg.data), t_ns, None)
                continue
            raw = bytes(msg.get_msgbuf())
            self.stats.rx_packets += 1
            if raw and raw[0] == MAVLINK_V1_MAGIC:
                self.stats.rx_mavlink1 += 1
            if self.log is not None:
                self.log.packet("rx", raw, t_ns, msg)
            if self._rx_address is not None:
                setattr(msg, _SOURCE_ATTR, self._rx_address)
            out.append(msg)
        return out

    def _count_bad(self, msg: Any) -> None:
        if self.signer is None or getattr(msg, "reason", "") != "Invalid signature":
            self.stats.rx_bad += 1
            return
        verdict = self.signer.take_verdict()
        if verdict is Verdict.REPLAYED:
            self.stats.rx_replayed += 1
        elif verdict is Verdict.BAD_SIGNATURE:
            self.stats.rx_bad_signature += 1
        else:
            self.stats.rx_unsigned += 1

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
        if self.signing is not None:
            self.signing.save_quietly()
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


def _check_udpin_free(url: str) -> None:
    """A udpin port another socket holds (with or without SO_REUSEADDR) is refused."""
    if not url.startswith("udpin:"):
        return
    host, _, port = url[len("udpin:") :].rpartition(":")
    try:
        number = int(port)
    except ValueError:
        return  # pymavlink's own error names the URL
    if not 0 <= number <= 65535:
        raise LinkError(f"MAVLink link {url!r}: port {number} is not in 0..65535")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", number))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(
                f"cannot listen on {url!r}: {PORT_IN_USE} (another offboard process or "
                "ground station is bound to it; stop it or choose another port)"
            ) from None
        raise LinkError(f"cannot listen on {url!r}: {exc.strerror}") from None
    finally:
        probe.close()
