"""Several links of one vehicle (`MultiLink`, over real loopback UDP sockets) and the
vehicle-side MAVFTP answers (`autopilot_side.ftp`)."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from plant_harness import free_udp_port

from mavlink_bridge.autopilot_side import ftp
from mavlink_bridge.dialect import mavlink, mavutil
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.multilink import MultiLink


def _request(opcode: int, seq: int = 41, session: int = 3, target: tuple[int, int] = (1, 1),
             data: bytes = b"@PARAM/param.pck") -> Any:  # fmt: skip
    header = ftp._HEADER.pack(seq, session, opcode, len(data), 0, 0, 0, 0)
    payload = (header + data).ljust(ftp.PAYLOAD_LEN, b"\0")
    msg = mavlink.MAVLink_file_transfer_protocol_message(0, *target, list(payload))
    sender = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(sender)))


@pytest.mark.parametrize(
    ("opcode", "reply", "error"),
    [
        (ftp.OPEN_FILE_RO, ftp.NAK, ftp.ERR_FILE_NOT_FOUND),  # MAVProxy's @PARAM/param.pck
        (ftp.LIST_DIRECTORY, ftp.NAK, ftp.ERR_FILE_NOT_FOUND),  # QGC's first request
        (ftp.LIST_DIRECTORY_WITH_TIME, ftp.NAK, ftp.ERR_FILE_NOT_FOUND),
        (ftp.CREATE_FILE, ftp.NAK, ftp.ERR_FILE_NOT_FOUND),
        (ftp.BURST_READ_FILE, ftp.NAK, ftp.ERR_INVALID_SESSION),
        (ftp.READ_FILE, ftp.NAK, ftp.ERR_INVALID_SESSION),
        (ftp.TERMINATE_SESSION, ftp.ACK, None),
        (ftp.RESET_SESSIONS, ftp.ACK, None),
        (99, ftp.NAK, ftp.ERR_UNKNOWN_COMMAND),
    ],
)
def test_ftp_answers_at_once_as_a_vehicle_without_files(
    opcode: int, reply: int, error: int | None
) -> None:
    answer = ftp.answer_ftp(_request(opcode), system_id=1, component_id=1)
    assert answer is not None
    assert (answer.target_system, answer.target_component) == (255, 190)
    seq, session, got_opcode, req_opcode, data = ftp.parse_reply(answer)
    assert (seq, session, got_opcode, req_opcode) == (42, 3, reply, opcode)
    assert data == (b"" if error is None else bytes([error]))
    assert len(answer.payload) == ftp.PAYLOAD_LEN


def test_ftp_leaves_other_messages_and_other_vehicles_alone() -> None:
    assert ftp.answer_ftp(_request(ftp.OPEN_FILE_RO, target=(2, 1)), 1, 1) is None
    assert ftp.answer_ftp(_request(ftp.OPEN_FILE_RO, target=(1, 100)), 1, 1) is None
    assert ftp.answer_ftp(_request(ftp.OPEN_FILE_RO, target=(0, 0)), 1, 1) is not None
    heartbeat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    assert ftp.answer_ftp(heartbeat, 1, 1) is None
    wrapped = _request(ftp.OPEN_FILE_RO, seq=0xFFFF)
    assert ftp.parse_reply(ftp.answer_ftp(wrapped, 1, 1))[0] == 0  # the sequence wraps


class _Peer:
    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common"
        )

    def drain(self, timeout_s: float = 0.3) -> list[Any]:
        out, deadline = [], time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is not None and m.get_type() != "BAD_DATA":
                out.append(m)
        return out


def test_telemetry_goes_to_every_link_answers_to_the_one_that_asked(tmp_path: Path) -> None:
    ports = [free_udp_port(), free_udp_port()]
    peers = [_Peer(p) for p in ports]
    log_path = tmp_path / "links.mcap"
    log = FlightLogWriter(log_path, process="t", link_name="two links")
    links = MultiLink([f"udpout:127.0.0.1:{p}" for p in ports], source_system=1,
                      source_component=1, log=log)  # fmt: skip
    try:
        for k in range(5):
            links.send(mavlink.MAVLink_attitude_message(k, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0))
        got = [Counter(m.get_type() for m in p.drain()) for p in peers]
        assert got == [{"ATTITUDE": 5}, {"ATTITUDE": 5}]
        # each link its own sequence numbers, from 0
        links.send_to(1, mavlink.MAVLink_command_ack_message(512, 0, 0, 0, 255, 190))
        (ack,) = peers[1].drain()
        assert ack.get_type() == "COMMAND_ACK" and ack.get_seq() == 5
        assert peers[0].drain(0.2) == []
        # what each peer sends comes back tagged with its link
        peers[1].conn.mav.ping_send(1, 9, 0, 0)
        peers[0].conn.mav.ping_send(2, 8, 0, 0)
        received: list[tuple[int, Any]] = []
        deadline = time.monotonic() + 2.0
        while len(received) < 2 and time.monotonic() < deadline:
            received += links.poll_from(0.05)
        assert sorted((i, m.seq) for i, m in received) == [(0, 8), (1, 9)]
        assert links.stats.rx_packets == 2 and links.stats.tx_packets == 11
    finally:
        links.close()
        log.close()
        for p in peers:
            p.conn.close()
    read = open_flight_log(log_path)
    # the broadcasts once (the primary link's copies), the answer, both pings
    assert read.counts["/mavlink/tx/ATTITUDE"] == 5
    assert read.counts["/mavlink/tx/COMMAND_ACK"] == 1
    assert read.counts["/mavlink/rx/PING"] == 2


def test_one_link_polls_as_the_link_does() -> None:
    port = free_udp_port()
    peer = _Peer(port)
    links = MultiLink([f"udpout:127.0.0.1:{port}"], source_system=1, source_component=1)
    try:
        links.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
        assert [m.get_type() for m in peer.drain()] == ["HEARTBEAT"]
        peer.conn.mav.ping_send(3, 7, 0, 0)
        deadline = time.monotonic() + 2.0
        got: list[tuple[int, Any]] = []
        while not got and time.monotonic() < deadline:
            got = links.poll_from(0.05)
        assert [(i, m.get_type()) for i, m in got] == [(0, "PING")]
        assert links.url == f"udpout:127.0.0.1:{port}"
    finally:
        links.close()
        peer.conn.close()
    with pytest.raises(ValueError):
        MultiLink([], source_system=1, source_component=1)
