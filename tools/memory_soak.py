"""Fly a long lockstep flight (10 minutes of flight by default) and print the offboard's
memory growth per minute of flight.

    python tools/memory_soak.py                      # 10 min, LQR holding hover, with a log
    python tools/memory_soak.py --minutes 30 --controller nmpc
    python tools/memory_soak.py --controller lqr3d   # a 3-D flight (the 3-D plant, lqr3d)

The plant and the offboard run as two processes over loopback UDP in lockstep, so the flight
goes as fast as the two can compute (a 10-minute LQR flight takes about 2-3 minutes of wall
time here) and is the same flight every time. A 3-D controller (lqr3d, mpc3d, nmpc3d) flies
the hover on the 3-D plant (`--physics 3d`), so the 3-D flight record (bounded like the planar
one, offboard/flight_record3d.py) and the 3-D diagnostics are what is soaked.

At each of the offboard's progress lines (every 5 s of flight) the tool reads the offboard's
resident memory (VmRSS, /proc/PID/status); the growth is the least-squares slope of RSS
against flight time after the first minute (start-up, imports and the first log chunks are
not growth). Linux only (/proc).

Exit codes (docs/architecture.md): OK the flight ran to its end; FAILED it did not (the
offboard's exit code and last lines are printed); USAGE a bad command line.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING

from mavlink_bridge.cli_args import positive_float, usage_exit_code
from mavlink_bridge.exit_codes import ExitCode

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .two_process import free_udp_port, work_dir
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from two_process import free_udp_port, work_dir

PROGRESS = re.compile(r"^t=\s*([0-9.]+) s ")
WARM_UP_S = 60.0  # flight seconds before growth is measured
CONTROLLERS_PLANAR = ("lqr", "mpc", "nmpc")
CONTROLLERS_3D = ("lqr3d", "mpc3d", "nmpc3d")


@dataclass(frozen=True)
class MemorySample:
    t_flight_s: float
    rss_kb: int


@dataclass(frozen=True)
class SoakResult:
    returncode: int
    samples: tuple[MemorySample, ...]
    wall_s: float
    output_tail: str

    def growth_kb_per_min(self, warm_up_s: float = WARM_UP_S) -> float | None:
        """Least-squares slope of RSS over flight time after `warm_up_s` [kB per minute]."""
        pts = [(s.t_flight_s, float(s.rss_kb)) for s in self.samples if s.t_flight_s >= warm_up_s]
        if len(pts) < 3:
            return None
        n = len(pts)
        mt = sum(t for t, _ in pts) / n
        mr = sum(r for _, r in pts) / n
        var = sum((t - mt) ** 2 for t, _ in pts)
        if var == 0:
            return None
        slope_kb_s = sum((t - mt) * (r - mr) for t, r in pts) / var
        return slope_kb_s * 60.0


def rss_kb(pid: int) -> int | None:
    """Resident memory of a process [kB], None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    match = re.search(r"^VmRSS:\s+(\d+) kB", text, re.MULTILINE)
    return int(match.group(1)) if match else None


class _Child:
    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, *args], cwd=work_dir(), text=True,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        self.lines: list[str] = []
        self.samples: list[MemorySample] = []
        assert self.proc.stdout is not None
        self._reader = threading.Thread(target=self._read, args=(self.proc.stdout,), daemon=True)
        self._reader.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self.lines.append(line.rstrip("\n"))
            match = PROGRESS.match(line)
            if match:
                rss = rss_kb(self.proc.pid)
                if rss is not None:
                    self.samples.append(MemorySample(float(match.group(1)), rss))

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._reader.join(5.0)
        return int(self.proc.returncode)


