"""`python -m plant_sim` / `slung-plant-sim`: the SITL-style vehicle over MAVLink."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from types import FrameType

from mavlink_bridge.cli_args import positive_float, usage_exit_code
from mavlink_bridge.errors import BridgeError, LinkError
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.internal_error import internal_error
from mavlink_bridge.link_url import check_link_url
from mavlink_bridge.modes import Flavour
from mavlink_bridge.output_paths import OutputPathError, check_output_file
from mavlink_bridge.signing import SigningError
from slung_load_model import ConfigError, load_params, load_scenario, scenario_names
from slung_load_model.params import DEFAULT_PARAMS_FILE, resolve_params_path
from slung_load_model.scenario import resolve_scenario_path

from .app import PhysicsKind, PlantApp, SimConfig, scenario_source_bytes
from .ardupilot_prearm import DEFAULT_EKF_WAIT_S
from .ardupilot_sitl import ArduSitlConfig
from .ardupilot_throttle import DEFAULT_HOVER_THROTTLE
from .errors import PlantConfigError, PlantError
from .sensors import NOISE_LEVELS

_DEFAULT_START = {Flavour.PX4: "ground", Flavour.ARDUPILOT: "ground"}
DEFAULT_LINK = "udpout:127.0.0.1:14540"
GCS_LINK = "udpout:127.0.0.1:14550"

DESCRIPTION = """\
A simulated multirotor with a heavy slung load that behaves like a PX4 (or ArduCopter)
vehicle on MAVLink 2 (system 1, component 1). Physics: the shared exact model at 1 kHz with
pitch dynamics, rotors and the inner pitch PID.

