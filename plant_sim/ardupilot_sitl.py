"""The plant's ArduCopter flavour as ArduCopter SITL behaves (`--autopilot ardupilot
--start ground`, the flavour's default): what an offboard client meets on the wire.

- streams only when asked, per link (plant_sim/ardupilot_streams.py);
- the EKF / pre-arm wait with ArduCopter's words, shortened by the speed-up
  (plant_sim/ardupilot_prearm.py);
- thrust-is-thrust as a throttle through the motors' true map with angle boost, and
  MOT_THST_HOVER learned slowly in flight (plant_sim/ardupilot_throttle.py);
- GUIDED take-off from the ground and ArduCopter's position controller
  (plant_sim/ardupilot_guided.py);
- terrain requests, answered by TERRAIN_DATA (plant_sim/ardupilot_terrain.py);
- the payload as its own MAVLink system (`--payload-sysid N`, component 35), routed to every
  link: HEARTBEAT 1 Hz, GLOBAL_POSITION_INT and ATTITUDE (zeros) at 10 Hz
  (plant_sim/ardupilot_payload.py, mavlink_bridge/autopilot_side/payload.py).

`ArduSitlVehicle` is the plant process's hook: it takes the events it owns (`handle`), runs
its time rules (`tick`) and sends its telemetry (`send_due`); the state machine
(plant_sim/autopilot.py) does the rest, with its `sitl` switches on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mavlink_bridge.autopilot_side import VehicleEncoder
from mavlink_bridge.autopilot_side.encode import latlon_of
from mavlink_bridge.autopilot_side.payload import PayloadEncoder
from mavlink_bridge.modes import FlightMode
from mavlink_bridge.vehicle_events import (
    DataStreamRequest,
    Event,
    Peer,
    PositionTarget,
    Result,
    Severity,
    Stream,
    StreamIntervalRequest,
    StreamRequest,
    TerrainData,
)
from mavlink_bridge.vehicle_state import Home
from slung_load_model import Params
from slung_load_model.frames import attitude3_to_quaternion, theta_to_quaternion, yaw_model_to_ned

from . import ardupilot_guided, ardupilot_terrain, ardupilot_throttle
from .ardupilot_payload import LIFTOFF_TEXT, landed_text, payload_kinematics
from .ardupilot_prearm import DEFAULT_EKF_WAIT_S, PrearmWait
from .ardupilot_streams import ArduStreams, stream_rate_specs
from .ardupilot_terrain import GridId, TerrainCache, grid_of
from .ardupilot_throttle import DEFAULT_HOVER_THROTTLE, HoverLearner, ThrottleMap
from .autopilot import Autopilot
from .params import ParamSpec
from .physics import Truth
from .plant3d import Truth3dView

PAYLOAD_REPORT_INTERVAL_MS = 100  # SIM_SlungPayload's GLOBAL_POSITION_INT and ATTITUDE
PAYLOAD_HEARTBEAT_INTERVAL_MS = 1000
MANUAL_THROTTLE_MODES = (FlightMode.STABILIZED, FlightMode.ACRO)


@dataclass(frozen=True)
class ArduSitlConfig:
    ekf_wait_s: float = DEFAULT_EKF_WAIT_S  # boot (simulated) time before it may arm
    hover_throttle: float = DEFAULT_HOVER_THROTTLE  # the true one, loaded vehicle
    payload_sysid: int | None = None  # the payload's own MAVLink system (None: not there)


def sitl_param_specs(
    links: int, cfg: ArduSitlConfig, params: Params, speed: float
) -> tuple[ParamSpec, ...]:
    """The parameters ArduCopter SITL has beyond the flavour's basic ones."""
    p = params.physics
    payload = cfg.payload_sysid is not None
    fixed = (
        ParamSpec("DISARM_DELAY", 10, 0, 127, integer=True,
                  description="disarm this long on the ground without taking off [s] (0: never)"),
        ParamSpec("SIM_SPEEDUP", speed, 0.01, 1000.0, read_only=True,
                  description="simulation speed-up (--speed)"),
        ParamSpec("SIM_SLUP_ENABLE", 1 if payload else 0, 0, 1, integer=True, read_only=True,
                  description="the payload reports itself as its own system (--payload-sysid)"),
        ParamSpec("SIM_SLUP_SYSID", cfg.payload_sysid or 0, 0, 255, integer=True,
                  read_only=True, description="the payload's MAVLink system id"),
        ParamSpec("SIM_SLUP_WEIGHT", p.load_mass_kg, 0.0, 15.0, read_only=True,
                  description="payload mass [kg] (the parameter file's)"),
        ParamSpec("SIM_SLUP_LINELEN", p.cable_length_m, 0.0, 100.0, read_only=True,
                  description="line length [m] (the parameter file's)"),
    )  # fmt: skip
    return (
        stream_rate_specs(links)
        + ardupilot_throttle.SPECS
        + ardupilot_terrain.SPECS
        + ardupilot_guided.SPECS
        + fixed
    )


