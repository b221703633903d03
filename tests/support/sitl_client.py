"""A ground-station-like pymavlink client on the plant's TCP server (as ArduCopter SITL's
5760), for system tests of the ArduCopter flavour: bounded waits, every message kept."""

from __future__ import annotations

import math
import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gcs_peer import GcsPeer, LoggedPlant

from mavlink_bridge.dialect import mavlink

GUIDED, LAND, GUIDED_NOGPS = 4, 9, 20


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SitlClient(GcsPeer):
    """`tcp:127.0.0.1:PORT` as system 245/190; `seen` keeps every message received."""

    unused_param = 0.0  # ArduPilot's GCSs send zeros
    integer_params = True

    def __init__(self, port: int, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:  # the plant listens once its physics is built
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"nothing listens on TCP port {port}") from None
                time.sleep(0.2)
        # the probe connection has gone; the server accepts the next client
        super().__init__(f"tcp:127.0.0.1:{port}")

    def recv(self, duration_s: float) -> list[Any]:
        """Everything that arrives within `duration_s`."""
        out = []
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None and msg.get_type() != "BAD_DATA":
                out.append(msg)
                self.seen.append(msg)
        return out

    def set_mode(self, number: int) -> Any:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(number))

    def takeoff(self, height_m: float) -> Any:
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, height_m)

    def message_interval(self, message_id: int, interval_us: float) -> Any:
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(message_id), interval_us)

    def data_stream(self, stream_id: int, rate_hz: int, start: bool = True) -> None:
        self.mav.request_data_stream_send(1, 1, stream_id, rate_hz, 1 if start else 0)

    def attitude_target(self, pitch_frd_rad: float, thrust: float) -> None:
        half = pitch_frd_rad / 2.0
        q = [math.cos(half), 0.0, math.sin(half), 0.0]
        self.mav.set_attitude_target_send(0, 1, 1, 7, q, 0.0, 0.0, 0.0, thrust)

    def stream_attitude(self, pitch_frd_rad: float, thrust: float, duration_s: float) -> None:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.attitude_target(pitch_frd_rad, thrust)
            self.recv(0.05)

    def answer_terrain(self, request: Any, height_m: int) -> int:
        """Flat terrain for every block a TERRAIN_REQUEST asks for; returns the count."""
        sent = 0
        for bit in range(56):
            if request.mask >> bit & 1:
                self.mav.terrain_data_send(
                    request.lat, request.lon, request.grid_spacing, bit, [height_m] * 16
                )
                sent += 1
        return sent


class SitlPlant(LoggedPlant):
    """`python -m plant_sim --autopilot ardupilot` on a TCP server link."""

    def __init__(self, args: list[str], port: int, log_dir: Path) -> None:
        cmd = [sys.executable, "-m", "plant_sim", "--autopilot", "ardupilot"]
        super().__init__([*cmd, "--link", f"tcpin:127.0.0.1:{port}", *args], port, log_dir)


@contextmanager
def sitl_plant(args: list[str], tmp_path: Path) -> Iterator[tuple[SitlPlant, SitlClient]]:
    """An ArduCopter-flavour plant and a client on its TCP server (first heartbeat in)."""
    port = free_tcp_port()
    proc = SitlPlant(args, port, tmp_path)
    client: SitlClient | None = None
    try:
        client = SitlClient(port)
        client.wait_for("HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout_s=30.0)
        yield proc, client
    finally:
        if client is not None:
            client.close()
        proc.stop()
