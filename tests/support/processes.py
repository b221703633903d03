"""Real plant and offboard processes for system tests: started with the running Python,
their output collected line by line, always stopped (SIGTERM, then SIGKILL)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from fake_autopilot import free_udp_port

REPO = Path(__file__).resolve().parents[2]


class Proc:
    """A child process whose combined output is collected line by line."""

    def __init__(self, args: list[str]) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.args = args
        self.p = subprocess.Popen(
            [sys.executable, *args], cwd=REPO, env=env, text=True,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, needle: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(needle in line for line in self.lines):
                return True
            if self.p.poll() is not None:
                self._reader.join(2.0)
                return any(needle in line for line in self.lines)
            time.sleep(0.02)
        return False

    def wait(self, timeout_s: float) -> int:
        try:
            rc = self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(
                f"{self.args[:2]} did not exit in {timeout_s} s:\n{self.text}"
            ) from None
        self._reader.join(5.0)
        return rc

    def stop(self) -> int:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(10.0)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5.0)
        self._reader.join(5.0)
        return int(self.p.returncode)

    def exit_summary(self) -> dict[str, Any]:
        """The plant's `exit: {...}` line."""
        for line in reversed(self.lines):
            if "exit: {" in line:
                return dict(json.loads(line.split("exit: ", 1)[1]))
        raise AssertionError(f"no exit summary in the plant's output:\n{self.text}")


def plant_args(port: int, scenario: str, *extra: str) -> list[str]:
    start = [] if "--start" in extra else ["--start", "air"]
    return ["-m", "plant_sim", "--link", f"udpout:127.0.0.1:{port}", "--scenario", scenario,
            *start, *extra]  # fmt: skip


def offboard_args(port: int, controller: str, *extra: str) -> list[str]:
    return ["-m", "offboard", "--connect", f"udpin:127.0.0.1:{port}", "--controller", controller,
            *extra]  # fmt: skip


def fly(
    tmp: Path, scenario: str, controller: str, *, plant_extra: tuple[str, ...] = ("--lockstep",),
    offboard_extra: tuple[str, ...] = (), timeout_s: float = 120.0,
) -> tuple[int, dict[str, Any], Proc, Proc]:  # fmt: skip
    """Run both processes to the end; returns (offboard rc, its summary, plant, offboard)."""
    port = free_udp_port()
    summary = tmp / f"summary-{port}.json"
    plant = Proc(plant_args(port, scenario, *plant_extra))
    offboard: Proc | None = None
    try:
        offboard = Proc(offboard_args(port, controller, "--scenario", scenario,
                                      "--summary", str(summary), *offboard_extra))  # fmt: skip
        rc = offboard.wait(timeout_s)
    finally:
        if offboard is not None:
            offboard.stop()
        plant.stop()
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return rc, data, plant, offboard