Ack = Callable[[int, Result, Peer], None]  # (command, result, to whom)


class ArduSitlVehicle:
    def __init__(
        self,
        cfg: ArduSitlConfig,
        params: Params,
        autopilot: Autopilot,
        encoder: VehicleEncoder,
        home: Home,
        links: int,
        send_to: Callable[[int, Any], None],
        route: Callable[[bytes, Any], None],
    ) -> None:
        self.cfg = cfg
        self.params = params
        self.autopilot = autopilot
        self.store = autopilot.store
        self.encoder = encoder
        self.home = home
        self.links = links
        self.send_to = send_to
        self.route = route
        self.streams = ArduStreams(self.store, links)
        # What the vehicle's sensors make of the truth, per stream (`--sensor-noise`, the
        # accelerometer's reading in HIGHRES_IMU): the plant app's, else the truth itself.
        self.sense: Callable[[Stream, Truth], Truth] = lambda stream, truth: truth
        self.prearm = PrearmWait(cfg.ekf_wait_s)
        self.throttle = ThrottleMap.from_hover(params.physics.hover_thrust_n, cfg.hover_throttle)
        self.learner = HoverLearner(self.store)
        self.terrain = TerrainCache()
        self.payload = (
            PayloadEncoder(cfg.payload_sysid, home) if cfg.payload_sysid is not None else None
        )
        self._payload_next_ms = 0  # boot clock
        self._payload_heartbeat_next_ms = 0
        self._payload_resting: bool | None = None  # as last announced (needs terrain)
        self.payload_messages = 0
        autopilot.sitl = True
        autopilot.arming_check = self.prearm.refusal
        autopilot.throttle_map = self.throttle

    # -- events ------------------------------------------------------------------------------
    def handle(
        self, ev: Event, link: int, now_s: float, truth: Truth, ack: Ack, bundle: tuple[Stream, ...]
    ) -> bool:
        """Take `ev` if it is ArduCopter SITL's business; True if taken. `bundle`: the state
        bundle's streams (which load message the vehicle has, if any)."""
        if isinstance(ev, StreamRequest):  # REQUEST_MESSAGE: once, on the link that asked
            stream = ev.stream
            if stream is None or stream is Stream.VERSION or not self._sendable(stream, bundle):
                return False  # the process answers (AUTOPILOT_VERSION, or UNSUPPORTED)
            ack(ev.command, Result.ACCEPTED, ev.peer)
            boot_ms = round(now_s * 1000.0)
            self._send_one(link, stream, boot_ms, truth, now_s, force_terrain=True)
            return True
        if isinstance(ev, StreamIntervalRequest):
            ok = ev.stream is not None and self.streams.set_interval(
                link, ev.stream, ev.interval_s, now_s
            )
            ack(ev.command, Result.ACCEPTED if ok else Result.UNSUPPORTED, ev.peer)
            return True
        if isinstance(ev, DataStreamRequest):  # ArduPilot does not acknowledge it
            self.streams.request_group(link, ev.group, ev.rate_hz, now_s)
            return True
        if isinstance(ev, PositionTarget):
            self.autopilot.on_position_target(ev, now_s, truth)
            return True
        if isinstance(ev, TerrainData):
            grid = GridId(ev.lat_e7, ev.lon_e7, ev.grid_spacing_m)
            self.terrain.accept(grid, ev.gridbit, ev.heights_m, self.grid_under(truth))
            return True
        return False

    # -- time --------------------------------------------------------------------------------
    def tick(self, now_s: float, truth: Truth, rest_xz_m: tuple[float, float]) -> None:
        ap = self.autopilot
        for text in self.prearm.update(now_s, ap.armed):
            severity = Severity.CRITICAL if text.startswith("PreArm") else Severity.INFO
            ap.announce(severity, text)
        motor_throttle = self.throttle.throttle_of(truth.thrust_cmd_n)
        learning = ap.armed and not truth.landed and ap.mode not in MANUAL_THROTTLE_MODES
        self.learner.update(now_s, motor_throttle, truth.theta_rad, truth.vz_m_s, learning)
        self._payload_texts(truth, rest_xz_m)

    def _payload_texts(self, truth: Truth, rest_xz_m: tuple[float, float]) -> None:
        """ArduPilot's payload changes its landed state only where the terrain is known."""
        if self.payload is None or not self.terrain.known(self.grid_under(truth)):
            return
        kin = payload_kinematics(truth, self.params.physics.cable_length_m, rest_xz_m)
        if kin.resting == self._payload_resting:
            return
        if kin.resting:
            lat, lon = latlon_of(self.home, kin.p_ned_m[0], kin.p_ned_m[1])
            alt = self.home.altitude_amsl_m + self.home.below_origin_m - kin.p_ned_m[2]
            self.autopilot.announce(Severity.INFO, landed_text(lat, lon, alt))
        elif self._payload_resting is not None:
            self.autopilot.announce(Severity.INFO, LIFTOFF_TEXT)
        self._payload_resting = kin.resting

    # -- telemetry ---------------------------------------------------------------------------
    def grid_under(self, truth: Truth) -> GridId:
        lat, lon = latlon_of(self.home, truth.x_m, -truth.y_m)
        return grid_of(lat, lon, int(self.store.get("TERRAIN_SPACING")))

    def send_due(
        self,
        now_s: float,
        boot_ms: int,
        truth: Truth,
        rest_xz_m: tuple[float, float],
        bundle: tuple[Stream, ...],
    ) -> None:
        """Each link's due streams, then the payload system's messages (routed to every
        link). `bundle`: the state bundle's streams (which load message there is)."""
        for link in range(self.links):
            for stream in self.streams.due(link, now_s):
                if self._sendable(stream, bundle):
                    self._send_one(link, stream, boot_ms, truth, now_s)
        self._send_payload(boot_ms, truth, rest_xz_m)

    @staticmethod
    def _sendable(stream: Stream, bundle: tuple[Stream, ...]) -> bool:
        """A load message only if the vehicle has that load sensor (in its bundle)."""
        return stream not in (Stream.LOAD_ANGLE, Stream.LOAD_DIRECTION) or stream in bundle

    def _send_one(
        self, link: int, stream: Stream, boot_ms: int, truth: Truth, now_s: float,
        *, force_terrain: bool = False,
    ) -> None:  # fmt: skip
        if stream is Stream.ATTITUDE_DEMAND:
            self.send_to(link, self._attitude_target(truth, boot_ms))
        elif stream is Stream.HUD:
            motor_throttle = self.throttle.throttle_of(truth.thrust_cmd_n)
            self.send_to(link, self.encoder.hud(truth, motor_throttle))
        elif stream is Stream.TERRAIN:
            self._terrain(link, now_s, truth, force_terrain)
        else:
            seen = self.sense(stream, truth)
            self.send_to(link, self.encoder.stream(stream, seen, self.autopilot.status, boot_ms))

    def _attitude_target(self, truth: Truth, boot_ms: int) -> Any:
        if isinstance(truth, Truth3dView):  # roll, pitch and heading commanded
            roll, theta, yaw, _ = truth.command3
            q = attitude3_to_quaternion(roll, theta, yaw_model_to_ned(yaw))
        else:
            q = theta_to_quaternion(truth.theta_cmd_rad)
        throttle = self.autopilot.applied_throttle or 0.0
        return self.encoder.attitude_target(tuple(float(c) for c in q), throttle, boot_ms)

    def _terrain(self, link: int, now_s: float, truth: Truth, force: bool = False) -> None:
        """TERRAIN_REPORT, and TERRAIN_REQUEST when due (`force`: asked for by
        REQUEST_MESSAGE, sent if anything is missing)."""
        if self.store.get("TERRAIN_ENABLE") < 1:
            return
        grid = self.grid_under(truth)
        lat, lon = latlon_of(self.home, truth.x_m, -truth.y_m)
        known = self.terrain.known(grid)
        missing = self.terrain.missing(grid)
        height_above_home_m = self.home.below_origin_m + truth.z_m  # flat ground at home
        self.send_to(
            link,
            self.encoder.terrain_report(
                round(lat * 1e7),
                round(lon * 1e7),
                grid.spacing_m if known else 0,
                self.home.altitude_amsl_m if known else 0.0,
                height_above_home_m if known else 0.0,
                bin(missing).count("1"),
                self.terrain.loaded_blocks(),
            ),
        )
        if (force and missing) or self.terrain.request_due(link, grid, now_s):
            self.send_to(
                link,
                self.encoder.terrain_request(grid.lat_e7, grid.lon_e7, grid.spacing_m, missing),
            )

    def _send_payload(self, boot_ms: int, truth: Truth, rest_xz_m: tuple[float, float]) -> None:
        payload = self.payload
        if payload is None:
            return
        if boot_ms >= self._payload_heartbeat_next_ms:
            self._payload_heartbeat_next_ms = _next(
                self._payload_heartbeat_next_ms, boot_ms, PAYLOAD_HEARTBEAT_INTERVAL_MS
            )
            self._route(payload, payload.heartbeat())
        if boot_ms >= self._payload_next_ms:
            self._payload_next_ms = _next(
                self._payload_next_ms, boot_ms, PAYLOAD_REPORT_INTERVAL_MS
            )
            kin = payload_kinematics(truth, self.params.physics.cable_length_m, rest_xz_m)
            self._route(payload, payload.position(kin.p_ned_m, kin.v_ned_m_s, boot_ms))
            self._route(payload, payload.attitude(boot_ms))

    def _route(self, payload: PayloadEncoder, msg: Any) -> None:
        self.route(payload.pack(msg), msg)
        self.payload_messages += 1

    def summary(self) -> dict[str, Any]:
        return {
            "arming_refused": self.autopilot.counters.arming_refused,
            "mot_thst_hover": round(self.store.get("MOT_THST_HOVER"), 4),
            "hover_throttle_true": self.cfg.hover_throttle,
            "terrain_blocks_accepted": self.terrain.accepted,
            "terrain_blocks_ignored": self.terrain.ignored,
            "payload_messages": self.payload_messages,
            "position_targets": self.autopilot.counters.position_targets,
        }


def _next(due_ms: int, now_ms: int, interval_ms: int) -> int:
    """The next time of a schedule on whole milliseconds; a late turn skips, never bunches."""
    nxt = due_ms + interval_ms
    return nxt if nxt > now_ms else now_ms + interval_ms


__all__ = ["ArduSitlConfig", "ArduSitlVehicle", "sitl_param_specs"]
