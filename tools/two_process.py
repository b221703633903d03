"""Fly one scenario with the plant simulator and the offboard process as two real processes.

Shared by the demo and `paper_report.py --via mavlink`: both processes are started with
`python -m plant_sim` / `python -m offboard` on a free loopback UDP port, their output is
collected (and echoed if asked), and both are stopped whatever happens.

Any controller and scenario fly, planar and 3-D: a 3-D controller (nmpc3d, mpc3d, lqr3d)
gets the plant's 3-D physics also for a planar scenario (`--physics 3d`), as the in-process
3-D loop (`closed_loop3d.py`) flies it, so the two give the same metrics.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from offboard.controllers import CONTROLLER3D_NAMES
from offboard.summary import RunSummary

REPO = Path(__file__).resolve().parents[1]


def work_dir() -> Path:
    """Where the tools run their processes and put `runs/`: the repository checkout they live
    in, else (installed, `slung-demo`) the current directory."""
    return REPO if (REPO / "pyproject.toml").is_file() else Path.cwd()


OFFBOARD_TIMEOUT_S = 240.0  # a bound far above a normal run (compiling the NMPC included)
Echo = Callable[[str, str], None]  # (process name, output line)


@dataclass(frozen=True)
class Flight:
    returncode: int
    summary: RunSummary | None
    summary_path: Path
    offboard_log: Path
    plant_log: Path
    offboard_output: str
    plant_output: str
    wall_s: float
    plant_exited_early: bool


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Process:
    def __init__(self, name: str, args: Sequence[str], echo: Echo | None) -> None:
        self.name = name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, *args],
            cwd=work_dir(),
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert self.proc.stdout is not None
        self._relay = threading.Thread(
            target=self._read, args=(self.proc.stdout, echo), daemon=True
        )
        self._relay.start()

    def _read(self, stream: IO[str], echo: Echo | None) -> None:
        for line in stream:
            self.lines.append(line)
            if echo is not None:
                echo(self.name, line.rstrip("\n"))

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM (clean exit: the process hands back and closes its log), then SIGKILL."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            if self.wait(timeout_s) is None:
                self.proc.kill()
                self.proc.wait(5.0)
        self._relay.join(5.0)
        return int(self.proc.returncode)

    @property
    def output(self) -> str:
        return "".join(self.lines)


def fly(
    scenario: str,
    controller: str,
    out_dir: Path,
    *,
    name: str = "",
    lockstep: bool = True,
    paper_timing: bool = False,
    rate_hz: float | None = None,
    duration_s: float | None = None,
    params_file: str | None = None,
    plant_params_file: str | None = None,
    echo: Echo | None = None,
    timeout_s: float = OFFBOARD_TIMEOUT_S,
    physics: str | None = None,
) -> Flight:
    """Run plant + offboard to the end of the offboard's flight; logs and summary in out_dir.

    `params_file` is the controller's (and, by default, the plant's) parameter file;
    `plant_params_file` gives the plant process its own (model mismatch). The plant's autopilot
    scales the normalised thrust to its own hover thrust (MPC_THR_HOVER right for the plant).
    `physics`: the plant's `--physics` (default: `3d` for a 3-D controller, else `auto`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = f"{name}_" if name else ""
    plant_log, offboard_log = out_dir / f"{stem}plant.mcap", out_dir / f"{stem}offboard.mcap"
    summary_path = out_dir / f"{stem}summary.json"
    port = free_udp_port()
    # The paper's scenarios start in the air at their initial state (lockstep = in-process).
    plant_args = ["-m", "plant_sim", "--link", f"udpout:127.0.0.1:{port}", "--start", "air",
                  "--scenario", scenario, "--log", str(plant_log)]  # fmt: skip
    offboard_args = ["-m", "offboard", "--connect", f"udpin:127.0.0.1:{port}",
                     "--controller", controller, "--scenario", scenario,
                     "--log", str(offboard_log), "--summary", str(summary_path)]  # fmt: skip
    if physics is None:
        physics = "3d" if controller in CONTROLLER3D_NAMES else "auto"
    plant_args += ["--physics", physics]
    if lockstep:
        plant_args.append("--lockstep")
    if paper_timing:
        offboard_args.append("--paper-timing")
    if rate_hz is not None:
        offboard_args += ["--rate", str(rate_hz)]
    if duration_s is not None:
        offboard_args += ["--duration", str(duration_s)]
    plant_file = plant_params_file if plant_params_file is not None else params_file
    if plant_file is not None:
        plant_args += ["--params", plant_file]
    if params_file is not None:
        offboard_args += ["--params", params_file]
    summary_path.unlink(missing_ok=True)
    t0 = time.monotonic()
    plant = _Process("plant", plant_args, echo)
    offboard: _Process | None = None
    rc = -1
    try:
        offboard = _Process("offboard", offboard_args, echo)
        waited = offboard.wait(timeout_s)
        rc = offboard.stop() if waited is None else waited
    finally:
        early = plant.proc.poll() is not None
        plant.stop()
        if offboard is not None:
            offboard.stop()
    summary = RunSummary.read(summary_path) if summary_path.exists() else None
    return Flight(
        returncode=rc,
        summary=summary,
        summary_path=summary_path,
        offboard_log=offboard_log,
        plant_log=plant_log,
        offboard_output=offboard.output if offboard is not None else "",
        plant_output=plant.output,
        wall_s=time.monotonic() - t0,
        plant_exited_early=early,
    )
