"""Serial links for real: pseudo-terminal pairs (os.openpty) carry real MAVLink bytes.

A serial URL (`/dev/ttyUSB0,921600`, the form docs/offboard.md documents) opens through
pymavlink's serial link, which needs pyserial. Here the "device" is the slave side of a pty;
the test holds the master side. First the link alone (bytes both ways), then a whole lockstep
flight: the plant on one pty, the offboard on another, the test copying bytes between the two
masters as a serial cable would.
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from processes import Proc

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.errors import LinkError
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.link import MavLink

BAUD = 921600


@contextmanager
def pty_pair() -> Iterator[tuple[int, str]]:
    """(master fd, slave device path); both ends closed afterwards."""
    master, slave = os.openpty()
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


def _read_for(fd: int, seconds: float) -> bytes:
    data = b""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            data += os.read(fd, 4096)
            if data:
                return data
    return data


def test_a_serial_url_carries_mavlink_both_ways() -> None:
    with pty_pair() as (master, device):
        link = MavLink(f"{device},{BAUD}", source_system=255, source_component=190)
        try:
            peer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            heartbeat = peer.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3
            )
            os.write(master, heartbeat.pack(peer))
            received: list[object] = []
            for _ in range(20):  # bounded: 20 polls of at most 0.1 s
                received += link.poll(0.1)
                if received:
                    break
            assert [m.get_type() for m in received] == ["HEARTBEAT"]  # type: ignore[attr-defined]
            assert received[0].get_srcSystem() == 1  # type: ignore[attr-defined]
            sent = link.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            data = _read_for(master, 2.0)
            assert data == sent  # the exact bytes, no line discipline in between
            parser = mavlink.MAVLink(None)
            decoded = parser.parse_buffer(data) or []
            assert [m.get_type() for m in decoded] == ["HEARTBEAT"]
            assert decoded[0].get_srcSystem() == 255
        finally:
            link.close()


def test_a_missing_serial_device_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="cannot open MAVLink link"):
        MavLink("/dev/ttyUSB_no_such_device,921600", source_system=255, source_component=190)


class _Cable:
    """Copies bytes between two pty masters until stopped (a null-modem cable)."""

    def __init__(self, a: int, b: int) -> None:
        self.a, self.b = a, b
        self.bytes = {a: 0, b: 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        other = {self.a: self.b, self.b: self.a}
        while not self._stop.is_set():
            ready, _, _ = select.select([self.a, self.b], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:  # the slave side closed (its process exited)
                    continue
                self.bytes[fd] += len(data)
                os.write(other[fd], data)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


@pytest.mark.slow
def test_a_lockstep_flight_over_serial_links() -> None:
    with pty_pair() as (plant_master, plant_dev), pty_pair() as (offboard_master, offboard_dev):
        cable = _Cable(plant_master, offboard_master)
        plant = Proc(["-m", "plant_sim", "--link", f"{plant_dev},{BAUD}", "--scenario",
                      "hover", "--start", "air", "--lockstep"])  # fmt: skip
        offboard: Proc | None = None
        try:
            offboard = Proc(["-m", "offboard", "--connect", f"{offboard_dev},{BAUD}",
                             "--controller", "lqr", "--scenario", "hover",
                             "--duration", "3"])  # fmt: skip
            rc = offboard.wait(120.0)
        finally:
            if offboard is not None:
                offboard.stop()
            plant.stop()
            cable.stop()
        assert offboard is not None
        assert rc == ExitCode.OK, offboard.text
        assert "engaged: OFFBOARD, armed" in offboard.text
        assert "handed back" in offboard.text
        ex = plant.exit_summary()
        assert ex["engagements"] == 1 and ex["failsafes"] == 0
        assert ex["lockstep_steps"] >= 3 * 50
        assert cable.bytes[plant_master] > 0 and cable.bytes[offboard_master] > 0
