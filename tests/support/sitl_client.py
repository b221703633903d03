"""A ground-station-like pymavlink client on the plant's TCP server (as ArduCopter SITL's
5760), for system tests of the ArduCopter flavour: bounded waits, every message kept."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mavlink_bridge.dialect import mavlink, mavutil

ROOT = Path(__file__).resolve().parents[2]
GUIDED, LAND, GUIDED_NOGPS = 4, 9, 20


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class SitlClient:
    """`tcp:127.0.0.1:PORT` as system 245/190; `seen` keeps every message received."""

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
        self.conn = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{port}", source_system=245, source_component=190, dialect="common"
        )
        self.conn.mav.robust_parsing = True
        self.mav: Any = self.conn.mav
        self.seen: list[Any] = []

    def close(self) -> None:
        self.conn.close()

    def recv(self, duration_s: float) -> list[Any]:
        out = []
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None and msg.get_type() != "BAD_DATA":
                out.append(msg)
                self.seen.append(msg)
        return out

    def wait_for(
        self,
        kind: str,
        cond: Callable[[Any], bool] = lambda m: True,
        timeout_s: float = 5.0,
        on_idle: Callable[[], None] | None = None,
    ) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if on_idle is not None:
                on_idle()
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.seen.append(msg)
            if msg.get_type() == kind and cond(msg):
                return msg
        raise TimeoutError(f"no {kind} within {timeout_s} s")

    def text(self, part: str, timeout_s: float = 5.0) -> Any:
        for m in self.seen:
            if m.get_type() == "STATUSTEXT" and part in m.text:
                return m
        return self.wait_for("STATUSTEXT", lambda m: part in m.text, timeout_s)

    def texts(self) -> list[str]:
        return [m.text for m in self.seen if m.get_type() == "STATUSTEXT"]

    def of(self, kind: str, system: int = 1) -> list[Any]:
        return [m for m in self.seen if m.get_type() == kind and m.get_srcSystem() == system]

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)

    def arm(self) -> Any:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def set_mode(self, number: int) -> Any:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(number))

    def takeoff(self, height_m: float) -> Any:
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, height_m)

    def message_interval(self, message_id: int, interval_us: float) -> Any:
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(message_id), interval_us)

    def data_stream(self, stream_id: int, rate_hz: int, start: bool = True) -> None:
        self.mav.request_data_stream_send(1, 1, stream_id, rate_hz, 1 if start else 0)

    def param_get(self, name: str, timeout_s: float = 3.0) -> Any:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)

    def param_set(self, name: str, value: float, integer: bool = True) -> Any:
        kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
        self.mav.param_set_send(1, 1, name.encode(), value, kind)
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, 3.0)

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


class SitlPlant:
    """`python -m plant_sim --autopilot ardupilot` on a TCP server link."""

    def __init__(self, args: list[str], port: int, log_dir: Path) -> None:
        self.stderr_path = log_dir / f"plant_{port}.stderr"
        self._stderr = self.stderr_path.open("wb")
        cmd = [sys.executable, "-m", "plant_sim", "--autopilot", "ardupilot"]
        cmd += ["--link", f"tcpin:127.0.0.1:{port}", *args]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stderr=self._stderr, stdout=subprocess.DEVNULL)

    def stderr(self) -> str:
        if not self._stderr.closed:
            self._stderr.flush()
        return self.stderr_path.read_text(errors="replace")

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._stderr.close()
        return int(self.proc.returncode)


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
