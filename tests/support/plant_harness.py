"""Test harness for the plant simulator: a real `python -m plant_sim` process on loopback UDP
and a pymavlink client (MAVSDK-like GCS ids 245/190) with bounded waits."""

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
from slung_load_model import frames

ROOT = Path(__file__).resolve().parents[2]
PX4_OFFBOARD = 6
PX4_POSCTL = 3


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Client:
    """A GCS-like pymavlink endpoint listening where the plant sends (udpin)."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=245, source_component=190, dialect="common"
        )
        self.conn.mav.robust_parsing = True
        self.mav: Any = self.conn.mav
        self.seen: list[Any] = []

    def close(self) -> None:
        self.conn.close()

    def recv(self, timeout_s: float = 0.1) -> list[Any]:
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

    def expect_text(self, part: str, timeout_s: float = 5.0) -> Any:
        """A STATUSTEXT containing `part`, already received or arriving within the timeout."""
        for m in self.seen:
            if m.get_type() == "STATUSTEXT" and part in m.text:
                return m
        return self.wait_for("STATUSTEXT", lambda m: part in m.text, timeout_s)

    def command(
        self, command: int, *params: float, timeout_s: float = 3.0, nan_unused: bool = True
    ) -> Any:
        p = list(params) + [math.nan if nan_unused else 0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)

    def arm(self) -> Any:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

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

    def param_get(self, name: str, timeout_s: float = 2.0) -> Any:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)

    def param_set(self, name: str, value: float, integer: bool = False) -> Any:
        kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
        self.mav.param_set_send(1, 1, name.encode(), value, kind)
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, 2.0)

    def engage_px4(self, thrust: float = 0.5) -> None:
        self.stream(0.0, thrust, 1.2)
        assert self.arm().result == mavlink.MAV_RESULT_ACCEPTED
        ack = self.set_px4_mode(PX4_OFFBOARD)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED


class PlantProcess:
    def __init__(self, args: list[str], port: int, log_dir: Path) -> None:
        self.stderr_path = log_dir / f"plant_{port}.stderr"
        self._stderr = self.stderr_path.open("wb")
        start = [] if "--start" in args else ["--start", "air"]  # ground: ask for it
        cmd = [sys.executable, "-m", "plant_sim", "--link", f"udpout:127.0.0.1:{port}"]
        cmd += [*start, *args]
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
