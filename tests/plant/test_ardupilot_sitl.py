"""The ArduCopter SITL parts of the plant, in process (fast): the per-link stream schedule,
the EKF wait, the throttle map and the learned hover throttle, terrain grids, ArduCopter's
GUIDED position controller, the payload system's frames, and the autopilot's SITL rules."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from mavlink_bridge.autopilot_side import VehicleDecoder, VehicleEncoder
from mavlink_bridge.autopilot_side.payload import PAYLOAD_COMPONENT_ID, PayloadEncoder
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    DataStreamRequest,
    Ignored,
    ModeRequest,
    Peer,
    PositionTarget,
    Result,
    Severity,
    Stream,
    StreamGroup,
    StreamRequest,
    TakeoffRequest,
    TerrainData,
)
from mavlink_bridge.vehicle_state import Home
from plant_sim.ardupilot_guided import guided_command
from plant_sim.ardupilot_payload import payload_kinematics
from plant_sim.ardupilot_prearm import STAGES, PrearmWait
from plant_sim.ardupilot_sitl import ArduSitlConfig, ArduSitlVehicle, sitl_param_specs
from plant_sim.ardupilot_streams import ArduStreams, stream_rate_specs
from plant_sim.ardupilot_terrain import FULL_MASK, TerrainCache, grid_of
from plant_sim.ardupilot_throttle import HOVER_LEARN_TC_S, HoverLearner, ThrottleMap
from plant_sim.autopilot import Autopilot
from plant_sim.contact import Contact
from plant_sim.hold import HoldPoint, hold_command
from plant_sim.params import ParamStore
from plant_sim.physics import PlantPhysics, Truth
from slung_load_model import Params, frames, load_params, load_scenario

GCS = Peer(245, 190)
ARDU = Flavour.ARDUPILOT
ARM = ArmRequest(arm=True, force=False, peer=GCS, command=400)


@pytest.fixture(scope="module")
def params() -> Params:
    return load_params()


@pytest.fixture(scope="module")
def hover(params: Params) -> Truth:
    return PlantPhysics(params, load_scenario("hover")).truth()


@pytest.fixture(scope="module")
def landed(params: Params) -> Truth:
    return PlantPhysics(params, load_scenario("hover"), ground_start=True).truth()


def _at(truth: Truth, **values: float) -> Truth:
    state = truth.state.copy()
    for i, name in enumerate(("x_m", "z_m", "vx_m_s", "vz_m_s", "phi_rad", "omega_rad_s")):
        if name in values:
            state[i] = values.pop(name)
    return dataclasses.replace(truth, **values, state=state)  # type: ignore[arg-type]


@dataclasses.dataclass
class _Sent:
    to: list[tuple[int, Any]] = dataclasses.field(default_factory=list)
    routed: list[tuple[bytes, Any]] = dataclasses.field(default_factory=list)


def _vehicle(
    params: Params, links: int = 1, **cfg: Any
) -> tuple[ArduSitlVehicle, Autopilot, _Sent]:
    config = ArduSitlConfig(**{"ekf_wait_s": 0.0} | cfg)
    store = ParamStore(ARDU, sitl_param_specs(links, config, params, 1.0))
    ap = Autopilot(ARDU, params, store, ground_start=True)
    encoder = VehicleEncoder(mavlink.MAVLink(None, srcSystem=1, srcComponent=1), ARDU, Home())
    sent = _Sent()
    vehicle = ArduSitlVehicle(
        config, params, ap, encoder, Home(), links,
        lambda i, m: sent.to.append((i, m)), lambda b, m: sent.routed.append((b, m)),
    )  # fmt: skip
    return vehicle, ap, sent


# -- streams ----------------------------------------------------------------------------------
def test_a_fresh_vehicle_streams_nothing_but_its_heartbeat_on_every_link() -> None:
    store = ParamStore(ARDU, stream_rate_specs(2))
    streams = ArduStreams(store, 2)
    for link in (0, 1):
        assert streams.due(link, 0.0) == [Stream.LIVENESS]
        assert streams.due(link, 0.5) == []
        assert streams.due(link, 1.0) == [Stream.LIVENESS]
    assert all(store.get(n) == 0 for n in store.names() if n.startswith("SR"))


def test_a_group_request_sets_that_links_srn_parameter_and_its_streams() -> None:
    store = ParamStore(ARDU, stream_rate_specs(2))
    streams = ArduStreams(store, 2)
    streams.request_group(1, StreamGroup.POSITION, 4.4, 0.0)  # rounded, as an integer rate
    assert store.get("SR1_POSITION") == 4 and store.get("SR0_POSITION") == 0
    assert streams.interval_s(1, Stream.LOCAL_NED) == 0.25
    assert streams.interval_s(1, Stream.GLOBAL_FIX) == 0.25
    assert math.isinf(streams.interval_s(0, Stream.LOCAL_NED))
    streams.request_group(0, None, 500.0, 0.0)  # all groups, capped at 50 Hz
    assert all(store.get(f"SR0_{s}") == 50 for s in ("EXTRA1", "EXTRA3", "EXT_STAT"))
    streams.request_group(0, StreamGroup.EXTRA1, 0.0, 0.0)  # stopped
    assert math.isinf(streams.interval_s(0, Stream.EULER_ANGLES))


def test_a_message_interval_overrides_its_group_on_its_link_until_reset() -> None:
    store = ParamStore(ARDU, stream_rate_specs(1))
    streams = ArduStreams(store, 1)
    store.set("SR0_EXTRA1", 4)
    assert streams.set_interval(0, Stream.EULER_ANGLES, 0.02, 0.0)
    assert streams.interval_s(0, Stream.EULER_ANGLES) == 0.02
    assert streams.set_interval(0, Stream.EULER_ANGLES, 0.001, 0.0)  # faster than 50 Hz
    assert streams.interval_s(0, Stream.EULER_ANGLES) == 0.02
    assert streams.set_interval(0, Stream.EULER_ANGLES, math.inf, 0.0)  # -1: stop
    assert math.isinf(streams.interval_s(0, Stream.EULER_ANGLES))
    assert streams.set_interval(0, Stream.EULER_ANGLES, None, 0.0)  # 0: the group's rate
    assert streams.interval_s(0, Stream.EULER_ANGLES) == 0.25
    assert not streams.set_interval(0, Stream.LIVENESS, 0.1, 0.0)  # the heartbeat keeps 1 Hz
    assert not streams.set_interval(0, Stream.VERSION, 0.1, 0.0)
    # ATTITUDE_QUATERNION is in no group: only by its own interval
    assert math.isinf(streams.interval_s(0, Stream.QUATERNION))


def test_the_schedule_keeps_its_grid_on_the_vehicle_clock() -> None:
    store = ParamStore(ARDU, stream_rate_specs(1))
    streams = ArduStreams(store, 1)
    streams.set_interval(0, Stream.EULER_ANGLES, 0.1, 0.0)
    sent = [t / 100 for t in range(0, 101) if Stream.EULER_ANGLES in streams.due(0, t / 100)]
    assert sent == pytest.approx([k / 10 for k in range(11)])


# -- the EKF wait -----------------------------------------------------------------------------
def test_the_ekf_wait_refuses_arming_with_arducopters_words_until_it_uses_gps() -> None:
    wait = PrearmWait(10.0)
    assert wait.refusal(0.0) == "Arm: Gyros inconsistent"
    assert wait.refusal(3.0) == "Arm: AHRS: waiting for home"
    assert wait.refusal(9.99) == "Arm: Need Position Estimate"
    assert wait.refusal(10.0) is None and wait.ready(10.0)
    said = wait.update(0.0, armed=False)
    assert said == [*STAGES[0].announcements, "PreArm: Gyros inconsistent"]
    assert wait.update(1.0, armed=False) == []
    said = wait.update(12.0, armed=False)  # stages 1..3 at once, and no pre-arm reason left
    assert said[-2:] == ["EKF3 IMU0 is using GPS", "EKF3 IMU1 is using GPS"]
    assert not [t for t in said if t.startswith("PreArm")]  # nothing left to refuse


def test_the_prearm_reason_repeats_every_30_s_while_disarmed() -> None:
    wait = PrearmWait(1000.0)
    wait.update(0.0, armed=False)
    assert wait.update(29.9, armed=False) == []
    assert wait.update(30.0, armed=False) == ["PreArm: Gyros inconsistent"]
    assert wait.update(60.0, armed=True) == []  # armed (forced): no reminder
    assert PrearmWait(0.0).refusal(0.0) is None


# -- throttle ---------------------------------------------------------------------------------
def test_the_true_hover_throttle_carries_the_loaded_weight_with_angle_boost(
    params: Params,
) -> None:
    hover_n = params.physics.hover_thrust_n
    motors = ThrottleMap.from_hover(hover_n, 0.424)
    assert motors.thrust_n(0.424, 0.0, boost=True) == pytest.approx(hover_n, rel=1e-12)
    tilt = math.radians(20.0)
    # boost: the vertical part stays the weight (a client must not divide by cos again)
    assert motors.thrust_n(0.424, tilt, boost=True) * math.cos(tilt) == pytest.approx(hover_n)
    assert motors.thrust_n(0.424, tilt, boost=False) == pytest.approx(hover_n)
    assert motors.thrust_n(1.5, 0.0, boost=True) == motors.thrust_n(1.0, 0.0, boost=True)
    assert motors.thrust_n(-0.2, 0.0, boost=True) == 0.0
    assert motors.throttle_of(hover_n) == pytest.approx(0.424)
    # the vehicle alone (line slack) hovers at 0.424 M / (M + m)
    p = params.physics
    alone = motors.throttle_of(p.vehicle_mass_kg * p.gravity_m_s2)
    assert alone == pytest.approx(0.424 * p.vehicle_mass_kg / p.total_mass_kg)


def test_mot_thst_hover_learns_with_a_10_s_time_constant_only_level_and_steady() -> None:
    store = ParamStore(ARDU, ())
    from plant_sim import ardupilot_throttle

    store = ParamStore(ARDU, ardupilot_throttle.SPECS)
    learner = HoverLearner(store)
    dt, n = 0.01, 1000
    h0, true = store.get("MOT_THST_HOVER"), 0.424
    for k in range(n + 1):
        learner.update(k * dt, true, 0.0, 0.0, learning=True)
    factor = HOVER_LEARN_TC_S / (dt + HOVER_LEARN_TC_S)
    expected = true - (true - h0) * factor**n
    assert store.get("MOT_THST_HOVER") == pytest.approx(expected, rel=1e-9)
    assert 0.39 < expected < 0.40  # ~63 % of the way after 10 s: it lags
    before = store.get("MOT_THST_HOVER")
    learner.update(10.02, true, math.radians(6.0), 0.0, learning=True)  # leaning
    learner.update(10.03, true, 0.0, 1.0, learning=True)  # climbing
    learner.update(10.04, true, 0.0, 0.0, learning=False)  # landed / manual throttle
    assert store.get("MOT_THST_HOVER") == before
    store.set("MOT_HOVER_LEARN", 0)
    learner.update(10.05, true, 0.0, 0.0, learning=True)
    learner.update(10.06, true, 0.0, 0.0, learning=True)
    assert store.get("MOT_THST_HOVER") == before


# -- terrain ----------------------------------------------------------------------------------
def test_terrain_grids_are_stable_and_fill_block_by_block() -> None:
    home = Home()
    grid = grid_of(home.latitude_deg, home.longitude_deg, 100)
    near = grid_of(home.latitude_deg + 1e-5, home.longitude_deg + 1e-5, 100)
    assert near == grid and grid.spacing_m == 100
    assert grid.lat_e7 <= round(home.latitude_deg * 1e7)
    assert grid.lon_e7 <= round(home.longitude_deg * 1e7)
    cache = TerrainCache()
    assert cache.missing(grid) == FULL_MASK and not cache.known(grid)
    assert cache.request_due(0, grid, 0.0) and not cache.request_due(0, grid, 1.9)
    assert cache.request_due(1, grid, 1.9)  # each link its own 2 s
    assert cache.request_due(0, grid, 2.0)
    other = dataclasses.replace(grid, lat_e7=grid.lat_e7 + 1)
    assert not cache.accept(other, 0, (0,) * 16, grid) and cache.ignored == 1
    assert not cache.accept(grid, 56, (0,) * 16, grid)
    for bit in range(55):
        assert cache.accept(grid, bit, (488,) * 16, grid)
    assert cache.missing(grid) == 1 << 55
    cache.accept(grid, 55, (488,) * 16, grid)
    assert cache.known(grid) and cache.loaded_blocks() == 56
    assert not cache.request_due(0, grid, 100.0)


# -- GUIDED -----------------------------------------------------------------------------------
def test_guided_flies_arducopters_cascade_limited_by_wpnav(params: Params, hover: Truth) -> None:
    g = params.physics.gravity_m_s2
    far = HoldPoint(hover.x_m + 20.0, hover.z_m)
    theta, thrust = guided_command(params, hover, far, 500.0, 250.0)
    assert theta == pytest.approx(math.atan2(2.5, g))  # WPNAV_ACCEL 2.5 m/s^2
    assert thrust == hold_command(params, hover, far)[1]
    near = HoldPoint(hover.x_m + 0.5, hover.z_m)
    assert guided_command(params, hover, near, 500.0, 250.0)[0] == pytest.approx(
        math.atan2(2.0 * 1.0 * 0.5, g)
    )
    moving = _at(hover, vx_m_s=5.0)  # at WPNAV_SPEED toward it: no more push
    assert guided_command(params, moving, far, 500.0, 250.0)[0] == pytest.approx(0.0)
    here = HoldPoint(hover.x_m, hover.z_m)
    assert guided_command(params, hover, here, 500.0, 250.0)[0] == 0.0


# -- the autopilot's SITL rules ---------------------------------------------------------------
def test_arming_is_refused_failed_with_the_reason_until_the_ekf_is_ready(
    params: Params, landed: Truth
) -> None:
    _, ap, _ = _vehicle(params, ekf_wait_s=5.0)
    ap.take_notices()
    assert ap.on_arm(ARM, 0.5, landed, False) is Result.FAILED and not ap.armed
    notice = ap.take_notices()[-1]
    assert (notice.severity, notice.text) == (Severity.CRITICAL, "Arm: Gyros inconsistent")
    assert ap.on_arm(ARM, 5.0, landed, False) is Result.ACCEPTED and ap.armed
    assert ap.take_notices()[-1].text == "Arming motors"  # ArduCopter SITL's words
    assert ap.counters.arming_refused == 1


def test_thrust_is_a_throttle_through_the_true_motor_map_not_mot_thst_hover(
    params: Params, hover: Truth
) -> None:
    vehicle, ap, _ = _vehicle(params, hover_throttle=0.424)
    ap.store.set("GUID_OPTIONS", 8)
    assert ap.on_arm(ARM, 0.0, hover, True) is Result.ACCEPTED
    assert ap.on_mode(ModeRequest(FlightMode.OFFBOARD, "20", GCS, 176), 0.0, hover) is (
        Result.ACCEPTED
    )
    q = tuple(frames.theta_to_quaternion(0.1))
    sp = AttitudeSetpoint(0, q, 0.424, 1, 1, GCS)
    assert ap.on_setpoint(sp, 0.1)
    tilted = dataclasses.replace(hover, theta_rad=0.1)
    theta, thrust = ap.command(tilted)
    assert theta == pytest.approx(0.1)
    assert thrust == pytest.approx(params.physics.hover_thrust_n / math.cos(0.1))  # boosted
    assert ap.applied_throttle == pytest.approx(0.424 / math.cos(0.1) * math.cos(0.1))
    ap.store.set("ATC_ANGLE_BOOST", 0)
    assert ap.command(tilted)[1] == pytest.approx(params.physics.hover_thrust_n)
    # MOT_THST_HOVER (0.35) plays no part in the thrust
    ap.store.set("MOT_THST_HOVER", 0.5)
    assert ap.command(tilted)[1] == pytest.approx(params.physics.hover_thrust_n)
    assert vehicle.summary()["hover_throttle_true"] == 0.424


def test_takeoff_only_from_the_ground_then_guided_holds_and_flies_position_targets(
    params: Params, landed: Truth, hover: Truth
) -> None:
    _, ap, _ = _vehicle(params)
    ap.on_mode(ModeRequest(FlightMode.GUIDED, "4", GCS, 176), 0.0, landed)
    ap.on_arm(ARM, 0.0, landed, False)
    airborne = _at(hover, z_m=3.0)
    assert ap.on_takeoff(TakeoffRequest(3.0, GCS, 22), 0.0, airborne) is Result.FAILED
    assert ap.on_takeoff(TakeoffRequest(3.0, GCS, 22), 0.0, landed) is Result.ACCEPTED
    ap.tick(5.0, dataclasses.replace(airborne, contact=Contact.TAUT))  # reached: holds there
    expected = guided_command(params, airborne, HoldPoint(0.0, 3.0), 500.0, 250.0)
    assert ap.command(airborne) == expected
    target = PositionTarget((2.0, 0.0, -4.0), None, True, 1, 1, GCS)
    assert ap.on_position_target(target, 6.0, airborne)
    assert ap.command(airborne) == guided_command(
        params, airborne, HoldPoint(2.0, 4.0), 500.0, 250.0
    )
    bad = PositionTarget(None, (1.0, 0.0, 0.0), False, 1, 1, GCS)
    moved = _at(airborne, x_m=1.0)
    assert not ap.on_position_target(bad, 7.0, moved)  # holds where it is
    assert ap.command(moved) == guided_command(params, moved, HoldPoint(1.0, 3.0), 500.0, 250.0)
    assert ap.counters.position_targets == 1


def test_land_disarms_on_touchdown_and_the_ground_after_disarm_delay(
    params: Params, landed: Truth, hover: Truth
) -> None:
    _, ap, _ = _vehicle(params)
    ap.on_mode(ModeRequest(FlightMode.GUIDED, "4", GCS, 176), 0.0, landed)
    ap.on_arm(ARM, 0.0, landed, False)
    ap.tick(9.9, landed)
    assert ap.armed
    ap.tick(10.0, landed)  # DISARM_DELAY 10 s on the ground without a take-off
    assert not ap.armed and ap.take_notices()[-1].text == "Disarming motors"
    ap.on_arm(ARM, 20.0, landed, False)
    ap.tick(20.5, hover)  # airborne
    ap.on_mode(ModeRequest(FlightMode.LAND, "9", GCS, 176), 21.0, hover)
    ap.tick(25.0, landed)
    assert not ap.armed


# -- the payload system -----------------------------------------------------------------------
def test_payload_frames_carry_its_own_ids_and_sequence() -> None:
    enc = PayloadEncoder(7, Home())
    parser = mavlink.MAVLink(None)
    frames_out = [enc.pack(enc.heartbeat()), enc.pack(enc.attitude(100))]
    frames_out.append(enc.pack(enc.position((1.0, 0.0, -2.0), (0.5, 0.0, -0.1), 100)))
    msgs = [parser.decode(bytearray(f)) for f in frames_out]
    assert [m.get_srcSystem() for m in msgs] == [7, 7, 7]
    assert [m.get_srcComponent() for m in msgs] == [PAYLOAD_COMPONENT_ID] * 3 == [35] * 3
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    hb, att, pos = msgs
    assert (hb.type, hb.autopilot, hb.base_mode) == (mavlink.MAV_TYPE_AIRSHIP,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0)  # fmt: skip
    assert (att.roll, att.pitch, att.yaw) == (0.0, 0.0, 0.0)
    assert pos.relative_alt == 2000 and pos.alt == 490_000
    assert (pos.vx, pos.vy, pos.vz, pos.hdg) == (50, 0, -10, 0)


def test_the_payload_is_at_the_end_of_the_taut_line_or_resting(hover: Truth) -> None:
    swung = _at(hover, x_m=1.0, z_m=3.0, phi_rad=0.3, omega_rad_s=0.5, vx_m_s=0.2)
    kin = payload_kinematics(swung, 1.5, (0.0, 0.0))
    assert kin.p_ned_m == pytest.approx(
        (1.0 + 1.5 * math.sin(0.3), 0.0, -(3.0 - 1.5 * math.cos(0.3)))
    )
    assert kin.v_ned_m_s[0] == pytest.approx(0.2 + 1.5 * 0.5 * math.cos(0.3))
    assert kin.v_ned_m_s[2] == pytest.approx(-(1.5 * 0.5 * math.sin(0.3)))
    slack = dataclasses.replace(swung, contact=Contact.SLACK)
    rest = payload_kinematics(slack, 1.5, (0.4, 0.0))
    assert rest.resting and rest.p_ned_m == (0.4, 0.0, -0.0) and rest.v_ned_m_s == (0.0,) * 3


def test_the_payload_system_is_routed_at_1_and_10_hz_on_the_vehicle_clock(
    params: Params, landed: Truth
) -> None:
    vehicle, _, sent = _vehicle(params, payload_sysid=2)
    for k in range(0, 201):  # 2 s in 10 ms turns
        vehicle.send_due(k / 100, k * 10, landed, (0.0, 0.0), ())
    kinds = [m.get_type() for _, m in sent.routed]
    assert kinds.count("HEARTBEAT") == 3  # at 0, 1 and 2 s
    assert kinds.count("GLOBAL_POSITION_INT") == kinds.count("ATTITUDE") == 21
    assert vehicle.summary()["payload_messages"] == len(kinds)


# -- the decoder ------------------------------------------------------------------------------
def _decode(flavour: Flavour, msg: Any) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    raw = msg.pack(mav)
    return VehicleDecoder(flavour).decode(mavlink.MAVLink(None).decode(bytearray(raw)))


def test_the_decoder_reads_arducopters_stream_terrain_and_position_messages() -> None:
    req = mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 10, 1)
    assert _decode(ARDU, req) == DataStreamRequest(StreamGroup.EXTRA1, 10.0, GCS)
    stop = mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_ALL, 10, 0)
    assert _decode(ARDU, stop) == DataStreamRequest(None, 0.0, GCS)
    assert isinstance(_decode(Flavour.PX4, req), Ignored)  # PX4 ignores it, as before
    data = mavlink.MAVLink_terrain_data_message(473880745, 85202231, 100, 3, [488] * 16)
    assert _decode(ARDU, data) == TerrainData(473880745, 85202231, 100, 3, (488,) * 16, GCS)
    target = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, 2.0, 0.0, -3.0,
        0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    ev = _decode(ARDU, target)
    assert ev.p_ned_m == (2.0, 0.0, -3.0) and ev.v_ned_m_s is None and ev.valid
    body = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0b110111111000, 2.0, 0.0, -3.0,
        0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    assert not _decode(ARDU, body).valid


def test_request_message_answers_once_on_the_link_that_asked(params: Params, hover: Truth) -> None:
    vehicle, _, sent = _vehicle(params, links=2)
    acks: list[tuple[int, Result]] = []

    def ack(command: int, result: Result, peer: Peer) -> None:
        acks.append((command, result))

    demand = StreamRequest(Stream.ATTITUDE_DEMAND, GCS, 512)
    assert vehicle.handle(demand, 1, 2.0, hover, ack, ())
    assert acks == [(512, Result.ACCEPTED)]
    assert [(i, m.get_type()) for i, m in sent.to] == [(1, "ATTITUDE_TARGET")]
    terrain = StreamRequest(Stream.TERRAIN, GCS, 512)
    assert vehicle.handle(terrain, 0, 2.0, hover, ack, ())
    assert [m.get_type() for i, m in sent.to if i == 0] == ["TERRAIN_REPORT", "TERRAIN_REQUEST"]
    # no load sensor: the process says UNSUPPORTED; the version: the process answers it
    assert not vehicle.handle(StreamRequest(Stream.LOAD_ANGLE, GCS, 512), 0, 2.0, hover, ack, ())
    assert not vehicle.handle(StreamRequest(Stream.VERSION, GCS, 512), 0, 2.0, hover, ack, ())
    assert vehicle.handle(StreamRequest(Stream.LOAD_ANGLE, GCS, 512), 0, 2.0, hover, ack,
                          (Stream.LOAD_ANGLE,))  # fmt: skip
    assert sent.to[-1][1].get_type() == "DEBUG_VECT"


def _guided_swing(params: Params, swing_deg: float, seconds: float) -> tuple[float, float]:
    """GUIDED position hold of a vehicle whose load swings from `swing_deg` at rest: the mean
    swing period [s] and the swing's decay time constant [s] (from the peaks)."""
    hover = load_scenario("hover")
    start = hover.initial_state.copy()
    start[4] = math.radians(swing_deg)  # released from rest at the angle
    physics = PlantPhysics(params, dataclasses.replace(hover, initial_state=start))
    t, phi = [], []
    for k in range(round(seconds * 100)):
        truth = physics.truth()
        theta, thrust = guided_command(params, truth, HoldPoint(0.0, truth.z_m), 500.0, 250.0)
        physics.advance(0.01, theta, thrust)
        t.append(k * 0.01)
        phi.append(truth.phi_rad)
    ups = [t[i] for i in range(1, len(phi)) if phi[i - 1] < 0.0 <= phi[i]]
    peaks = [(t[i], phi[i]) for i in range(1, len(phi) - 1)
             if phi[i - 1] < phi[i] >= phi[i + 1] and phi[i] > 1e-3]  # fmt: skip
    (t0, p0), (t1, p1) = peaks[0], peaks[3]
    return (ups[4] - ups[0]) / 4.0, (t1 - t0) / math.log(p0 / p1)


