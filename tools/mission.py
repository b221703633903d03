"""A whole mission with one command: arm, take off, fly a scenario, land or hold, summarise.

    python tools/mission.py --autopilot ardupilot --scenario step --controller nmpc
    python tools/mission.py --autopilot ardupilot --scenario step --controller nmpc \\
        --compare-with autopilot
    python tools/mission.py --connect tcp:127.0.0.1:5760 --autopilot ardupilot \\
        --scenario swing --controller nmpc --set-guid-options --answer-terrain

Without `--connect` it starts this project's plant in the chosen flavour (ArduCopter: TCP
server, streams on request, the EKF wait, the payload as its own MAVLink system 2; PX4: UDP,
its own ways) and stops it at the end; with `--connect` it flies whatever vehicle is there (an
ArduCopter or PX4 SITL, a real vehicle). The offboard process (`python -m offboard`) does the
flying: it requests the streams, waits for the pre-arm checks, takes off with the
autopilot's own take-off to `--takeoff-alt`, measures the hover throttle, flies the scenario
and hands back to a position hold (or lands, `--land`); its summary JSON (with the load
source and the vehicle's facts) is written to `--summary`.

Scenarios (all from a hover): `step` (2 m North at t = 1 s, the paper's step), `swing` (pitch
doublets at the load's pendulum period leave it swinging >= 30 deg, then the controller takes
over: figures from the takeover), `step_3d` and `figure8` (3-D: flown by nmpc3d, mpc3d or
lqr3d). A mission with a 3-D controller (or a 3-D scenario) runs the plant's 3-D physics;
the load comes from the payload as its own system on ArduPilot (its cable direction in 3-D)
and from the vehicle's 3-D load message (LOAD3) on PX4; `swing` with a 3-D controller tilts
toward North-East (roll and pitch doublets together, `--excite tilt-doublets`), so the load
swings out of both axes. `--controller autopilot` is the load-blind baseline: the
autopilot's own position controller flies the same reference (SET_POSITION_TARGET_LOCAL_NED,
North, East and Down in 3-D). `--compare-with autopilot` flies the baseline as a second
mission and prints the comparison: the time to bring the swing under 5 deg for good (its
magnitude, in 3-D), the overshoot (along the step), failsafes, solver failures and the
telemetry-to-setpoint latency p99.

Exit codes (mavlink_bridge.exit_codes): 0 every mission flew; 2 usage; 3 configuration (a
controller that does not fit the scenario, bad parameters); 4 an output file cannot be
written; otherwise the offboard process's own code of the first mission that failed (5
link, 6 engage, 7 lost, 8 degraded).
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from mavlink_bridge.cli_args import positive_float, usage_exit_code
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.link_url import check_link_url
from mavlink_bridge.output_paths import OutputPathError, check_output_file
from offboard.excitation import PitchDoublets
from offboard.summary import RunSummary, format_summary
from slung_load_model import ModelError, load_params
from slung_load_model.params import resolve_params_path

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .two_process import Echo, _Process, free_udp_port, work_dir
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from two_process import Echo, _Process, free_udp_port, work_dir

SCENARIOS = ("step", "swing", "step_3d", "figure8")
SCENARIOS_3D = ("step_3d", "figure8")
CONTROLLERS = ("nmpc", "mpc", "lqr", "nmpc3d", "mpc3d", "lqr3d", "autopilot")
CONTROLLERS_3D = ("nmpc3d", "mpc3d", "lqr3d")
STEP_DURATION_S = 12.0
SWING_AFTER_TAKEOVER_S = 10.0
PAYLOAD_SYSID = 2  # ArduCopter SITL's SIM_SLUP_SYSID default, and the plant's payload
MISSION_TIMEOUT_S = 400.0  # EKF wait, take-off, calibration and a compile included
SERVER_WAIT_S = 15.0
SWING_LIMIT_DEG = 5.0


@dataclass(frozen=True)
class MissionRun:
    controller: str
    returncode: int
    summary: RunSummary | None
    output: str
    plant_output: str
    load_before: str = "n/a"  # the 1-minute load average when the mission started / ended
    load_after: str = "n/a"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python tools/mission.py",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        epilog="See docs/real-autopilot.md (flying ArduCopter SITL, a real ArduCopter, PX4).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="fly the vehicle at this MAVLink URL (tcp:HOST:PORT for ArduCopter SITL's 5760, "
        "udpin:127.0.0.1:14540 for PX4 SITL, a serial device); default: start this "
        "project's plant in the --autopilot flavour",
    )
    p.add_argument("--autopilot", required=True, choices=("ardupilot", "px4"))
    p.add_argument("--scenario", required=True, choices=SCENARIOS)
    p.add_argument(
        "--controller",
        required=True,
        choices=CONTROLLERS,
        help="the offboard controller; 'autopilot' = the autopilot's own position controller "
        "(the load-blind baseline)",
    )
    p.add_argument(
        "--compare-with",
        choices=CONTROLLERS,
        metavar="C",
        help="fly the same mission again with controller C (e.g. autopilot) and print the "
        "comparison table",
    )
    p.add_argument(
        "--takeoff-alt",
        type=positive_float,
        default=3.0,
        metavar="M",
        help="take-off height above home (default 3.0; at least the cable + 0.5 m)",
    )
    p.add_argument("--land", action="store_true", help="land and disarm at the end (else hold)")
    p.add_argument("--summary", type=Path, metavar="F.json", help="the (first) mission's summary")
    p.add_argument("--log", type=Path, metavar="F.mcap", help="the (first) mission's offboard log")
    p.add_argument(
        "--params",
        default="tuned",
        metavar="FILE.toml|PRESET",
        help="system parameters and MPC weights (default 'tuned': the NMPC tuned for 50 Hz)",
    )
    p.add_argument(
        "--load-source",
        choices=("message", "payload", "estimate"),
        help="where the load angle comes from (default: 'payload' for ArduPilot, its payload "
        "as its own system; 'message' for PX4)",
    )
    p.add_argument(
        "--payload-sysid",
        type=int,
        metavar="N",
        help=f"the payload's system id with --load-source payload (default {PAYLOAD_SYSID})",
    )
    p.add_argument(
        "--fuse-payload",
        choices=("yes", "no"),
        default="no",
        help="with --load-source estimate on ArduPilot: also fuse the payload's own position "
        "(its MAVLink system) into the estimate (default no: the estimate on the vehicle's "
        "own telemetry alone, as a vehicle without a payload sensor flies)",
    )
    p.add_argument(
        "--sensor-seed",
        type=int,
        default=0,
        metavar="N",
        help="with --load-source estimate: the seed of the plant's sensor noise (default 0)",
    )
    p.add_argument(
        "--set-guid-options",
        action="store_true",
        help="with --connect: let the offboard set ArduPilot's GUID_OPTIONS bit 3 (always done "
        "for the plant this tool starts)",
    )
    p.add_argument(
        "--answer-terrain",
        action="store_true",
        help="with --connect: answer TERRAIN_REQUEST with flat terrain (always done for the "
        "plant this tool starts)",
    )
    p.add_argument(
        "--plant-ekf-wait",
        type=float,
        default=None,
        metavar="S",
        help="the plant's ArduCopter EKF wait in simulated seconds (default: the plant's, 30)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="where logs and summaries go (default runs/mission-<time>/)",
    )
    p.add_argument("--quiet", action="store_true", help="do not echo the processes' output")
    return p


def _misfit(a: argparse.Namespace, controller: str) -> str:
    """Why a controller cannot fly the mission ("" if it can)."""
    three_d = a.scenario in SCENARIOS_3D
    if three_d and controller not in (*CONTROLLERS_3D, "autopilot"):
        return (
            f"--scenario {a.scenario} is 3-D: fly it with {', '.join(CONTROLLERS_3D)} "
            f"or autopilot (not {controller}, a planar controller)"
        )
    flown = {a.controller, a.compare_with} - {None, "autopilot"}
    if flown & set(CONTROLLERS_3D) and flown - set(CONTROLLERS_3D):
        return "compare a planar controller with a planar one and a 3-D one with a 3-D one"
    return ""


def is_3d_mission(a: argparse.Namespace) -> bool:
    """The plant flies its 3-D physics: a 3-D scenario or a 3-D controller (the baseline
    beside it flies on the same physics)."""
    controllers = {a.controller, a.compare_with}
    return a.scenario in SCENARIOS_3D or bool(controllers & set(CONTROLLERS_3D))


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_server(port: int, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.2)
    return False


def swing_scenario_file(
    out_dir: Path, params_choice: str, *, three_d: bool = False
) -> tuple[Path, float]:
    """The `swing` mission's scenario: hover, metrics from the takeover (the excitation's
    end). In 3-D the reference names y_m (a 3-D file: the baseline flies it in 3-D too)."""
    params = load_params(resolve_params_path(params_choice))
    takeover = PitchDoublets.for_params(params).duration_s
    path = out_dir / ("swing_3d.toml" if three_d else "swing.toml")
    y_key = "y_m = 0.0\n" if three_d else ""
    path.write_text(
        f'name = "{"swing_3d" if three_d else "swing"}"\n'
        'description = "Hover; doublets leave the load swinging, then the controller '
        'takes over (tools/mission.py)."\n'
        f"duration_s = {takeover + SWING_AFTER_TAKEOVER_S:.6f}\n\n"
        "[initial_state]\nphi_deg = 0.0\n\n"
        f"[[reference]]\nt_s = 0.0\nx_m = 0.0\n{y_key}z_m = 0.0\n\n"
        f"[metrics]\nstart_s = {takeover:.6f}\nend_s = {takeover + 6.0:.6f}\n"
    )
    return path, takeover


def _offboard_args(a: argparse.Namespace, controller: str, connect: str, own_plant: bool,
                   scenario: str, out: Path, stem: str) -> list[str]:  # fmt: skip
    args = ["-m", "offboard", "--connect", connect, "--autopilot", a.autopilot,
            "--controller", controller, "--scenario", scenario, "--params", a.params,
            "--takeoff-height", str(a.takeoff_alt),
            "--summary", str(out / f"{stem}summary.json"),
            "--log", str(out / f"{stem}offboard.mcap")]  # fmt: skip
    if a.scenario == "step":
        args += ["--duration", str(STEP_DURATION_S)]
    if a.scenario == "swing":
        args += ["--excite", "tilt-doublets" if is_3d_mission(a) else "pitch-doublets"]
    if a.land:
        args.append("--land")
    source = a.load_source or ("payload" if a.autopilot == "ardupilot" else "message")
    args += ["--load-source", source]
    if source == "payload" or (source == "estimate" and a.fuse_payload == "yes"):
        args += ["--payload-sysid", str(a.payload_sysid or PAYLOAD_SYSID)]
    if a.autopilot == "ardupilot" and (own_plant or a.set_guid_options):
        args.append("--set-guid-options")
    if a.autopilot == "ardupilot" and (own_plant or a.answer_terrain):
        args.append("--answer-terrain")
    return args


def fly_mission(
    a: argparse.Namespace, controller: str, out: Path, *, stem: str, echo: Echo | None
) -> MissionRun:
    """One mission: the plant (unless --connect) and the offboard process, both stopped."""
    scenario = "step" if a.scenario == "step" else a.scenario
    if a.scenario == "swing":
        scenario = str(swing_scenario_file(out, a.params, three_d=is_3d_mission(a))[0])
    plant: _Process | None = None
    connect = a.connect
    load_before = load_average()
    try:
        if connect is None:
            connect, plant = _start_plant(a, out, stem, echo)
        args = _offboard_args(a, controller, connect, plant is not None, scenario, out, stem)
        offboard = _Process(f"offboard {controller}", args, echo)
        rc = offboard.wait(MISSION_TIMEOUT_S)
        rc = offboard.stop() if rc is None else rc
    finally:
        plant_output = ""
        if plant is not None:
            plant.stop()
            plant_output = plant.output
    summary_path = out / f"{stem}summary.json"
    summary = RunSummary.read(summary_path) if summary_path.exists() else None
    return MissionRun(
        controller, rc, summary, offboard.output, plant_output, load_before, load_average()
    )


def load_average() -> str:
    """The machine's 1-minute load average (the latency figures depend on it)."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "n/a"


