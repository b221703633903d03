"""The demo: the plant simulator and the offboard NMPC as two processes over loopback UDP.

    python tools/demo.py (or slung-demo) [--realtime] [--controller nmpc|mpc|lqr] [--paper-timing]
                         [--duration S] [--out DIR]

Flies the damping scenario (the load released 75 deg from hanging) in lockstep by default
(deterministic, a 30 s flight in seconds of wall time; `--realtime` flies it on the wall
clock), prints both processes' progress, then the summary, the MCAP flight logs, a PNG
plot of the flight and a Foxglove 3-D copy of the plant's log with the NMPC's predicted
path (`flight.foxglove.mcap`: open it in Foxglove with docs/foxglove-layout.json) and an
animation of the flight (`flight.gif`, 10 frames a second).
Everything goes to `runs/demo-<timestamp>/`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.output_paths import OutputPathError, check_output_dir

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .two_process import fly, work_dir
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from two_process import fly, work_dir

DEMO_GIF_FPS = 10  # keeps the demo's animation quick to render (a 30 s flight in ~300 frames)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])  # prog: demo.py or slung-demo
    p.add_argument("--realtime", action="store_true", help="fly on the wall clock, not lockstep")
    p.add_argument("--controller", default="nmpc", choices=("nmpc", "mpc", "lqr"))
    p.add_argument("--paper-timing", action="store_true", help="re-solve every 1/3 s")
    p.add_argument("--scenario", default="damping")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: scenario's)")
    p.add_argument("--out", type=Path, default=None, help="output directory")
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    out = (a.out or work_dir() / "runs" / time.strftime("demo-%Y%m%d-%H%M%S")).resolve()
    mode = "real time" if a.realtime else "lockstep"
    try:
        check_output_dir(out, "--out")
    except OutputPathError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return ExitCode.FILE
    print(f"demo: {a.scenario} scenario, {a.controller}, {mode}, over loopback UDP")
    print(f"demo: outputs in {out}")

    def echo(name: str, line: str) -> None:
        print(f"[{name:<8}] {line}", flush=True)

    flight = fly(a.scenario, a.controller, out, lockstep=not a.realtime,
                 paper_timing=a.paper_timing, duration_s=a.duration, echo=echo)  # fmt: skip
    if flight.plant_exited_early:
        print("demo: the plant simulator exited before the offboard process; see its output")
    if flight.returncode != 0 or flight.summary is None:
        print(f"demo: the offboard process failed (status {flight.returncode}); see above")
        return flight.returncode or ExitCode.FAILED
    plot_path, scene_path, gif_path = (
        out / "flight.png",
        out / "flight.foxglove.mcap",
        out / "flight.gif",
    )
    logs = [str(flight.plant_log), "--offboard", str(flight.offboard_log)]
    plot = _replay(["plot", str(flight.offboard_log), "-o", str(plot_path)], 120)
    scene = _replay(["foxglove", *logs, "--out", str(scene_path)], 120)
    gif = _replay(["animate", *logs, "--out", str(gif_path), "--fps", str(DEMO_GIF_FPS)], 300)
    summary = flight.summary
    print("\n=== demo summary ===")
    print(summary.to_json(), end="")
    print(f"wall time: {flight.wall_s:.1f} s for {summary.duration_s:.1f} s of flight ({mode})")
    print(f"flight logs: {flight.offboard_log}")
    print(f"             {flight.plant_log}")
    outputs = (
        ("plot:        ", "plot", plot, plot_path, ""),
        (
            "3-D view:    ",
            "3-D view",
            scene,
            scene_path,
            " (Foxglove; layout docs/foxglove-layout.json)",
        ),
        ("animation:   ", "animation", gif, gif_path, ""),
    )
    for label, name, run, path, note in outputs:
        if run.returncode != 0 or not path.exists():
            print(f"{name} failed: {run.stderr.strip() or run.stdout.strip()}")
            return ExitCode.FAILED
        print(f"{label}{path}{note}")
    return ExitCode.OK


def _replay(args: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    """`slung-replay ARGS` in a child process (its output kept for the error message)."""
    cmd = [sys.executable, "-m", "mavlink_bridge.replay", *args]
    return subprocess.run(cmd, cwd=work_dir(), capture_output=True, text=True, timeout=timeout_s)


if __name__ == "__main__":
    raise SystemExit(main())