--start ground (the default, like PX4 SITL and ArduCopter SITL): the vehicle boots landed
and disarmed (PX4 in AUTO.LOITER, ArduCopter in STABILIZE), the load resting on the ground
beside it; it takes off (MAV_CMD_NAV_TAKEOFF, or thrust in OFFBOARD), the line snaps taut,
and the scenario (its initial swing, its disturbances) starts at the first engagement in
OFFBOARD (ArduCopter: GUIDED_NOGPS). --start air (the paper reproduction's): the vehicle
hangs in the air at the scenario's initial state with the physics paused until it is armed
and in OFFBOARD; that moment is the scenario's t = 0.

ArduCopter from the ground behaves as ArduCopter SITL does (docs/plant-sim.md): TCP servers
(--link tcpin:0.0.0.0:5760), nothing but HEARTBEAT until streams are asked for
(SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, SRn_*), arming refused for --ekf-wait-s of
simulated time ("PreArm: ..."), take-off in GUIDED, a learned MOT_THST_HOVER that lags the
true hover throttle, angle boost, terrain requests, and with --payload-sysid the payload as
its own MAVLink system. From the air it is the ideal vehicle of the paper reproduction
(telemetry unasked, MOT_THST_HOVER exact, no EKF wait).
"""

EPILOG = """\
examples:
  python -m plant_sim --scenario damping
  python -m plant_sim --scenario damping --start air --lockstep --log plant.mcap --duration 30
  python -m plant_sim --scenario step --autopilot ardupilot --start air --param GUID_OPTIONS=8
  python -m plant_sim --scenario step --autopilot ardupilot --no-load-sensor --speed 5 \\
      --link tcpin:0.0.0.0:5760 --link tcpin:0.0.0.0:5762 --payload-sysid 2
  python -m plant_sim --link udpin:0.0.0.0:14550 --scenario my_scenario.toml --speed 5
  python -m plant_sim --scenario damping --link udpout:127.0.0.1:14540 --link udpout:127.0.0.1:14550

security (docs/security.md): with --signing-key the vehicle signs everything it sends and
  acts on no message that is not signed with the same key (counted in the exit summary).
  After the first engagement it takes setpoints and mode / arm / parameter commands only from
  the controller that engaged it and from --allow-sysid systems; a forced disarm in flight
  (MAV_CMD_COMPONENT_ARM_DISARM, param2 21196) is refused unless --allow-forced-disarm.

setpoints: SET_ATTITUDE_TARGET, q = [w, x, y, z] NED -> FRD, thrust normalised 0..1 with
  T [N] = thrust * (M + m) g / MPC_THR_HOVER (ArduCopter: MOT_THST_HOVER, GUID_OPTIONS bit 3).
lockstep: per step the plant sends the state bundle (ATTITUDE, ATTITUDE_QUATERNION,
  LOCAL_POSITION_NED, DEBUG_VECT "LOAD" last) and waits for a setpoint whose time_boot_ms is
  >= the bundle's, then advances 1 / SIM_STEP_HZ. See docs/plant-sim.md.
"""


def _param_override(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def _number(text: str, kind: type[int] | type[float], what: str) -> float:
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None


def _system_id(text: str) -> int:
    v = int(_number(text, int, "a system id (1..255)"))
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"system id must be in 1..255, got {v}")
    return v


def _throttle(text: str) -> float:
    v = _number(text, float, "a number")
    if not 0.05 <= v <= 0.95:
        raise argparse.ArgumentTypeError(f"a hover throttle must be in 0.05..0.95, got {v:g}")
    return v


def non_negative_float(text: str) -> float:
    v = _number(text, float, "a number")
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return v


def _ardu_sitl(args: argparse.Namespace, flavour: Flavour, ground: bool) -> ArduSitlConfig | None:
    """ArduCopter SITL's ways: the ArduCopter flavour from the ground."""
    if flavour is Flavour.ARDUPILOT and ground:
        if args.payload_sysid == 1:
            raise PlantConfigError("--payload-sysid 1 is the vehicle's own system id")
        return ArduSitlConfig(
            ekf_wait_s=args.ekf_wait_s,
            hover_throttle=args.hover_throttle,
            payload_sysid=args.payload_sysid,
        )
    if args.payload_sysid is not None:
        raise PlantConfigError(
            "--payload-sysid needs the ArduCopter flavour from the ground (--autopilot "
            "ardupilot --start ground): the payload system is ArduCopter SITL's"
        )
    return None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m plant_sim",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--link",
        action="append",
        metavar="URL",
        help="pymavlink URL (udpout:HOST:PORT, udpin:HOST:PORT, tcp:..., serial); repeatable: "
        "each is its own link (telemetry to all, answers to the link that asked; the first is "
        f"the offboard's). Default {DEFAULT_LINK}, PX4 SITL's onboard link; add "
        f"--link {GCS_LINK} for a ground station, as PX4 SITL serves one",
    )
    p.add_argument(
        "--scenario",
        required=True,
        help=f"scenario name ({', '.join(scenario_names())}) or a .toml file",
    )
    p.add_argument(
        "--autopilot",
        choices=[f.value for f in Flavour],
        default=Flavour.PX4.value,
        help="which autopilot to imitate on the wire (default %(default)s)",
    )
    p.add_argument(
        "--start",
        choices=("ground", "air"),
        help="where the vehicle starts: landed (the default, as PX4 SITL and ArduCopter SITL) "
        "or in the air at the scenario's initial state (the paper reproduction's)",
    )
    p.add_argument(
        "--physics",
        choices=[k.value for k in PhysicsKind],
        default=PhysicsKind.AUTO.value,
        help="which plant flies: 3d (roll, pitch, yaw, the load swinging in two angles; sends "
        "DEBUG_FLOAT_ARRAY LOAD3 too), planar (the paper's x-z plane), or auto (default): 3d "
        "for a 3-D scenario, planar otherwise",
    )
    p.add_argument(
        "--no-load-sensor",
        action="store_true",
        help="do not send the load angle (DEBUG_VECT LOAD), as a stock PX4 or ArduCopter "
        "(in lockstep the bundle then carries HIGHRES_IMU and LOCAL_POSITION_NED closes it)",
    )
    p.add_argument(
        "--sensor-noise",
        choices=tuple(NOISE_LEVELS),
        default="none",
        help="corrupt the telemetry's position, velocity and attitude as real sensors would: "
        "none (default: the truth), realistic (RTK-aided position, a calibrated MEMS IMU), "
        "high (plain GNSS); white noise, a turn-on bias and a slow drift (docs/estimation.md)",
    )
    p.add_argument(
        "--sensor-seed",
        type=int,
        default=0,
        help="seed of the sensor noise (default 0: the same noise every run)",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="deterministic lockstep with the offboard process (SIM_LOCKSTEP = 1)",
    )
    p.add_argument(
        "--speed", type=positive_float, default=1.0, help="real-time speed factor (default 1)"
    )
    p.add_argument("--log", type=Path, help="write an MCAP flight log (traffic + ground truth)")
    p.add_argument(
        "--duration",
        type=positive_float,
        help="exit after this much sim time [s] after engagement (default: run until stopped)",
    )
    p.add_argument(
        "--params",
        type=resolve_params_path,
        metavar="FILE.toml|PRESET",
        help="system parameters: a TOML file or a preset, 'paper' (Table I, the default: the "
        "packaged slung_load_model/params.toml) or 'tuned'",
    )
    p.add_argument(
        "--param",
        action="append",
        type=_param_override,
        default=[],
        metavar="NAME=VALUE",
        help="set an autopilot parameter at start, e.g. MPC_THR_HOVER=0.45 (repeatable)",
    )
    p.add_argument(
        "--telemetry-hz",
        type=positive_float,
        default=50.0,
        help="state bundle rate in real-time mode [Hz] (default %(default)s)",
    )
    p.add_argument(
        "--truth-hz",
        type=positive_float,
        default=100.0,
        help="ground-truth logging rate [Hz] (default %(default)s)",
    )
    sitl = p.add_argument_group(
        "ArduCopter SITL (--autopilot ardupilot --start ground)",
        "what ArduCopter SITL does that the ideal vehicle does not",
    )
    sitl.add_argument(
        "--ekf-wait-s",
        type=non_negative_float,
        default=DEFAULT_EKF_WAIT_S,
        metavar="S",
        help="simulated seconds after boot before the EKF lets it arm (default %(default)g, "
        "as measured 27-40 s; --speed shortens it in wall time; 0: at once)",
    )
    sitl.add_argument(
        "--hover-throttle",
        type=_throttle,
        default=DEFAULT_HOVER_THROTTLE,
        metavar="X",
        help="the true hover throttle of the loaded vehicle, 0..1 (default %(default)g, as "
        "ArduCopter SITL with its payload); MOT_THST_HOVER starts at 0.35 and learns it",
    )
    sitl.add_argument(
        "--payload-sysid",
        type=_system_id,
        metavar="N",
        help="the payload reports itself as MAVLink system N, component 35 (ArduPilot's "
        "SIM_SLUP_SYSID, usually 2): HEARTBEAT 1 Hz, GLOBAL_POSITION_INT and ATTITUDE 10 Hz. "
        "Default: no payload system (SIM_SLUP_ENABLE 0)",
    )
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing: the shared key file (64 hex digits, mode 600; create one with "
        "`slung-signing-key new FILE`); unsigned or wrongly signed messages are not acted on",
    )
    p.add_argument(
        "--allow-sysid",
        action="append",
        type=_system_id,
        default=[],
        metavar="N",
        help="also take commands and setpoints from system N after the engagement (e.g. 255, a "
        "ground station); repeatable. Default: only the controller that engaged",
    )
    p.add_argument(
        "--allow-forced-disarm",
        action="store_true",
        help="let a forced disarm (param2 21196) stop the motors in flight (default: refused)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error it printed
        return usage_exit_code(exc)
    try:
        if args.log is not None:
            check_output_file(args.log, "--log")
        scenario = load_scenario(args.scenario)
        params = load_params(args.params)
        links = [check_link_url(url) for url in args.link or [DEFAULT_LINK]]
        flavour = Flavour(args.autopilot)
        ground = (args.start or _DEFAULT_START[flavour]) == "ground"
        cfg = SimConfig(
            link_url=links[0],
            extra_links=tuple(links[1:]),
            scenario=scenario,
            params=params,
            flavour=flavour,
            load_sensor=not args.no_load_sensor,
            sensor_noise=args.sensor_noise,
            sensor_seed=args.sensor_seed,
            ground_start=ground,
            ardu_sitl=_ardu_sitl(args, flavour, ground),
            lockstep=args.lockstep,
            speed=args.speed,
            log_path=args.log,
            duration_s=args.duration,
            telemetry_hz=args.telemetry_hz,
            truth_log_hz=args.truth_hz,
            param_overrides=dict(args.param),
            scenario_text=scenario_source_bytes(str(resolve_scenario_path(args.scenario))),
            params_text=scenario_source_bytes(str(args.params or DEFAULT_PARAMS_FILE)),
            signing_key=args.signing_key,
            allowed_sysids=tuple(args.allow_sysid),
            allow_forced_disarm=args.allow_forced_disarm,
            physics=PhysicsKind(args.physics),
        )
        app = PlantApp(cfg)
    except (ConfigError, PlantError, SigningError) as exc:
        print(f"plant_sim: error: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    except LinkError as exc:
        print(f"plant_sim: error: {exc}", file=sys.stderr)
        return ExitCode.LINK
    except OutputPathError as exc:
        print(f"plant_sim: error: {exc}", file=sys.stderr)
        return ExitCode.FILE
    except (BridgeError, OSError) as exc:
        print(f"plant_sim: error: {exc}", file=sys.stderr)
        return ExitCode.FILE

    def on_signal(signum: int, frame: FrameType | None) -> None:
        app.request_stop(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        return app.run()
    except Exception as exc:  # a bug: one line and INTERNAL, not a traceback
        return internal_error("slung-plant-sim", exc)


if __name__ == "__main__":
    sys.exit(main())
