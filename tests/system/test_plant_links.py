"""The plant with two links, as PX4 SITL serves an offboard computer (14540) and a ground
station (14550) at once, each on its own address, no router between: telemetry to both,
answers to the one that asked, MAVFTP refused at once (so a ground station falls back to the
parameter protocol without waiting for its FTP timeout), one flight log."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from plant_harness import Client, free_udp_port, mavlink, plant

from mavlink_bridge.autopilot_side import ftp
from mavlink_bridge.flight_log import open_flight_log

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


def _ftp_request(c: Client, opcode: int, seq: int, data: bytes = b"") -> None:
    header = ftp._HEADER.pack(seq, 0, opcode, len(data), 0, 0, 0, 0)
    c.mav.file_transfer_protocol_send(0, 1, 1, list((header + data).ljust(251, b"\0")))


def _types(messages: list[Any]) -> Counter[str]:
    return Counter(m.get_type() for m in messages)


def test_two_links_telemetry_to_both_answers_to_the_asker_and_ftp_naks(tmp_path: Path) -> None:
    gcs_port = free_udp_port()
    gcs = Client(gcs_port)
    log_path = tmp_path / "plant.mcap"
    args = ["--scenario", "damping", "--link", f"udpout:127.0.0.1:{gcs_port}",
            "--log", str(log_path)]  # fmt: skip
    try:
        with plant(args, tmp_path) as (proc, offboard):
            gcs.wait_for("HEARTBEAT", timeout_s=10.0)
            both = [_types(offboard.recv(1.2)), _types(gcs.recv(1.2))]
            for seen in both:  # the state bundle and the heartbeat reach both links
                assert seen["ATTITUDE"] >= 40 and seen["LOCAL_POSITION_NED"] >= 40
                assert seen["HEARTBEAT"] >= 1

            # the ground station downloads the parameters; the offboard link sees none of it
            gcs.mav.param_request_list_send(1, 1)
            first = gcs.wait_for("PARAM_VALUE")
            names = {first.param_id}
            deadline = time.monotonic() + 5.0
            while len(names) < first.param_count and time.monotonic() < deadline:
                names.add(gcs.wait_for("PARAM_VALUE").param_id)
            assert len(names) == first.param_count
            assert _types(offboard.recv(0.3))["PARAM_VALUE"] == 0

            # a command on the offboard link is answered there only
            ack = offboard.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            assert _types(gcs.recv(0.3))["COMMAND_ACK"] == 0

            # a changed parameter is announced on every link (as PX4 does)
            assert gcs.param_set("COM_OF_LOSS_T", 1.5).param_value == pytest.approx(1.5)
            offboard.wait_for("PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T")

            # MAVFTP: MAVProxy's parameter file is refused at once, on the asking link
            sent = time.monotonic()
            _ftp_request(gcs, ftp.OPEN_FILE_RO, seq=7, data=b"@PARAM/param.pck?withdefaults=1")
            nak = gcs.wait_for("FILE_TRANSFER_PROTOCOL", timeout_s=2.0)
            assert time.monotonic() - sent < 0.5
            seq, _, opcode, req_opcode, data = ftp.parse_reply(nak)
            assert (seq, opcode, req_opcode, data) == (8, ftp.NAK, ftp.OPEN_FILE_RO, b"\x0a")
            assert (nak.target_system, nak.target_component) == (245, 190)
            _ftp_request(gcs, ftp.RESET_SESSIONS, seq=9)
            reset = gcs.wait_for("FILE_TRANSFER_PROTOCOL", timeout_s=2.0)
            assert ftp.parse_reply(reset)[2] == ftp.ACK
            assert _types(offboard.recv(0.3))["FILE_TRANSFER_PROTOCOL"] == 0
        summary = proc.stderr()
        assert '"ftp_answers": 2' in summary
    finally:
        gcs.close()

    log = open_flight_log(log_path)
    assert f"udpout:127.0.0.1:{gcs_port}" in log.metadata["run"]["link"]
    # every request from either link is in the log, and every answer ...
    assert log.counts["/mavlink/rx/PARAM_REQUEST_LIST"] == 1
    assert log.counts["/mavlink/rx/FILE_TRANSFER_PROTOCOL"] == 2
    assert log.counts["/mavlink/tx/FILE_TRANSFER_PROTOCOL"] == 2
    # ... but telemetry once, as the primary link sent it (no duplicate stamps)
    stamps = [m.json()["time_boot_ms"] for m in log.messages(["/mavlink/tx/ATTITUDE"])]
    assert len(stamps) == len(set(stamps)) > 40
