"""`python -m offboard` / `slung-offboard`: fly a controller over MAVLink. See docs/offboard.md."""

from __future__ import annotations

import argparse
from pathlib import Path

from mavlink_bridge.cli_args import positive_float, usage_exit_code
from mavlink_bridge.modes import Flavour
from slung_load_model.params import resolve_params_path

from .app import BASELINE_CONTROLLER, Options, main_run
from .delay_compensation import CompensationMode
from .excitation import DEFAULT_AMPLITUDE_DEG, DEFAULT_BEARING_DEG, DEFAULT_CYCLES, EXCITATIONS
from .ground import PREARM_TIMEOUT_S
from .link_guard import ROUND_TRIP_LIMIT_S, GuardConfig
from .load_sources import LOAD_SOURCE_HELP, LoadSourceKind
from .mission import parse_reference

DEFAULT_CONNECT = "udpin:127.0.0.1:14540"


def _unit_open(text: str) -> float:
    v = float(text)
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"expected a normalised thrust in (0, 1), got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m offboard",
        description="Fly the slung-load NMPC (or MPC / LQR) offboard over MAVLink: connect, "
        "engage OFFBOARD (PX4) or GUIDED_NOGPS (ArduPilot), run the loop, hand back to a hold "
        "mode at the end, print a summary.",
    )
    p.add_argument(
        "--connect",
        default=DEFAULT_CONNECT,
        metavar="URL",
        help=f"MAVLink URL: udpin:/udpout:/tcp:HOST:PORT or a serial device (default "
        f"{DEFAULT_CONNECT}, where PX4 SITL's onboard link sends)",
    )
    p.add_argument(
        "--controller",
        required=True,
        choices=("nmpc", "mpc", "lqr", "nmpc3d", "mpc3d", "lqr3d", BASELINE_CONTROLLER),
        help="planar (the paper's x-z plane: pitch and thrust) or 3-D (roll, pitch, thrust and "
        "the scenario's heading; flies planar scenarios too, in the x-z plane). A 3-D "
        "scenario needs a 3-D controller. 'autopilot' is the load-blind baseline: the "
        "autopilot's own position controller flies the same (planar) reference "
        "(SET_POSITION_TARGET_LOCAL_NED; ArduCopter GUIDED, PX4 OFFBOARD)",
    )
    p.add_argument("--autopilot", default="px4", choices=[a.value for a in Flavour])
    p.add_argument("--rate", type=positive_float, default=50.0, metavar="HZ", help="loop rate (50)")
    p.add_argument(
        "--paper-timing",
        action="store_true",
        help="re-solve every 1/3 s as the paper did, holding the command in between",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--scenario",
        metavar="NAME_OR_FILE",
        help="reference schedule and metric window from a scenario (default: hover)",
    )
    src.add_argument(
        "--reference",
        metavar="X,Z",
        help="hold this point [m] (model frame: x North, z up, relative to the engagement point)",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="stop after S s (default: the scenario's duration; with --reference: until Ctrl-C)",
    )
    p.add_argument(
        "--params",
        type=resolve_params_path,
        metavar="FILE.toml|PRESET",
        help="system parameters and MPC weights: a TOML file or a preset, 'paper' (Table I, the "
        "default) or 'tuned' (docs/controllers.md)",
    )
    p.add_argument("--log", type=Path, metavar="FILE.mcap", help="write an MCAP flight log")
    p.add_argument("--summary", type=Path, metavar="FILE.json", help="write the summary as JSON")
    p.add_argument(
        "--hover-thrust",
        type=_unit_open,
        metavar="X",
        help="normalised hover thrust (0..1) instead of MPC_THR_HOVER / MOT_THST_HOVER",
    )
    p.add_argument(
        "--takeoff-height",
        type=positive_float,
        default=3.0,
        metavar="M",
        help="a vehicle on the ground takes off (the autopilot's own take-off) to this height "
        "above the take-off point before control begins; at least the cable length + 0.5 m "
        "(default 3.0)",
    )
    p.add_argument(
        "--land",
        action="store_true",
        help="at the end, land (the autopilot's landing) and wait until landed and disarmed, "
        "instead of handing back to a hold mode",
    )
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing with this shared key file (64 hex digits, mode 600; create one "
        "with `slung-signing-key new FILE`): everything sent is signed, telemetry not signed "
        "with the key is not trusted (counted). Give the plant / autopilot the same key",
    )
    _add_vehicle_options(p)
    _add_link_options(p)
    return p


def _sysid(text: str) -> int:
    v = int(text)
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"a MAVLink system id is 1..255, got {text!r}")
    return v


