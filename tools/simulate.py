"""In-process closed loop of one scenario and one controller: plant physics + controller.

No sockets, as fast as the machine allows:

    python tools/simulate.py --scenario damping --controller nmpc --plot damping.png

The summary JSON has the same schema as the offboard process's `--summary`. The plant may
differ from what the controller predicts (`--plant-params`, `--plant-set`; docs/campaigns.md):

    python tools/simulate.py --scenario hover --controller lqr --plant-set physics.load_mass_kg=1.3

In 3-D (issue 11; docs/three-d.md) a 3-D controller (nmpc3d, mpc3d, lqr3d) flies the 3-D
plant (`closed_loop3d.py`) on any scenario, a planar one in the x-z plane; a planar controller
cannot fly a 3-D scenario (exit code CONFIG). The summary then has the 3-D metrics filled
(rms_xy_m, max_swing_deg, swing_settle_s) and `--plot` draws a top view and the swing:

    python tools/simulate.py --scenario figure8 --controller nmpc3d --summary F.json --plot F.png
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.output_paths import OutputPathError, check_output_file
from offboard.controllers import CONTROLLER3D_NAMES, CONTROLLER_NAMES, ControllerOptionError
from offboard.summary import RunSummary, format_summary
from slung_load_model import (
    ModelError,
    Params,
    Scenario,
    load_params,
    load_scenario,
    scenario_names,
)

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop import ClosedLoopResult, run_closed_loop
    from .closed_loop3d import run_closed_loop3d
    from .plant_params import add_plant_arguments, differences, plant_params
    from .plot3d import plot_result3d
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop import ClosedLoopResult, run_closed_loop
    from closed_loop3d import run_closed_loop3d
    from plant_params import add_plant_arguments, differences, plant_params
    from plot3d import plot_result3d


def plot_result(result: ClosedLoopResult, path: Path, hover_n: float | None = None) -> Path:
    """The in-process flight in the replay plot's style (`mavlink_bridge.replay.style`): state
    solid, commands dashed, reference dotted, t = 0 the engagement (the loop starts engaged)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from mavlink_bridge.replay import style

    t = result.t_s
    z_ref = [result.scenario.reference_at(float(ti))[1] for ti in t]
    with style.figure_style():
        fig, ax = plt.subplots(5, 1, figsize=(9, 10), sharex=True)
        ax[0].plot(t, result.x_ref_m, label="x reference", **style.REFERENCE_LINE)
        ax[0].plot(t, result.states[:, 0], label="x", **style.STATE_LINE)
        ax[0].set_ylabel("x north [m]")
        ax[1].plot(t, z_ref, label="z reference", **style.REFERENCE_LINE)
        ax[1].plot(t, result.states[:, 1], label="z", **style.STATE_LINE)
        ax[1].set_ylabel("z up [m]")
        ax[2].axhline(0.0, label="reference (hanging)", **style.REFERENCE_LINE)
        ax[2].plot(t, np.degrees(result.states[:, 4]), label="phi", **style.STATE_LINE)
        ax[2].axhspan(-5, 5, color=style.APPLIED, alpha=0.08)
        ax[2].set_ylabel("load angle [deg]")
        ax[3].plot(t, np.degrees(result.theta_rad), label="theta", **style.STATE_LINE)
        ax[3].plot(t, np.degrees(result.theta_cmd_rad), label="theta command",
                   **style.SETPOINT_LINE)  # fmt: skip
        ax[3].set_ylabel("pitch [deg]")
        if hover_n is not None:
            ax[4].axhline(hover_n, label="hover thrust", **style.REFERENCE_LINE)
        ax[4].plot(t, result.thrust_cmd_n, label="thrust command", **style.SETPOINT_LINE)
        ax[4].set_ylabel("thrust [N]")
        ax[4].set_xlabel("t since engagement [s]")
        for a in ax:
            style.mark_engagement(a)
            a.legend(loc="upper right")
        fig.suptitle(f"{result.scenario.name} / {result.controller} (in-process)")
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="Run one scenario with one controller in process (plant physics with the "
        "inner PID at 1 kHz + the controller at --rate), as fast as the machine allows.",
    )
    p.add_argument(
        "--scenario",
        required=True,
        help=f"scenario name ({', '.join(scenario_names())}) or a .toml file",
    )
    p.add_argument(
        "--controller",
        required=True,
        choices=CONTROLLER_NAMES + CONTROLLER3D_NAMES,
        help="planar (nmpc, mpc, lqr: planar scenarios only) or 3-D (nmpc3d, mpc3d, lqr3d: "
        "any scenario, a planar one in the x-z plane)",
    )
    p.add_argument("--duration", type=float, help="seconds to simulate (default: the scenario's)")
    p.add_argument("--rate", type=float, default=50.0, help="control rate [Hz] (default 50)")
    p.add_argument(
        "--paper-timing",
        action="store_true",
        help="re-solve every 1/3 s as the paper does, holding the command in between",
    )
    p.add_argument(
        "--params",
        help="the controller's parameter file (default: the packaged Table I values); the "
        "plant flies the same unless --plant-params / --plant-set say otherwise",
    )
    add_plant_arguments(p)
    p.add_argument(
        "--float64",
        action="store_true",
        help="skip the MAVLink float32 rounding (by default telemetry and setpoints "
        "pass through the wire's encoders, as in a lockstep two-process flight, planar and "
        "3-D alike)",
    )
    p.add_argument("--solver", help="NMPC/MPC solver name (default: the measured fastest)")
    p.add_argument(
        "--adapt-cable",
        action="store_true",
        help="nmpc only: estimate the cable length in flight and predict with it, starting "
        "from --params (docs/controllers.md, 'Adaptation')",
    )
    p.add_argument("--summary", type=Path, help="write the summary JSON here")
    p.add_argument(
        "--plot",
        type=Path,
        help="write a PNG here: x, phi, pitch and thrust (3-D: a top view, North up, with the "
        "reference, the swing magnitude and azimuth, roll, pitch and thrust)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = load_params(args.params)
        plant = plant_params(params, args.plant_params, args.plant_set)
        scenario = load_scenario(args.scenario)
    except ModelError as exc:
        print(f"simulate.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    if args.rate <= 0 or (args.duration is not None and args.duration <= 0):
        print("simulate.py: --rate and --duration must be positive", file=sys.stderr)
        return ExitCode.USAGE
    try:  # before the run, not after it
        for option, path in (("--summary", args.summary), ("--plot", args.plot)):
            if path:
                check_output_file(Path(path), option)
    except OutputPathError as exc:
        print(f"simulate.py: error: {exc}", file=sys.stderr)
        return ExitCode.FILE
    three_d = args.controller in CONTROLLER3D_NAMES
    if scenario.is_3d and not three_d:
        print(
            f"simulate.py: scenario {scenario.name!r} is 3-D; the planar controller "
            f"{args.controller!r} cannot fly it: choose one of {', '.join(CONTROLLER3D_NAMES)}",
            file=sys.stderr,
        )
        return ExitCode.CONFIG
    has_solver = not args.controller.startswith("lqr")
    options: dict[str, Any] = {"solver": args.solver} if args.solver and has_solver else {}
    if args.adapt_cable:
        options["adapt_cable"] = True

    def progress(t: float, total: float) -> None:
        if not args.quiet:
            print(f"\r  t = {t:5.1f} / {total:.1f} s", end="", file=sys.stderr, flush=True)

    fly = _fly3d if three_d else _fly
    try:
        summary, wall_s, t_end_s, write_plot = fly(args, params, plant, scenario, options, progress)
    except ControllerOptionError as exc:  # raised when the controller is built, before flying
        print(f"simulate.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    if not args.quiet:
        print(f"\r  done: {t_end_s:.1f} s simulated in {wall_s:.2f} s wall", file=sys.stderr)
    for line in differences(params, plant):
        print(f"plant differs: {line}")
    if plant != params:
        calibration = "controller's mass" if args.uncalibrated_hover else "plant's mass"
        print(f"plant hover throttle calibrated for the {calibration}")
    print(format_summary(summary))
    if args.summary:
        print(f"summary: {summary.write(args.summary)}")
    if args.plot:
        print(f"plot: {write_plot(args.plot)}")
    return ExitCode.OK


Flight = tuple[RunSummary, float, float, Callable[[Path], Path]]


def _loop_options(
    args: argparse.Namespace, plant: Params, options: dict[str, Any],
    progress: Callable[[float, float], None],
) -> dict[str, Any]:  # fmt: skip
    """The keyword arguments the planar and the 3-D closed loops share."""
    return {
        "duration_s": args.duration,
        "rate_hz": args.rate,
        "paper_timing": args.paper_timing,
        "controller_options": options,
        "progress": progress,
        "wire": not args.float64,
        "plant_params": plant,
        "hover_calibrated": not args.uncalibrated_hover,
    }


def _fly(
    args: argparse.Namespace, params: Params, plant: Params, scenario: Scenario,
    options: dict[str, Any], progress: Callable[[float, float], None],
) -> Flight:  # fmt: skip
    """A planar controller on the planar plant."""
    result = run_closed_loop(
        params, scenario, args.controller, **_loop_options(args, plant, options, progress)
    )

    def write_plot(path: Path) -> Path:
        return plot_result(result, path, params.physics.hover_thrust_n)

    return result.summary(), result.wall_s, float(result.t_s[-1]), write_plot


def _fly3d(
    args: argparse.Namespace, params: Params, plant: Params, scenario: Scenario,
    options: dict[str, Any], progress: Callable[[float, float], None],
) -> Flight:  # fmt: skip
    """A 3-D controller on the 3-D plant (a planar scenario in the x-z plane)."""
    result = run_closed_loop3d(
        params, scenario, args.controller, **_loop_options(args, plant, options, progress)
    )

    def write_plot(path: Path) -> Path:
        return plot_result3d(
            result, path, plant.physics.cable_length_m, params.physics.hover_thrust_n
        )

    return result.summary(), result.wall_s, float(result.t_s[-1]), write_plot


if __name__ == "__main__":
    raise SystemExit(main())