def soak(minutes: float, controller: str, log_dir: Path | None, timeout_s: float) -> SoakResult:
    """Fly `minutes` of hover in lockstep; sample the offboard's RSS every 5 s of flight."""
    port = free_udp_port()
    plant_args = ["-m", "plant_sim", "--link", f"udpout:127.0.0.1:{port}", "--start", "air",
                  "--scenario", "hover", "--lockstep"]  # fmt: skip
    if controller in CONTROLLERS_3D:
        plant_args += ["--physics", "3d"]
    offboard_args = ["-m", "offboard", "--connect", f"udpin:127.0.0.1:{port}",
                     "--controller", controller, "--scenario", "hover",
                     "--duration", f"{minutes * 60.0:g}"]  # fmt: skip
    if log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
        offboard_args += ["--log", str(log_dir / "soak_offboard.mcap")]
    t0 = time.monotonic()
    plant = _Child(plant_args)
    offboard: _Child | None = None
    rc = -1
    try:
        offboard = _Child(offboard_args)
        try:
            rc = offboard.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            rc = offboard.stop()
    finally:
        if offboard is not None:
            offboard.stop()
        plant.stop()
    assert offboard is not None
    return SoakResult(rc, tuple(offboard.samples), time.monotonic() - t0,
                      "\n".join(offboard.lines[-8:]))  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python tools/memory_soak.py",
        description="Fly a long lockstep hover (plant + offboard processes) and print the "
        "offboard's memory (RSS) growth per minute of flight, measured after the first minute.",
    )
    p.add_argument("--minutes", type=positive_float, default=10.0,
                   help="minutes of flight (default 10)")  # fmt: skip
    p.add_argument(
        "--controller",
        choices=(*CONTROLLERS_PLANAR, *CONTROLLERS_3D),
        default="lqr",
        help="the controller flown (default lqr: the fastest, so the soak is quick; the "
        "record and timing memory are the same for every controller); a 3-D one (lqr3d, "
        "mpc3d, nmpc3d) flies the 3-D plant",
    )
    p.add_argument("--fit-from", type=positive_float, default=WARM_UP_S / 60.0, metavar="MIN",
                   help="measure the growth from this minute of flight on (default 1: after "
                   "start-up; later to see the bounded buffers full)")  # fmt: skip
    p.add_argument("--no-log", action="store_true",
                   help="fly without the offboard's MCAP flight log")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("runs/memory_soak"), metavar="DIR",
                   help="where the flight log goes (default runs/memory_soak)")  # fmt: skip
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    if not Path("/proc/self/status").exists():
        print("error: this tool reads /proc/PID/status (Linux only)", file=sys.stderr)
        return ExitCode.FAILED
    timeout_s = 120.0 + 60.0 * args.minutes  # lockstep is faster than real time; a bound
    log_dir = None if args.no_log else args.out
    plant = "the 3-D plant" if args.controller in CONTROLLERS_3D else "the planar plant"
    print(f"flying {args.minutes:g} min of hover with {args.controller} on {plant} in lockstep ...")
    result = soak(args.minutes, args.controller, log_dir, timeout_s)
    for s in result.samples:
        if s.t_flight_s % 60.0 < 1e-6:
            print(f"  t = {s.t_flight_s / 60.0:4.1f} min  RSS {s.rss_kb / 1024.0:7.2f} MB")
    fit_from_s = args.fit_from * 60.0
    growth = result.growth_kb_per_min(fit_from_s)
    if result.returncode != ExitCode.OK:
        print(f"error: the offboard exited {result.returncode}:\n{result.output_tail}")
        return ExitCode.FAILED
    if growth is None:
        print(f"error: too few memory samples after {fit_from_s:.0f} s (fly longer)")
        return ExitCode.FAILED
    first = next((s for s in result.samples if s.t_flight_s >= fit_from_s), result.samples[0])
    last = result.samples[-1]
    print(
        f"memory: offboard RSS {first.rss_kb / 1024.0:.2f} MB at {first.t_flight_s:.0f} s, "
        f"{last.rss_kb / 1024.0:.2f} MB at {last.t_flight_s:.0f} s of flight; growth "
        f"{growth:+.1f} kB/min (least squares over the samples from {fit_from_s:.0f} s on); "
        f"{result.wall_s:.0f} s wall time"
    )
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
