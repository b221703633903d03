"""Test harness for the plant simulator: a real `python -m plant_sim` process on loopback UDP
and a pymavlink client (MAVSDK-like GCS ids 245/190) with bounded waits."""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gcs_peer import ROOT, GcsPeer, LoggedPlant

from mavlink_bridge.dialect import mavlink
from slung_load_model import frames

__all__ = ["ROOT", "Client", "PlantProcess", "free_udp_port", "mavlink", "plant"]
PX4_OFFBOARD = 6
PX4_POSCTL = 3


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Client(GcsPeer):
    """A GCS-like pymavlink endpoint listening where the plant sends (udpin)."""

    def __init__(self, port: int) -> None:
        self.port = port
        super().__init__(f"udpin:127.0.0.1:{port}")

    def recv(self, timeout_s: float = 0.1) -> list[Any]:
        """What arrives until a read times out or the timeout has passed."""
        out = []
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, deadline - time.monotonic()))
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA":
                out.append(msg)
                self.seen.append(msg)
            if time.monotonic() >= deadline:
                break
        return out

    def expect_text(self, part: str, timeout_s: float = 5.0) -> Any:
        return self.text(part, timeout_s)

    def set_px4_mode(self, main: int, sub: int = 0) -> Any:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(main), float(sub))

    def set_ardu_mode(self, number: int) -> Any:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(number))

    def setpoint(
        self,
        theta_rad: float,
        thrust: float,
        stamp_ms: int = 0,
        *,
        q: list[float] | None = None,
        target: tuple[int, int] = (1, 1),
        type_mask: int = 7,
    ) -> None:
        qq = q if q is not None else [float(c) for c in frames.theta_to_quaternion(theta_rad)]
        self.mav.set_attitude_target_send(
            stamp_ms, target[0], target[1], type_mask, qq, 0.0, 0.0, 0.0, thrust
        )

    def stream(self, theta_rad: float, thrust: float, duration_s: float, hz: float = 20) -> None:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.setpoint(theta_rad, thrust)
            self.recv(1.0 / hz)

    def engage_px4(self, thrust: float = 0.5) -> None:
        self.stream(0.0, thrust, 1.2)
        assert self.arm().result == mavlink.MAV_RESULT_ACCEPTED
        ack = self.set_px4_mode(PX4_OFFBOARD)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED


class PlantProcess(LoggedPlant):
    def __init__(self, args: list[str], port: int, log_dir: Path) -> None:
        start = [] if "--start" in args else ["--start", "air"]  # ground: ask for it
        cmd = [sys.executable, "-m", "plant_sim", "--link", f"udpout:127.0.0.1:{port}"]
        super().__init__([*cmd, *start, *args], port, log_dir)


@contextmanager
def plant(args: list[str], tmp_path: Path) -> Iterator[tuple[PlantProcess, Client]]:
    """A plant process and a client connected to it (first heartbeat received)."""
    port = free_udp_port()
    client = Client(port)
    proc = PlantProcess(args, port, tmp_path)
    try:
        client.wait_for("HEARTBEAT", timeout_s=30.0)
        yield proc, client
    finally:
        proc.stop()
        client.close()