def _add_vehicle_options(p: argparse.ArgumentParser) -> None:
    """Issue 16: ArduPilot as it is, a payload that reports its own position (docs/offboard.md)."""
    g = p.add_argument_group("the vehicle and the load (docs/real-autopilot.md)")
    g.add_argument(
        "--load-source",
        default=LoadSourceKind.MESSAGE.value,
        choices=[k.value for k in LoadSourceKind],
        help=LOAD_SOURCE_HELP,
    )
    g.add_argument(
        "--payload-sysid",
        type=_sysid,
        metavar="N",
        help="the payload's MAVLink system id for --load-source payload (ArduCopter SITL: "
        "SIM_SLUP_SYSID, default 2); with --load-source estimate its position is fused as a "
        "measurement of the cable's direction (--fuse-payload)",
    )
    g.add_argument(
        "--fuse-payload",
        choices=("yes", "no"),
        default="yes",
        help="--load-source estimate with --payload-sysid: fuse the payload's position into "
        "the estimate when it arrives (yes, the default) or fly on the vehicle's own telemetry "
        "alone (no); the estimate never waits for it",
    )
    g.add_argument(
        "--answer-terrain",
        action="store_true",
        help="answer the vehicle's TERRAIN_REQUEST with flat terrain at home's altitude, as a "
        "ground station would (ArduCopter SITL's slung payload needs it)",
    )
    g.add_argument(
        "--set-guid-options",
        action="store_true",
        help="ArduPilot: set GUID_OPTIONS bit 3 (thrust is thrust, not a climb rate) if it is "
        "clear; without this flag such a vehicle is refused",
    )
    g.add_argument(
        "--excite",
        choices=EXCITATIONS,
        help="before the controller takes over, fly pitch doublets at the load's pendulum "
        f"period ({DEFAULT_AMPLITUDE_DEG:g} deg, {DEFAULT_CYCLES} cycles) to leave it swinging; "
        "the controller takes over at their end (mission time). The `swing` mission of "
        "tools/mission.py. 'tilt-doublets' (3-D controllers, or the baseline on a 3-D "
        f"mission): the same as a roll + pitch tilt toward {DEFAULT_BEARING_DEG:g} deg "
        "(North-East)",
    )
    g.add_argument(
        "--prearm-timeout",
        type=positive_float,
        default=PREARM_TIMEOUT_S,
        metavar="S",
        help="how long to wait for the vehicle's pre-arm checks (ArduCopter's EKF wait) "
        f"before giving up (default {PREARM_TIMEOUT_S:g})",
    )


def _compensation(text: str) -> CompensationMode:
    try:
        return CompensationMode.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_link_options(p: argparse.ArgumentParser) -> None:
    """The delay guard and the delay compensation (docs/faults.md), real time only."""
    d = GuardConfig()
    g = p.add_argument_group(
        "degraded links (real time only; docs/faults.md)",
        "The delay guard hands the vehicle back to hold and exits 8 (DEGRADED) when one of "
        "its limits stays exceeded for --guard-trip-after seconds of autopilot time.",
    )
    g.add_argument(
        "--no-delay-guard",
        action="store_true",
        help="measure, but never stop the flight for a slow link",
    )
    g.add_argument(
        "--max-excess-delay-ms",
        type=positive_float,
        default=d.max_excess_delay_s * 1e3,
        metavar="MS",
        help="telemetry delay above its running minimum "
        f"(queueing, a link that slowed down; default {d.max_excess_delay_s * 1e3:g})",
    )
    g.add_argument(
        "--max-round-trip-ms",
        type=positive_float,
        default=None,
        metavar="MS",
        help="TIMESYNC round trip to the vehicle (default "
        f"{ROUND_TRIP_LIMIT_S[False] * 1e3:g}, with --delay-compensation "
        f"{ROUND_TRIP_LIMIT_S[True] * 1e3:g})",
    )
    g.add_argument(
        "--max-prediction-error",
        type=positive_float,
        default=d.max_prediction_error_rad_s,
        metavar="RAD_S",
        help="the model's one-cycle prediction error of the load's angular rate, "
        f"smoothed (default {d.max_prediction_error_rad_s:g} rad/s)",
    )
    g.add_argument(
        "--guard-trip-after",
        type=positive_float,
        default=d.trip_after_s,
        metavar="S",
        help=f"how long a limit must stay exceeded (default {d.trip_after_s:g} s)",
    )
    g.add_argument(
        "--delay-compensation",
        type=_compensation,
        default=CompensationMode(),
        metavar="auto|off|MS",
        help="predict the measured state over the latency (auto: the measured round "
        "trip + compute time; or a fixed end-to-end latency in ms) before the "
        "controller sees it (default off)",
    )


def _guard_config(a: argparse.Namespace) -> GuardConfig:
    return GuardConfig(
        enabled=not a.no_delay_guard,
        max_excess_delay_s=a.max_excess_delay_ms / 1e3,
        max_round_trip_s=None if a.max_round_trip_ms is None else a.max_round_trip_ms / 1e3,
        max_prediction_error_rad_s=a.max_prediction_error,
        trip_after_s=a.guard_trip_after,
    )


def parse_options(argv: list[str] | None) -> Options:
    parser = build_parser()
    a = parser.parse_args(argv)

    reference = None
    if a.reference is not None:
        try:
            reference = parse_reference(a.reference)
        except ValueError as exc:
            parser.error(str(exc))
    return Options(
        connect=a.connect,
        controller=a.controller,
        autopilot=Flavour(a.autopilot),
        rate_hz=a.rate,
        paper_timing=a.paper_timing,
        scenario=None if reference is not None else (a.scenario or "hover"),
        reference_xz_m=reference,
        duration_s=a.duration,
        log_path=a.log,
        summary_path=a.summary,
        hover_thrust=a.hover_thrust,
        params_path=a.params,
        takeoff_height_m=a.takeoff_height,
        land=a.land,
        signing_key=a.signing_key,
        guard=_guard_config(a),
        compensation=a.delay_compensation,
        load_source=LoadSourceKind(a.load_source),
        payload_sysid=a.payload_sysid,
        fuse_payload=a.fuse_payload == "yes",
        answer_terrain=a.answer_terrain,
        set_guid_options=a.set_guid_options,
        prearm_timeout_s=a.prearm_timeout,
        excite=a.excite,
    )


def main(argv: list[str] | None = None) -> int:
    try:
        opts = parse_options(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    return main_run(opts)


if __name__ == "__main__":
    raise SystemExit(main())
