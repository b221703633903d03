"""What the test ground stations share: a pymavlink endpoint as MAVSDK's ids (system 245,
component 190) that keeps every message it receives and waits for one within a bound, and a
plant process whose stderr goes to a file and that is always stopped."""

from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mavlink_bridge.dialect import mavlink, mavutil

ROOT = Path(__file__).resolve().parents[2]


class GcsPeer:
    """`url` as system 245/190; `seen` keeps every message received."""

    # What a COMMAND_LONG's unused parameters carry (PX4 reads NaN as "unchanged").
    unused_param: float = math.nan
    # Whether `param_set` sends an INT32 unless told otherwise.
    integer_params: bool = False

    def __init__(self, url: str) -> None:
        self.conn = mavutil.mavlink_connection(
            url, source_system=245, source_component=190, dialect="common"
        )
        self.conn.mav.robust_parsing = True
        self.mav: Any = self.conn.mav
        self.seen: list[Any] = []

    def close(self) -> None:
        self.conn.close()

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

    def text(self, part: str, timeout_s: float = 5.0, *, at_start: bool = False) -> Any:
        """A STATUSTEXT containing `part` (starting with it if `at_start`), already received
        or arriving within the timeout."""

        def match(m: Any) -> bool:
            return bool(m.text.startswith(part) if at_start else part in m.text)

        for m in self.seen:
            if m.get_type() == "STATUSTEXT" and match(m):
                return m
        return self.wait_for("STATUSTEXT", match, timeout_s)

    def texts(self) -> list[str]:
        return [m.text for m in self.seen if m.get_type() == "STATUSTEXT"]

    def of(self, kind: str, system: int = 1) -> list[Any]:
        return [m for m in self.seen if m.get_type() == kind and m.get_srcSystem() == system]

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> Any:
        p = list(params) + [self.unused_param] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s)

    def arm(self) -> Any:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def param_get(self, name: str, timeout_s: float = 3.0) -> Any:
        self.mav.param_request_read_send(1, 1, name.encode(), -1)
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)

    def param_set(
        self, name: str, value: float, integer: bool | None = None, timeout_s: float = 3.0
    ) -> Any:
        as_int = self.integer_params if integer is None else integer
        kind = mavlink.MAV_PARAM_TYPE_INT32 if as_int else mavlink.MAV_PARAM_TYPE_REAL32
        self.mav.param_set_send(1, 1, name.encode(), value, kind)
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)


class LoggedPlant:
    """`python -m plant_sim ...` with its stderr in `log_dir`; `stop` always ends it."""

    def __init__(self, cmd: list[str], port: int, log_dir: Path) -> None:
        self.stderr_path = log_dir / f"plant_{port}.stderr"
        self._stderr = self.stderr_path.open("wb")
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