def _start_plant(
    a: argparse.Namespace, out: Path, stem: str, echo: Echo | None
) -> tuple[str, _Process]:
    args = ["-m", "plant_sim", "--autopilot", a.autopilot, "--scenario", "hover",
            "--params", a.params, "--log", str(out / f"{stem}plant.mcap")]  # fmt: skip
    if is_3d_mission(a):
        args += ["--physics", "3d"]
    if a.load_source == "estimate":  # no load sensor, real sensors' noise (docs/estimation.md)
        args += ["--no-load-sensor", "--sensor-noise", "realistic",
                 "--sensor-seed", str(a.sensor_seed)]  # fmt: skip
    if a.autopilot == "ardupilot":
        port = _free_tcp_port()
        args += ["--link", f"tcpin:127.0.0.1:{port}", "--payload-sysid", str(PAYLOAD_SYSID)]
        if a.plant_ekf_wait is not None:
            args += ["--ekf-wait-s", str(a.plant_ekf_wait)]
        plant = _Process("plant", args, echo)
        if not _wait_for_server(port, SERVER_WAIT_S):
            plant.stop()
            raise RuntimeError(f"the plant's TCP server on port {port} did not come up")
        return f"tcp:127.0.0.1:{port}", plant
    port = free_udp_port()
    args += ["--link", f"udpout:127.0.0.1:{port}"]
    return f"udpin:127.0.0.1:{port}", _Process("plant", args, echo)


