"""Who a link talks to, on real loopback sockets: a udpin port is exclusive (a second process
cannot bind it, with or without SO_REUSEADDR), every message names the address it came
from, datagrams of two senders are never spliced, and a pinned link answers one peer only."""

from __future__ import annotations

import errno
import socket
from collections.abc import Iterator

import pytest
from fake_autopilot import free_udp_port

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.errors import LinkError
from mavlink_bridge.link import PORT_IN_USE, MavLink

POLL_S = 0.3


def _heartbeat_bytes(system: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    return bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mav))


@pytest.fixture
def listener() -> Iterator[tuple[MavLink, int]]:
    port = free_udp_port()
    link = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    yield link, port
    link.close()


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(POLL_S)
    return s


def test_a_second_udpin_on_the_same_port_is_refused(listener: tuple[MavLink, int]) -> None:
    _, port = listener
    with pytest.raises(LinkError, match=PORT_IN_USE):
        MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    with pytest.raises(LinkError, match=PORT_IN_USE):
        MavLink(f"udpin:0.0.0.0:{port}", source_system=1, source_component=191)
    # pymavlink's way (SO_REUSEADDR) does not share the port either
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        with pytest.raises(OSError) as info:
            other.bind(("127.0.0.1", port))
        assert info.value.errno == errno.EADDRINUSE
    finally:
        other.close()


def test_a_port_held_by_a_reuseaddr_socket_is_refused() -> None:
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        with pytest.raises(LinkError, match=PORT_IN_USE):
            MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    finally:
        holder.close()
    with pytest.raises(LinkError, match=r"not in 0\.\.65535"):
        MavLink("udpin:127.0.0.1:70000", source_system=1, source_component=191)


def test_messages_name_their_sender_and_a_pinned_link_answers_one_peer(
    listener: tuple[MavLink, int],
) -> None:
    link, port = listener
    a, b = _socket(), _socket()
    try:
        a.sendto(_heartbeat_bytes(1), ("127.0.0.1", port))
        b.sendto(_heartbeat_bytes(7), ("127.0.0.1", port))
        got = link.poll(POLL_S) + link.poll(POLL_S)
        by_system = {m.get_srcSystem(): link.source_of(m) for m in got}
        assert by_system == {1: a.getsockname(), 7: b.getsockname()}
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))
        assert a.recv(512) and b.recv(512)  # unpinned: every address that sent (pymavlink)
        link.pin_peer(a.getsockname())
        b.sendto(_heartbeat_bytes(7), ("127.0.0.1", port))  # still heard ...
        assert [link.source_of(m) for m in link.poll(POLL_S)] == [b.getsockname()]
        link.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3))
        assert a.recv(512)
        with pytest.raises(TimeoutError):  # ... but no longer answered
            b.recv(512)
    finally:
        a.close()
        b.close()


def test_a_partial_frame_of_one_sender_is_not_completed_by_another(
    listener: tuple[MavLink, int],
) -> None:
    link, port = listener
    a, b = _socket(), _socket()
    try:
        stranger = _heartbeat_bytes(7)
        b.sendto(stranger[:10], ("127.0.0.1", port))  # a frame's first half
        a.sendto(_heartbeat_bytes(1), ("127.0.0.1", port))
        got = link.poll(POLL_S) + link.poll(POLL_S)
        assert [(m.get_srcSystem(), link.source_of(m)) for m in got] == [(1, a.getsockname())]
    finally:
        a.close()
        b.close()


def test_a_tcp_link_is_left_as_pymavlink_reads_it() -> None:
    """Sender addresses are a UDP matter: TCP is one peer, and its stream is not touched."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    link = MavLink(f"tcp:127.0.0.1:{server.getsockname()[1]}", source_system=1,
                   source_component=191)  # fmt: skip
    peer, _ = server.accept()
    try:
        frame = _heartbeat_bytes(1)
        peer.sendall(frame[:10])  # a stream may split a frame anywhere
        peer.sendall(frame[10:])
        got = link.poll(POLL_S) + link.poll(POLL_S)
        assert [(m.get_srcSystem(), link.source_of(m)) for m in got] == [(1, None)]
    finally:
        peer.close()
        link.close()
        server.close()
