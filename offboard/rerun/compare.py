"""Re-run a controller on a flight log: feed the logged telemetry to a fresh controller and
compare its commands with the setpoints that were sent.

Needs an offboard log (`slung-offboard --log`): the received raw packets are decoded again by
`mavlink_bridge.codec.TelemetryDecoder`, as live; `/offboard/diagnostics` says which cycles ran
the controller, at which scenario time and from which mission-frame offset; the sent
SET_ATTITUDE_TARGET setpoints (matched by their time_boot_ms stamp) are the reference.
A 3-D controller (nmpc3d, mpc3d, lqr3d) is re-run on the 3-D state the diagnostics logged
(`state3`, mission frame) in the mission's heading frame (`offboard.heading_frame`), with the
re-decoded roll and pitch, and compared on roll, pitch and thrust.
It lives in `offboard` because it runs the offboard's controllers and missions; the bridge
only reads the log.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.codec import (
    SETPOINT_MESSAGE,
    FrameParser,
    StateEstimate,
    TelemetryDecoder,
    ThrustScale,
    decode_attitude_target,
    decode_attitude_target3,
    logged_parameter,
    set_attitude_target_from_record,
)
from mavlink_bridge.errors import FlightLogError
from mavlink_bridge.flight_log import FlightLog, decoded_topic, raw_topic
from mavlink_bridge.replay.progress import Progress
from slung_load_model import ConfigError, Params, default_params
from slung_load_model.dynamics3d import hover_input3
from slung_load_model.params import params_from_dict

from ..controllers import CONTROLLER3D_NAMES, make_controller, make_controller3d
from ..heading_frame import prediction_state
from ..mission import Mission

DIAGNOSTICS_TOPIC = "/offboard/diagnostics"
MISSION_METADATA_NAME = "mission"
HOVER_PARAMS = ("MPC_THR_HOVER", "MOT_THST_HOVER")


@dataclass(frozen=True)
class RerunResult:
    cycles: int
    max_theta_deg: float
    rms_theta_deg: float
    max_thrust_n: float
    rms_thrust_n: float
    worst_t_s: float
    max_roll_deg: float | None = None  # 3-D controllers: the roll commands' largest difference


def _hover_throttle(log: FlightLog, override: float | None) -> float:
    if override is not None:
        return override
    configured = log.metadata.get("config", {}).get("hover_thrust", "")
    if configured:
        return float(configured)
    value = logged_parameter(log, HOVER_PARAMS)
    if value is not None:
        return value
    raise FlightLogError(
        f"{log.path}: no hover throttle in the log (config hover_thrust, a parameter read "
        f"of {' / '.join(HOVER_PARAMS)}): pass --hover-thrust X"
    )


def _mission(log: FlightLog, params: Params) -> Mission:
    record = log.metadata.get(MISSION_METADATA_NAME)
    if not record:
        raise FlightLogError(f"{log.path}: no {MISSION_METADATA_NAME!r} metadata record")
    try:
        return Mission.from_metadata(record, params)
    except (ValueError, ConfigError) as exc:
        raise FlightLogError(f"{log.path}: {exc}") from None


def _require_diagnostics(log: FlightLog) -> None:
    if not log.counts.get(DIAGNOSTICS_TOPIC):
        raise FlightLogError(
            f"{log.path}: no {DIAGNOSTICS_TOPIC} channel; rerun needs an offboard log "
            "(slung-offboard --log FILE)"
        )


def rerun(log: FlightLog, controller_name: str | None, hover_throttle: float | None) -> RerunResult:
    _require_diagnostics(log)
    # the parameters the flight used (attached by the offboard process), else the defaults
    params = default_params()
    attached = log.attachments.get("params.toml")
    if attached is not None:
        try:
            params = params_from_dict(tomllib.loads(attached.decode()), f"{log.path}:params.toml")
        except (ConfigError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise FlightLogError(
                f"{log.path}: the attached params.toml is not usable: {exc}"
            ) from None
    name = controller_name or log.metadata.get("config", {}).get("controller", "")
    if not name:
        raise FlightLogError(f"{log.path}: the log names no controller: pass --controller")
    mission = _mission(log, params)
    scale = ThrustScale(params.physics.hover_thrust_n, _hover_throttle(log, hover_throttle))
    if name in CONTROLLER3D_NAMES:
        return _rerun3d(log, name, params, mission, scale)
    controller = make_controller(name, params)
    parser = FrameParser()
    decoder = TelemetryDecoder()
    # The diagnostics record of a cycle is written just after its setpoint was sent: the
    # cycle's telemetry and setpoint are the newest ones with its stamp logged before it
    # (setpoints streamed before engagement can carry the same stamp).
    estimates: dict[int, StateEstimate] = {}
    setpoints: dict[int, tuple[float, float]] = {}
    pairs: list[tuple[float, float, float, float, float]] = []
    rx, tx = raw_topic("rx"), decoded_topic("tx", SETPOINT_MESSAGE)
    topics = [rx, tx, DIAGNOSTICS_TOPIC]
    progress = Progress(f"rerun {log.path}", sum(log.counts.get(t, 0) for t in topics))
    for seen, message in enumerate(log.messages(topics), start=1):
        progress.update(seen, f"{len(pairs)} cycles")
        if message.topic == tx:
            theta, thrust_n, stamp = decode_attitude_target(
                set_attitude_target_from_record(message.json()), scale
            )
            setpoints[stamp] = (theta, thrust_n)
        elif message.topic == rx:
            msg = parser.parse(message.data)
            est = decoder.decode(msg) if msg is not None else None
            if isinstance(est, StateEstimate):
                estimates[est.stamp_ms] = est
        else:
            diag = message.json()
            stamp = int(diag.get("stamp_ms", -1))
            if not (diag.get("solved") and diag.get("fresh")) or stamp not in estimates:
                continue
            t_s = float(diag["t_s"])
            x = estimates[stamp].x.copy()
            x[0], x[1] = diag["state"][0], diag["state"][1]  # mission frame, as the loop shifted
            out = controller.step(
                t_s, x, mission.reference(t_s), theta_rad=estimates[stamp].theta_rad
            )
            normalised, _ = scale.to_normalised(out.command.thrust_n)
            if stamp in setpoints:
                logged_theta, logged_thrust = setpoints[stamp]
                new_thrust = scale.to_newton(normalised)
                pairs.append((t_s, out.command.theta_rad, new_thrust, logged_theta, logged_thrust))
    return _compare(log, pairs)


def _rerun3d(
    log: FlightLog, name: str, params: Params, mission: Mission, scale: ThrustScale
) -> RerunResult:
    """The 3-D re-run (see the module docstring)."""
    controller = make_controller3d(name, params)
    yaw = mission.yaw_rad
    hover = hover_input3(params.physics)
    parser = FrameParser()
    decoder = TelemetryDecoder()
    estimates: dict[int, StateEstimate] = {}
    setpoints: dict[int, tuple[float, float, float]] = {}
    pairs: list[tuple[float, float, float, float, float]] = []
    rolls: list[float] = []
    rx, tx = raw_topic("rx"), decoded_topic("tx", SETPOINT_MESSAGE)
    topics = [rx, tx, DIAGNOSTICS_TOPIC]
    progress = Progress(f"rerun {log.path}", sum(log.counts.get(t, 0) for t in topics))
    for seen, message in enumerate(log.messages(topics), start=1):
        progress.update(seen, f"{len(pairs)} cycles")
        if message.topic == tx:
            roll, theta, _, thrust_n, stamp = decode_attitude_target3(
                set_attitude_target_from_record(message.json()), scale
            )
            setpoints[stamp] = (roll, theta, thrust_n)
        elif message.topic == rx:
            msg = parser.parse(message.data)
            est = decoder.decode(msg) if msg is not None else None
            if isinstance(est, StateEstimate):
                estimates[est.stamp_ms] = est
        else:
            diag = message.json()
            stamp = int(diag.get("stamp_ms", -1))
            state3 = diag.get("state3")
            if not (diag.get("solved") and diag.get("fresh")) or stamp not in estimates:
                continue
            if not isinstance(state3, list):
                raise FlightLogError(f"{log.path}: a 3-D controller's log without state3")
            t_s, est = float(diag["t_s"]), estimates[stamp]
            out = controller.step(
                t_s,
                prediction_state(np.array(state3, dtype=float), yaw),
                mission.reference3d(t_s, hover),
                attitude=(est.roll_rad, est.theta_rad),
            )
            normalised, _ = scale.to_normalised(out.command.thrust_n)
            if stamp in setpoints:
                logged_roll, logged_theta, logged_thrust = setpoints[stamp]
                cmd = out.command
                pairs.append((t_s, cmd.theta_rad, scale.to_newton(normalised), logged_theta,
                              logged_thrust))  # fmt: skip
                rolls.append(abs(math.degrees(cmd.roll_rad - logged_roll)))
    result = _compare(log, pairs)
    return RerunResult(**{**result.__dict__, "max_roll_deg": max(rolls)})


def _compare(log: FlightLog, pairs: list[tuple[float, float, float, float, float]]) -> RerunResult:
    """pairs: (t_s, new theta, new thrust, logged theta, logged thrust)."""
    d_theta: list[float] = []
    d_thrust: list[float] = []
    worst_t, worst = 0.0, -1.0
    for t_s, theta, thrust, logged_theta, logged_thrust in pairs:
        dt, dT = math.degrees(theta - logged_theta), thrust - logged_thrust
        d_theta.append(dt)
        d_thrust.append(dT)
        if abs(dt) > worst:
            worst, worst_t = abs(dt), t_s
    if not d_theta:
        raise FlightLogError(f"{log.path}: no controller cycle could be matched to a setpoint")
    n = len(d_theta)
    return RerunResult(
        cycles=n,
        max_theta_deg=max(abs(v) for v in d_theta),
        rms_theta_deg=math.sqrt(sum(v * v for v in d_theta) / n),
        max_thrust_n=max(abs(v) for v in d_thrust),
        rms_thrust_n=math.sqrt(sum(v * v for v in d_thrust) / n),
        worst_t_s=worst_t,
    )