def test_guided_hold_swings_between_the_free_and_the_fixed_pivot_and_damps(
    params: Params,
) -> None:
    """ArduCopter SITL's masses (3.0 kg frame, 0.5 kg payload, 1.5 m line): it measured a
    2.35 s period in GUIDED hold, between the free two-body 2.275 s and the fixed pivot
    2.457 s, decaying with ~5 s. A position controller holds the pivot partly: the period
    lies between the two limits, and it damps faster than the line's own alpha."""
    p = dataclasses.replace(params.physics, vehicle_mass_kg=3.0, load_mass_kg=0.5)
    sitl = dataclasses.replace(params, physics=p)
    g_l = p.gravity_m_s2 / p.cable_length_m
    free = 2.0 * math.pi / math.sqrt(g_l * (1.0 + p.load_mass_kg / p.vehicle_mass_kg))
    fixed = 2.0 * math.pi / math.sqrt(g_l)
    period, tau = _guided_swing(sitl, 5.0, 20.0)
    assert free < period < fixed
    assert tau < 1.0 / (p.swing_damping_per_s / 2.0)  # the line alone: 2 / alpha = 20 s


def test_vfr_hud_in_extra2_reports_the_motors_throttle_in_percent(
    params: Params, hover: Truth
) -> None:
    vehicle, _, sent = _vehicle(params)
    vehicle.streams.request_group(0, StreamGroup.EXTRA2, 4, 0.0)
    assert Stream.HUD in vehicle.streams.due(0, 0.0)
    climbing = _at(hover, vx_m_s=3.0, vz_m_s=1.0)
    assert climbing.thrust_cmd_n == pytest.approx(params.physics.hover_thrust_n)
    vehicle.handle(StreamRequest(Stream.HUD, GCS, 512), 0, 1.0, climbing, lambda *a: None, ())
    hud = sent.to[-1][1]
    assert hud.get_type() == "VFR_HUD"
    assert hud.throttle == 42  # the hover throttle 0.424 of the loaded vehicle, in %
    assert hud.groundspeed == pytest.approx(3.0) and hud.climb == pytest.approx(1.0)
    assert hud.heading == 0 and hud.alt == pytest.approx(Home().altitude_amsl_m + hover.z_m)
