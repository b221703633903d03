"""The vehicle side's typed vocabulary: events an autopilot consumes, streams it produces.

The bridge's vehicle-side codec (`mavlink_bridge.autopilot_side`) decodes the wire into these
events and encodes the streams; the plant simulator consumes them and never sees a MAVLink
message. They live in the bridge (below both processes) because they are the wire's meaning.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum, StrEnum

from .modes import FlightMode


@dataclass(frozen=True)
class Peer:
    """Who sent a request (system and component ids), so the answer can be addressed."""

    system: int
    component: int


class Result(Enum):
    """Outcome of a command, as the autopilot acknowledges it."""

    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"


class Severity(IntEnum):
    """Severity of an announced event (syslog levels, as the wire uses)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    VERBOSE = 7  # syslog "debug"


class Stream(StrEnum):
    """Telemetry the vehicle sends, periodically or on request.

    The first four make the state bundle, sent in this order with one stamp; LOAD_ANGLE is
    always last (the load-angle sensor: phi, phi rate, cable tension). A 3-D vehicle sends
    LOAD_DIRECTION (the cable direction in NED, its rate, the tension) just before it
    (`BUNDLE3`).
    """

    EULER_ANGLES = "euler_angles"
    QUATERNION = "quaternion"
    LOCAL_NED = "local_ned"
    LOAD_ANGLE = "load_angle"
    LOAD_DIRECTION = "load_direction"  # the 3-D load (DEBUG_FLOAT_ARRAY "LOAD3")
    IMU = "imu"  # HIGHRES_IMU: the accelerometer's specific force and the gyro, body FRD
    LIVENESS = "liveness"  # the 1 Hz vehicle beacon: type, mode, armed, state
    GLOBAL_FIX = "global_fix"
    HOME = "home"
    HEALTH = "health"  # sensor health bits, battery
    EXTENDED_STATE = "extended_state"  # landed state
    EVENT_SEQUENCE = "event_sequence"  # PX4: the newest event's sequence number, every 3 s
    VERSION = "version"  # capabilities and firmware version; on request only
    HUD = "hud"  # ArduCopter: speeds, heading, throttle %, altitude, climb
    ATTITUDE_DEMAND = "attitude_demand"  # ArduCopter: its attitude target, the throttle applied
    TERRAIN = "terrain"  # ArduCopter: terrain report, and a request for missing terrain data


class StreamGroup(StrEnum):
    """ArduPilot's stream groups (REQUEST_DATA_STREAM ids, the SRn_* parameters): a group's
    rate applies to every message in it (which of this vehicle's streams are in which group
    is the plant's business)."""

    RAW_SENSORS = "raw_sensors"
    EXTENDED_STATUS = "extended_status"
    RADIO = "radio"  # the RC channels
    RAW_CONTROLLER = "raw_controller"
    POSITION = "position"
    EXTRA1 = "extra1"
    EXTRA2 = "extra2"
    EXTRA3 = "extra3"
    PARAMS = "params"
    ADSB = "adsb"


BUNDLE = (Stream.EULER_ANGLES, Stream.QUATERNION, Stream.LOCAL_NED, Stream.LOAD_ANGLE)
BUNDLE3 = (
    Stream.EULER_ANGLES,
    Stream.QUATERNION,
    Stream.LOCAL_NED,
    Stream.LOAD_DIRECTION,
    Stream.LOAD_ANGLE,
)


# -- requests ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmRequest:
    arm: bool
    force: bool
    peer: Peer
    command: int  # the command number to acknowledge


@dataclass(frozen=True)
class ModeRequest:
    mode: FlightMode | None  # None: no such mode in this flavour
    requested: str  # what was asked for, for messages
    peer: Peer
    command: int


@dataclass(frozen=True)
class AttitudeSetpoint:
    """An attitude + thrust setpoint as received (validated by the autopilot)."""

    stamp_ms: int  # the sender's stamp: in lockstep, the bundle it answers
    q_wxyz: tuple[float, ...] | None  # None when the attitude is flagged as ignored
    thrust: float | None  # normalised; None when flagged as ignored
    to_system: int
    to_component: int
    peer: Peer


@dataclass(frozen=True)
class TakeoffRequest:
    """Take off and climb to an altitude (PX4: above mean sea level; ArduCopter: above home)."""

    altitude_m: float | None  # None: the autopilot's default take-off altitude
    peer: Peer
    command: int


@dataclass(frozen=True)
class LandRequest:
    """Land where the vehicle is."""

    peer: Peer
    command: int


@dataclass(frozen=True)
class ParamListRequest:
    peer: Peer


@dataclass(frozen=True)
class ParamReadRequest:
    name: str | None  # by name, or by index when None
    index: int
    peer: Peer


@dataclass(frozen=True)
class ParamSetRequest:
    name: str
    value: float  # already decoded to the parameter's number
    peer: Peer


@dataclass(frozen=True)
class StreamIntervalRequest:
    stream: Stream | None  # None: a stream this vehicle does not have
    interval_s: float | None  # None: back to the default; inf: stop
    peer: Peer
    command: int


@dataclass(frozen=True)
class StreamRequest:
    """Send one instance of a stream now."""

    stream: Stream | None
    peer: Peer
    command: int


@dataclass(frozen=True)
class DataStreamRequest:
    """ArduPilot's REQUEST_DATA_STREAM: a group (None: all groups) at a rate, or stopped."""

    group: StreamGroup | None
    rate_hz: float  # 0 when stopped
    peer: Peer


@dataclass(frozen=True)
class PositionTarget:
    """A position target (ArduCopter GUIDED: its own position controller flies to it)."""

    p_ned_m: tuple[float, float, float] | None  # None when flagged as ignored
    v_ned_m_s: tuple[float, float, float] | None
    valid: bool  # False: a frame or a combination the vehicle does not take (it then holds)
    to_system: int
    to_component: int
    peer: Peer


@dataclass(frozen=True)
class TerrainData:
    """One 4 x 4 block of terrain heights (a ground station's answer to a terrain request)."""

    lat_e7: int
    lon_e7: int
    grid_spacing_m: int
    gridbit: int
    heights_m: tuple[int, ...]
    peer: Peer


@dataclass(frozen=True)
class UnsupportedCommand:
    """A command this vehicle does not implement, or (denied) one with invalid parameters."""

    peer: Peer
    command: int
    denied: bool = False


@dataclass(frozen=True)
class EchoRequest:
    """A round-trip probe to answer at once (its payload is the codec's business)."""

    peer: Peer
    payload: tuple[int, ...]
    kind: str


@dataclass(frozen=True)
class PeerBeacon:
    """Another system's 1 Hz beacon (a ground station or companion computer)."""

    peer: Peer


@dataclass(frozen=True)
class Ignored:
    """A message this vehicle does not act on (counted)."""

    kind: str


Event = (
    ArmRequest
    | ModeRequest
    | AttitudeSetpoint
    | TakeoffRequest
    | LandRequest
    | ParamListRequest
    | ParamReadRequest
    | ParamSetRequest
    | StreamIntervalRequest
    | StreamRequest
    | DataStreamRequest
    | PositionTarget
    | TerrainData
    | UnsupportedCommand
    | EchoRequest
    | PeerBeacon
    | Ignored
)