# -- the figures -------------------------------------------------------------------------------
def _f(v: float | None, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def figures(run: MissionRun) -> dict[str, float | None]:
    s = run.summary
    if s is None:
        return {}
    m = s.metrics
    three_d = m.swing_settle_s is not None or m.max_swing_deg is not None
    return {  # in 3-D the swing's magnitude (a planar run gives the same as its phi figures)
        "settle_s": m.swing_settle_s if three_d else m.settle_5deg_s,
        "max_swing_deg": m.max_swing_deg if three_d else m.max_abs_phi_deg,
        "overshoot_m": s.mission.get("overshoot_m"),
        "swing_at_takeover_deg": s.mission.get("swing_at_takeover_deg"),
        "failsafes": float(s.vehicle.get("failsafe_notices", 0)),
        "solver_failures": float(s.solver.failures),
        "latency_p99_ms": s.loop.latency_p99_ms,
        "solve_median_ms": s.solver.median_ms,
        "solve_p99_ms": s.solver.p99_ms,
        "overruns": float(s.loop.overruns),
        "hover_throttle": (s.vehicle.get("hover") or {}).get("hover_throttle"),
    }


def describe(run: MissionRun, scenario: str) -> list[str]:
    f = figures(run)
    if not f:
        return [f"{run.controller}: no summary (exit code {run.returncode})"]
    since = "after the takeover" if scenario == "swing" else "after the step"
    lines = [
        f"{run.controller}: swing under {SWING_LIMIT_DEG:g} deg for good "
        f"{_f(f['settle_s'], '.2f')} s {since}; max swing {_f(f['max_swing_deg'], '.1f')} deg",
    ]
    if scenario == "swing":
        lines.append(f"  swing left by the excitation {_f(f['swing_at_takeover_deg'], '.1f')} deg")
    else:
        lines.append(f"  overshoot {_f(f['overshoot_m'], '.3f')} m")
    lines.append(
        f"  failsafes {_f(f['failsafes'], '.0f')}, solver failures "
        f"{_f(f['solver_failures'], '.0f')}, latency p99 {_f(f['latency_p99_ms'], '.1f')} ms, "
        f"hover throttle {_f(f['hover_throttle'], '.3f')}"
    )
    estimate = (run.summary.vehicle.get("estimate") if run.summary is not None else None) or {}
    if estimate:
        fused = (
            f"payload {estimate.get('payload')}: {estimate.get('payload_fused', 0)} samples fused"
            if estimate.get("payload", "none") != "none"
            else "no payload fused"
        )
        lines.append(
            f"  estimate: {fused}; the line seen slack {estimate.get('slack_phases', 0)} times; "
            f"update median {_f(estimate.get('update_median_ms'), '.3f')} ms"
        )
    lines.append(
        f"  solve median {_f(f['solve_median_ms'], '.1f')} ms, p99 "
        f"{_f(f['solve_p99_ms'], '.1f')} ms; {_f(f['overruns'], '.0f')} loop overruns; "
        f"load average {run.load_before} before, {run.load_after} after (this machine's "
        f"{os.cpu_count()} cores)"
    )
    return lines


def comparison_table(first: MissionRun, second: MissionRun, scenario: str) -> str:
    a, b = figures(first), figures(second)
    sa, sb = a.get("settle_s"), b.get("settle_s")
    ratio = sb / sa if sa and sb is not None and sa > 0 else None
    rows = [
        ("swing < 5 deg for good [s]", "settle_s", ".2f"),
        ("max swing [deg]", "max_swing_deg", ".1f"),
        ("overshoot [m]", "overshoot_m", ".3f"),
        ("failsafes", "failsafes", ".0f"),
        ("solver failures", "solver_failures", ".0f"),
        ("latency p99 [ms]", "latency_p99_ms", ".1f"),
        ("solve median [ms]", "solve_median_ms", ".1f"),
        ("solve p99 [ms]", "solve_p99_ms", ".1f"),
    ]
    if scenario == "swing":
        rows.insert(1, ("swing at takeover [deg]", "swing_at_takeover_deg", ".1f"))
    width = 28
    out = [f"| {'figure':<{width}} | {first.controller:>10} | {second.controller:>10} |",
           f"|{'-' * (width + 2)}|{'-' * 12}|{'-' * 12}|"]  # fmt: skip
    for label, key, spec in rows:
        out.append(
            f"| {label:<{width}} | {_f(a.get(key), spec):>10} | {_f(b.get(key), spec):>10} |"
        )
    out.append(
        f"{second.controller} takes {_f(ratio, '.2f')} x as long as {first.controller} to bring "
        f"the swing under {SWING_LIMIT_DEG:g} deg for good"
    )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        a = parser.parse_args(argv)
    except SystemExit as exc:
        return usage_exit_code(exc)
    if a.fuse_payload == "yes" and (a.load_source != "estimate" or a.autopilot != "ardupilot"):
        print(
            "mission.py: error: --fuse-payload yes needs --load-source estimate and --autopilot "
            "ardupilot (its payload reports its own position)",
            file=sys.stderr,
        )
        return ExitCode.CONFIG
    for controller in [a.controller, *([a.compare_with] if a.compare_with else [])]:
        if problem := _misfit(a, controller):
            print(f"mission.py: error: {problem}", file=sys.stderr)
            return ExitCode.CONFIG
    try:
        load_params(resolve_params_path(a.params))
    except (ModelError, argparse.ArgumentTypeError) as exc:
        print(f"mission.py: error: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    if a.connect is not None:
        try:
            check_link_url(a.connect)
        except Exception as exc:  # LinkError: a malformed URL
            print(f"mission.py: error: {exc}", file=sys.stderr)
            return ExitCode.LINK
    out = a.out or work_dir() / "runs" / f"mission-{datetime.now():%Y%m%d-%H%M%S}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        for option, path in (("--summary", a.summary), ("--log", a.log)):
            if path is not None:
                check_output_file(path, option)
    except (OutputPathError, OSError) as exc:
        print(f"mission.py: error: {exc}", file=sys.stderr)
        return ExitCode.FILE

    def echo(name: str, line: str) -> None:
        print(f"[{name}] {line}", flush=True)

    runs = []
    for i, controller in enumerate([a.controller, *([a.compare_with] if a.compare_with else [])]):
        print(f"mission {i + 1}: {a.scenario} with {controller} on {a.autopilot} ...", flush=True)
        t0 = time.monotonic()
        run = fly_mission(a, controller, out, stem=f"{controller}_", echo=None if a.quiet else echo)
        print(f"mission {i + 1} done in {time.monotonic() - t0:.0f} s (exit {run.returncode})")
        if run.summary is not None:
            print(format_summary(run.summary))
        runs.append(run)
    first = runs[0]
    if first.summary is not None:
        if a.summary is not None:
            first.summary.write(a.summary)
        if a.log is not None:
            (out / f"{first.controller}_offboard.mcap").replace(a.log)
    print("\nfigures:")
    for run in runs:
        print("\n".join(describe(run, a.scenario)))
    if len(runs) == 2:
        print(comparison_table(runs[0], runs[1], a.scenario))
    print(f"logs and summaries: {out}")
    failed = next((r for r in runs if r.returncode != 0), None)
    if failed is not None:
        return failed.returncode if failed.returncode > 0 else ExitCode.FAILED
    if any(r.summary is None for r in runs):
        return ExitCode.FAILED
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
