"""The MAVLink link: real UDP on loopback, every packet reported to the log, bad input bounded."""

from __future__ import annotations

import socket
import time
from typing import Any

import pytest

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.errors import LinkError
from mavlink_bridge.link import MavLink


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Recorder:
    def __init__(self) -> None:
        self.packets: list[tuple[str, bytes, Any]] = []

    def packet(self, direction: str, data: bytes, t_ns: int, msg: Any | None) -> None:
        self.packets.append((direction, data, msg))


def poll_until(link: MavLink, n: int, timeout_s: float = 2.0) -> list[Any]:
    got: list[Any] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += link.poll(0.05)
    return got


def test_round_trip_and_log_bytes() -> None:
    port = free_port()
    rx_log, tx_log = Recorder(), Recorder()
    server = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1, log=rx_log)
    client = MavLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=191,
                     log=tx_log)  # fmt: skip
    try:
        sent = [client.send(client.mav.heartbeat_encode(18, 8, 0, 0, 4)) for _ in range(3)]
        got = poll_until(server, 3)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * 3
        assert [m.get_srcComponent() for m in got] == [191] * 3
        assert [d for _, d, _ in tx_log.packets] == sent
        assert [d for _, d, _ in rx_log.packets] == sent  # the exact bytes, in order
        assert sent[0][0] == 0xFD  # MAVLink 2
        assert [m.get_seq() for m in got] == [0, 1, 2]
    finally:
        server.close()
        client.close()


def test_garbage_is_counted_and_a_flood_is_bounded() -> None:
    port = free_port()
    server = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(50):
            raw.sendto(b"\x00garbage\xff" * 5, ("127.0.0.1", port))
        time.sleep(0.1)
        out = server.poll(0.0, max_messages=10)
        assert out == [] and 1 <= server.stats.rx_bad <= 10  # one call reads at most 10 frames
        for _ in range(20):
            server.poll(0.0)
        assert server.stats.rx_bad > 10 and server.stats.rx_packets == 0
    finally:
        raw.close()
        server.close()


def test_unresolvable_host_and_bad_url_are_explained() -> None:
    # Each message names the URL actually given (and, for a bad host, the host in it).
    url = "udpout:no.such.host.invalid:14550"
    with pytest.raises(LinkError) as err:
        MavLink(url, source_system=1, source_component=191)
    assert f"cannot resolve the host 'no.such.host.invalid' of MAVLink link {url!r}" in str(
        err.value
    )
    url = "udpin:127.0.0.1:notaport"
    with pytest.raises(LinkError) as err:
        MavLink(url, source_system=1, source_component=191)
    assert f"cannot open MAVLink link {url!r}" in str(err.value)


def test_mavlink_module_is_the_v2_dialect() -> None:
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
