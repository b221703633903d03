"""TCP server links (`tcpin:`), as ArduCopter SITL serves 5760 / 5762: real sockets on
loopback, one client at a time per port, the port free again as soon as a client goes, and
several ports as several links of one vehicle."""

from __future__ import annotations

import socket
import time
from typing import Any

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.link import MavLink
from mavlink_bridge.multilink import MultiLink


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _client(port: int) -> MavLink:
    return MavLink(f"tcp:127.0.0.1:{port}", source_system=245, source_component=190)


def _pump(server: MavLink | MultiLink, clients: list[MavLink], kind: str, n: int = 1) -> list[Any]:
    """Poll the server (it accepts and reads) and the clients until they hold n of `kind`."""
    got: list[Any] = []
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and len(got) < n:
        server.poll_from(0.01) if isinstance(server, MultiLink) else server.poll(0.01)
        for c in clients:
            got += [m for m in c.poll(0.01) if m.get_type() == kind]
    return got


def _heartbeat(link: MavLink | MultiLink) -> Any:
    return link.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR,
                                     mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)  # fmt: skip


def test_a_client_that_goes_frees_the_port_for_the_next() -> None:
    port = free_tcp_port()
    server = MavLink(f"tcpin:127.0.0.1:{port}", source_system=1, source_component=1)
    try:
        assert not server.has_peer
        server.send(_heartbeat(server))  # nobody there: dropped, no error
        first = _client(port)
        deadline = time.monotonic() + 5.0
        while not server.has_peer and time.monotonic() < deadline:
            server.poll(0.02)
        assert server.has_peer
        server.send(_heartbeat(server))
        assert _pump(server, [first], "HEARTBEAT")
        first.send(first.mav.ping_encode(1, 7, 0, 0))
        got: list[Any] = []
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            got = [m for m in server.poll(0.02) if m.get_type() == "PING"]
        assert got and got[0].seq == 7 and got[0].get_srcSystem() == 245
        first.close()
        deadline = time.monotonic() + 5.0
        while server.has_peer and time.monotonic() < deadline:  # the EOF frees the port
            server.poll(0.02)
        assert not server.has_peer
        second = _client(port)
        try:
            deadline = time.monotonic() + 5.0
            received: list[Any] = []
            while not received and time.monotonic() < deadline:
                server.poll(0.02)
                server.send(_heartbeat(server))
                received = [m for m in second.poll(0.02) if m.get_type() == "HEARTBEAT"]
            assert received and received[0].get_srcSystem() == 1
        finally:
            second.close()
    finally:
        server.close()


def test_two_tcp_server_ports_are_two_links_of_one_vehicle() -> None:
    ports = (free_tcp_port(), free_tcp_port())
    vehicle = MultiLink([f"tcpin:127.0.0.1:{p}" for p in ports], source_system=1,
                        source_component=1)  # fmt: skip
    clients = [_client(p) for p in ports]
    try:
        deadline = time.monotonic() + 5.0
        while not all(link.has_peer for link in vehicle.links) and time.monotonic() < deadline:
            vehicle.poll_from(0.02)
        vehicle.send(_heartbeat(vehicle))  # to every link
        for c in clients:
            assert _pump(vehicle, [c], "HEARTBEAT")
        # an answer goes to one link only
        vehicle.send_to(1, vehicle.mav.ping_encode(5, 9, 245, 190))
        assert _pump(vehicle, [clients[1]], "PING")
        assert not [m for m in clients[0].poll(0.2) if m.get_type() == "PING"]
        # frames of another system are routed as they are, to every link
        other = mavlink.MAVLink(None, srcSystem=2, srcComponent=35)
        msg = other.heartbeat_encode(mavlink.MAV_TYPE_AIRSHIP, mavlink.MAV_AUTOPILOT_INVALID,
                                     0, 0, 0)  # fmt: skip
        vehicle.route(bytes(msg.pack(other)), msg)
        for c in clients:
            beats = _pump(vehicle, [c], "HEARTBEAT")
            deadline = time.monotonic() + 5.0
            while not any(m.get_srcSystem() == 2 for m in beats) and time.monotonic() < deadline:
                beats += [m for m in c.poll(0.02) if m.get_type() == "HEARTBEAT"]
            routed = [m for m in beats if m.get_srcSystem() == 2]
            assert routed and routed[0].get_srcComponent() == 35
    finally:
        for c in clients:
            c.close()
        vehicle.close()
