"""The autopilot's rules, one PX4 / ArduCopter rule a test, as docs/plant-sim.md states them.

In process, without sockets or physics stepping: each test hands the state machine the truth
it would see (a hover state moved where the rule needs it) and checks what it decides. What
the vehicle should fly is computed with the autopilot's own controllers (`plant_sim.hold`)
for the hold point or climb rate the rule names, so equality is exact: the rule is about
*which* point or rate, not about the controllers' gains. These tests were written to kill the
mutants `make mutation` found alive in plant_sim/autopilot.py (docs/testing.md).
"""

from __future__ import annotations

import dataclasses

import pytest

from mavlink_bridge.autopilot_side import VehicleEncoder
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    LandRequest,
    ModeRequest,
    ParamSetRequest,
    Peer,
    Result,
    Severity,
    TakeoffRequest,
)
from mavlink_bridge.vehicle_state import Home, LandedState, VehicleStatus
from plant_sim.autopilot import TAKEOFF_KP_PER_S, Autopilot, climb_rate_from_thrust
from plant_sim.contact import Contact
from plant_sim.hold import HoldPoint, climb_rate_thrust, hold_command, hold_x_theta
from plant_sim.params import ParamStore
from plant_sim.physics import PlantPhysics, Truth
from slung_load_model import Params, frames, load_scenario

GCS = Peer(245, 190)
PX4, ARDUPILOT = Flavour.PX4, Flavour.ARDUPILOT
ARM = ArmRequest(arm=True, force=False, peer=GCS, command=400)
DISARM = ArmRequest(arm=False, force=False, peer=GCS, command=400)
FORCED_DISARM = ArmRequest(arm=False, force=True, peer=GCS, command=400)
STREAM_DT_S = 0.25  # 4 Hz (> 2 Hz), exact in binary so that boundaries are hit exactly
STATUSTEXT_MAX_CHARS = 50  # MAVLink STATUSTEXT.text


# -- helpers ----------------------------------------------------------------------------------
def _ap(params: Params, flavour: Flavour = PX4, **kw: object) -> Autopilot:
    return Autopilot(flavour, params, ParamStore(flavour), **kw)  # type: ignore[arg-type]


def _sp(theta: float = 0.0, thrust: float | None = 0.5, **kw: object) -> AttitudeSetpoint:
    q = kw.pop("q", tuple(frames.theta_to_quaternion(theta)))
    fields = {"stamp_ms": 0, "to_system": 1, "to_component": 1, "peer": GCS} | kw
    return AttitudeSetpoint(q_wxyz=q, thrust=thrust, **fields)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def hover(params: Params) -> Truth:
    """In the air, line taut, at rest at the local origin, level."""
    return PlantPhysics(params, load_scenario("hover")).truth()


@pytest.fixture(scope="module")
def landed(params: Params) -> Truth:
    return PlantPhysics(params, load_scenario("hover"), ground_start=True).truth()


def _at(truth: Truth, **values: float) -> Truth:
    """`truth` with some of x_m, z_m, vx_m_s, vz_m_s replaced."""
    state = truth.state.copy()
    for i, name in enumerate(("x_m", "z_m", "vx_m_s", "vz_m_s")):
        if name in values:
            state[i] = values.pop(name)
    assert not values, f"unknown fields {values}"
    return dataclasses.replace(truth, state=state)


def _mode(ap: Autopilot, mode: FlightMode | None, now: float, truth: Truth | None) -> Result:
    return ap.on_mode(ModeRequest(mode, str(mode), GCS, 176), now, truth)


def _stream(ap: Autopilot, start_s: float, n: int, **sp: object) -> float:
    """n setpoints STREAM_DT_S apart from start_s; the time of the last."""
    t = start_s
    for k in range(n):
        t = start_s + k * STREAM_DT_S
        assert ap.on_setpoint(_sp(**sp), t)  # type: ignore[arg-type]
    return t


def _engaged_px4(params: Params, truth: Truth, **sp: object) -> tuple[Autopilot, float]:
    """A PX4 autopilot armed in OFFBOARD after 1.25 s of setpoints; the last setpoint's time."""
    ap = _ap(params)
    last = _stream(ap, 0.0, 6, **sp)  # 0 .. 1.25 s
    assert ap.on_arm(ARM, last, truth, True) is Result.ACCEPTED
    assert _mode(ap, FlightMode.OFFBOARD, last, truth) is Result.ACCEPTED and ap.engaged
    ap.take_notices()
    return ap, last


def _engaged_ardupilot(params: Params, truth: Truth, now: float = 0.0) -> Autopilot:
    ap = _ap(params, ARDUPILOT)
    assert ap.on_arm(ARM, now, truth, True) is Result.ACCEPTED
    assert _mode(ap, FlightMode.OFFBOARD, now, truth) is Result.ACCEPTED and ap.engaged
    ap.take_notices()
    return ap


def _said(ap: Autopilot) -> list[tuple[Severity, str, str | None]]:
    """(severity, STATUSTEXT, the PX4 event's text or None) of each notice since the last call."""
    return [
        (n.severity, n.text, None if n.event is None else n.event.text()) for n in ap.take_notices()
    ]


# -- boot -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("flavour", "ground_start", "mode", "landed_state"),
    [
        (PX4, False, FlightMode.POSITION, LandedState.IN_AIR),
        (ARDUPILOT, False, FlightMode.ALTITUDE_HOLD, LandedState.IN_AIR),
        (PX4, True, FlightMode.LOITER, LandedState.ON_GROUND),
        (ARDUPILOT, True, FlightMode.STABILIZED, LandedState.ON_GROUND),
    ],
)
def test_it_boots_disarmed_in_a_hold_mode_and_in_the_air_unless_started_on_the_ground(
    params: Params,
    flavour: Flavour,
    ground_start: bool,
    mode: FlightMode,
    landed_state: LandedState,
) -> None:
    """`--start air` (the constructor's default): POSCTL / ALT_HOLD; `--start ground`: PX4
    SITL's AUTO.LOITER, ArduCopter's STABILIZE, landed. Never armed, engaged or in failsafe."""
    # the default is not passed: it is what `--start air` relies on
    ap = _ap(params, flavour, ground_start=True) if ground_start else _ap(params, flavour)
    assert ap.status == VehicleStatus(
        flavour=flavour,
        mode=mode,
        armed=False,
        engaged=False,
        failsafe=False,
        motors_stopped=False,
        landed_state=landed_state,
    )


# -- what it says -----------------------------------------------------------------------------
def test_px4_says_what_it_does_in_its_own_words(
    params: Params, hover: Truth, landed: Truth
) -> None:
    """The STATUSTEXT (and, for PX4, the event) an operator and the offboard process read:
    PX4's words, PX4's severities."""
    info, critical, warning = Severity.INFO, Severity.CRITICAL, Severity.WARNING
    ap = _ap(params, allow_forced_disarm=True)
    assert ap.on_arm(ARM, 0.0, hover, True) is Result.ACCEPTED
    armed = "Armed by external command"
    assert _said(ap) == [(info, armed, armed)]
    assert ap.on_arm(DISARM, 0.1, hover, True) is Result.DENIED
    denied = "Disarming denied: not landed"
    assert _said(ap) == [(critical, denied, denied)]
    assert ap.on_arm(FORCED_DISARM, 0.2, hover, True) is Result.ACCEPTED
    assert _said(ap) == [(critical, "Forced disarm in flight: motors stopped", None)]
    assert ap.on_arm(ARM, 0.3, hover, True) is Result.DENIED
    assert _said(ap) == [(critical, "Arming denied: motors stopped in flight", None)]

    ground = _ap(params, ground_start=True)
    ground.on_arm(ARM, 0.0, landed, False)
    ground.take_notices()
    assert ground.on_arm(DISARM, 0.5, landed, False) is Result.ACCEPTED
    disarmed = "Disarmed by external command"
    assert _said(ground) == [(info, disarmed, disarmed)]
    assert _mode(ground, FlightMode.OFFBOARD, 1.0, landed) is Result.TEMPORARILY_REJECTED
    assert _said(ground) == [(critical, "Switching to Offboard is currently not available", None)]
    assert ground.on_mode(ModeRequest(None, "ACRO 9", GCS, 176), 1.0, landed) is (
        Result.UNSUPPORTED
    )
    assert _said(ground) == [(warning, "Unsupported mode ACRO 9", None)]


def test_events_are_numbered_on_from_the_boot_sequence_without_a_gap(
    params: Params, landed: Truth
) -> None:
    """PX4's events protocol: each event carries the next sequence number and
    CURRENT_EVENT_SEQUENCE the newest; a ground station that sees a gap asks for the missing
    events. The vehicle-side encoder reports 0 before any event, so the first is 1, then 2..."""
    encoder = VehicleEncoder(mavlink.MAVLink(None, srcSystem=1, srcComponent=1), PX4)
    ap = _ap(params, ground_start=True)
    seen = [encoder.event_sequence]
    for k in range(3):
        ap.on_arm(ARM, float(k), landed, False)
        ap.on_arm(DISARM, k + 0.5, landed, False)
    for notice in ap.take_notices():
        assert notice.event is not None
        encoder.event(notice.event, 0)
        seen.append(encoder.event_sequence)
    assert seen == list(range(7)) and ap.event_sequence == 6


def test_an_events_log_level_is_the_severity_of_its_statustext(
    params: Params, hover: Truth
) -> None:
    """The EVENT's log levels (internal and external nibble) say what the STATUSTEXT's severity
    says: critical for the failsafe, info for arming."""
    ap = _ap(params)
    last = _stream(ap, 0.0, 6)
    ap.on_arm(ARM, last, hover, True)
    _mode(ap, FlightMode.OFFBOARD, last, hover)
    ap.tick(last + ap.setpoint_timeout_s + STREAM_DT_S, hover)
    notices = [n for n in ap.take_notices() if n.event is not None]
    assert [n.text for n in notices] == ["Armed by external command", "Failsafe activated"]
    for n in notices:
        assert n.event is not None
        assert n.event.log_levels == (int(n.severity) << 4) | int(n.severity)
    assert [n.severity for n in notices] == [Severity.INFO, Severity.CRITICAL]


def test_param_refusals_say_why(params: Params) -> None:
    """A refused PARAM_SET is announced (and the value kept): unknown, read-only, or the
    parameter's type and range."""
    ap = _ap(params)
    for name, value in (
        ("NOPE", 1.0),
        ("SIM_LOCKSTEP", 1.0),
        ("SIM_STEP_HZ", 10.5),
        ("MPC_THR_HOVER", 3.0),
    ):
        ap.on_param_set(ParamSetRequest(name, value, GCS))
    assert [(s, t) for s, t, _ in _said(ap)] == [
        (Severity.WARNING, "Unknown parameter NOPE"),
        (Severity.WARNING, "SIM_LOCKSTEP is read-only"),
        (Severity.WARNING, "SIM_STEP_HZ refused: integer [1, 1000]"),
        (Severity.WARNING, "MPC_THR_HOVER refused: [0.1, 0.8]"),
    ]
    assert ap.store.get("SIM_STEP_HZ") == 50 and ap.store.get("MPC_THR_HOVER") == 0.5
    ap.on_param_set(ParamSetRequest("MPC_THR_HOVER", 0.4, GCS))  # in range: set, not announced
    assert ap.store.get("MPC_THR_HOVER") == 0.4 and _said(ap) == []


# -- setpoints --------------------------------------------------------------------------------
def test_setpoints_are_counted_accepted_ignored_or_rejected(params: Params, hover: Truth) -> None:
    """The exit summary's counters: PX4 takes valid setpoints in any mode; ArduCopter ignores
    attitude targets outside GUIDED, and an ignore-thrust target (dropped, not taken)."""
    px4 = _ap(params)
    _stream(px4, 0.0, 5)
    assert not px4.on_setpoint(_sp(thrust=1.5), 2.0)
    c = px4.counters
    assert (c.setpoints_accepted, c.setpoints_ignored, c.setpoints_rejected) == (5, 0, 1)

    ardu = _ap(params, ARDUPILOT)
    for k in range(3):
        assert not ardu.on_setpoint(_sp(), 0.1 * k)  # ALT_HOLD: not acted on
    assert _mode(ardu, FlightMode.OFFBOARD, 1.0, hover) is Result.ACCEPTED
    _stream(ardu, 1.0, 4)
    assert not ardu.on_setpoint(_sp(thrust=None), 2.0)
    c = ardu.counters
    assert (c.setpoints_accepted, c.setpoints_ignored, c.setpoints_rejected) == (4, 4, 0)


def test_a_rejection_warning_fits_one_statustext(params: Params) -> None:
    """The warning names what was wrong, cut to STATUSTEXT's 50 characters."""
    ap = _ap(params)
    assert not ap.on_setpoint(_sp(q=(1.0e30, 0.0, 0.0, 0.0)), 0.0)  # finite, far from unit
    assert not ap.on_setpoint(_sp(q=(float("nan"), 0.0, 0.0, 0.0)), 1.0)
    (severity, huge, _), (_, nan, _) = _said(ap)
    assert severity is Severity.WARNING
    assert huge.startswith("Setpoint rejected: |q| = 1000000") and len(huge) <= 50
    assert nan == "Setpoint rejected: quaternion not finite"
    assert ap.counters.rejected_reasons == {"quaternion": 2}


def test_rejection_warnings_may_come_once_a_second(params: Params) -> None:
    """At most one warning per second: one second apart is allowed, half a second is not."""
    ap = _ap(params)
    for t in (0.0, 0.5, 1.0):
        assert not ap.on_setpoint(_sp(thrust=-1.0), t)
    assert len(_said(ap)) == 2 and ap.counters.setpoints_rejected == 3


# -- OFFBOARD entry (PX4) ---------------------------------------------------------------------
def test_a_stream_with_gaps_of_exactly_half_a_second_counts(params: Params) -> None:
    """PX4's entry rule: setpoints with gaps <= 0.5 s (2 Hz) for >= 1 s; the request may come
    up to 0.5 s after the last."""
    ap = _ap(params)
    for t in (0.0, 0.5, 1.0):
        assert ap.on_setpoint(_sp(), t)
    assert ap.offboard_available(1.5)
    assert _mode(ap, FlightMode.OFFBOARD, 1.5, None) is Result.ACCEPTED


def test_px4_flies_the_last_streamed_setpoint_from_the_moment_it_enters_offboard(
    params: Params, hover: Truth
) -> None:
    """PX4 requires the stream before OFFBOARD so that it has a setpoint to fly on entry."""
    ap, _ = _engaged_px4(params, hover, theta=0.1, thrust=0.6)
    theta, thrust = ap.command(hover)
    assert theta == pytest.approx(0.1)
    assert thrust == pytest.approx(0.6 * params.physics.hover_thrust_n / 0.5)


def test_px4_keeps_what_a_setpoint_ignores_level_and_hover_thrust_before_any(
    params: Params, hover: Truth
) -> None:
    """type_mask ignoring the attitude (or the thrust) keeps the previous one; before any,
    that is level (and the hover thrust)."""
    ap, _ = _engaged_px4(params, hover, q=None, thrust=0.6)
    assert ap.command(hover)[0] == 0.0
    ap, _ = _engaged_px4(params, hover, theta=0.1, thrust=None)
    assert ap.command(hover) == pytest.approx((0.1, params.physics.hover_thrust_n))


def test_setpoints_alone_never_switch_the_mode(params: Params, hover: Truth) -> None:
    """Streaming setpoints makes OFFBOARD *available*; only a mode request enters it."""
    ap = _ap(params)
    ap.on_arm(ARM, 0.0, hover, True)
    _stream(ap, 0.0, 12)
    assert ap.mode is FlightMode.POSITION and not ap.engaged and not ap.take_engagement()


def test_a_disarmed_vehicle_never_makes_thrust(params: Params, landed: Truth, hover: Truth) -> None:
    """PX4 accepts OFFBOARD while disarmed (the offboard process may select it before arming);
    the motors still idle until armed, whatever the setpoints say."""
    for ap, truth in ((_ap(params, ground_start=True), landed), (_ap(params), hover)):
        last = _stream(ap, 0.0, 6, theta=0.1, thrust=0.9)
        assert _mode(ap, FlightMode.OFFBOARD, last, truth) is Result.ACCEPTED
        assert not ap.armed and ap.command(truth) == (0.0, 0.0)


def test_armed_on_the_ground_the_rotors_idle_in_a_hold_mode_and_after_landing(
    params: Params, landed: Truth
) -> None:
    ap = _ap(params, ground_start=True)
    ap.on_arm(ARM, 0.0, landed, False)
    assert ap.mode is FlightMode.LOITER and ap.command(landed) == (0.0, 0.0)
    ap.on_land(LandRequest(GCS, 21), 0.1, landed)
    assert ap.mode is FlightMode.LAND and ap.command(landed) == (0.0, 0.0)


# -- the offboard-loss failsafe (PX4) ---------------------------------------------------------
def test_the_loss_failsafe_needs_more_than_com_of_loss_t_of_silence(
    params: Params, hover: Truth
) -> None:
    """In OFFBOARD, no valid setpoint for COM_OF_LOSS_T: exactly that long is not yet a loss."""
    ap, last = _engaged_px4(params, hover)
    timeout = ap.store.get("COM_OF_LOSS_T")
    ap.tick(last + timeout, hover)
    assert ap.mode is FlightMode.OFFBOARD and not ap.failsafe
    ap.tick(last + timeout + STREAM_DT_S, hover)
    assert ap.mode is FlightMode.POSITION and ap.failsafe


@pytest.mark.parametrize(
    ("action", "fallback", "words"),
    [
        (0, FlightMode.POSITION, "Position mode"),
        (1, FlightMode.ALTITUDE_HOLD, "Altitude mode"),
        (3, FlightMode.RETURN, "Return"),
        (4, FlightMode.LAND, "Land"),
        (5, FlightMode.LOITER, "Hold"),
    ],
)
def test_the_failsafe_switches_to_com_obl_rc_act_and_its_event_names_it(
    params: Params, hover: Truth, action: int, fallback: FlightMode, words: str
) -> None:
    """COM_OBL_RC_ACT picks the fallback; the STATUSTEXT says only "Failsafe activated", the
    event (failsafe_action_t) names where it went."""
    ap, last = _engaged_px4(params, hover)
    ap.store.set("COM_OBL_RC_ACT", action)
    ap.tick(last + 2.0, hover)
    assert ap.mode is fallback
    event = f"Failsafe activated: switching to {words}"
    assert _said(ap) == [(Severity.CRITICAL, "Failsafe activated", event)]


def test_the_failsafe_holds_where_the_vehicle_was_when_it_happened(
    params: Params, hover: Truth
) -> None:
    """The fallback mode holds the position where it began, not where OFFBOARD began."""
    ap, last = _engaged_px4(params, hover)  # OFFBOARD entered at the origin
    away = _at(hover, x_m=3.0, z_m=2.0)
    ap.tick(last + 2.0, away)
    assert ap.mode is FlightMode.POSITION
    drifted = _at(hover, x_m=3.4, z_m=2.2, vx_m_s=0.3, vz_m_s=0.1)
    for _ in range(2):
        assert ap.command(drifted) == hold_command(params, drifted, HoldPoint(3.0, 2.0))


def test_the_vehicle_returns_to_offboard_only_if_offboard_was_the_users_choice(
    params: Params, hover: Truth
) -> None:
    """PX4 keeps the user's intention through the failsafe. A failsafe of a vehicle that was
    never asked for OFFBOARD (the lockstep watchdog's) must not put it there when setpoints
    come."""
    ap = _ap(params)
    ap.on_arm(ARM, 0.0, hover, True)
    last = _stream(ap, 0.0, 6)
    ap.failsafe_now(last, hover, "lockstep: no answer")
    assert ap.mode is FlightMode.POSITION and ap.failsafe
    ap.on_setpoint(_sp(), last + STREAM_DT_S)
    assert ap.mode is FlightMode.POSITION and not ap.engaged


@pytest.mark.parametrize("request_kind", ["land", "takeoff", "mode"])
def test_a_request_after_the_failsafe_is_not_undone_when_setpoints_come_back(
    params: Params, hover: Truth, request_kind: str
) -> None:
    """A land, take-off or mode request overrides the failsafe (VehicleStatus.failsafe turns
    False): setpoints that come back then must not return the vehicle to OFFBOARD."""
    ap, last = _engaged_px4(params, hover)
    now = last + 2.0
    ap.tick(now, hover)
    assert ap.failsafe and ap.mode is FlightMode.POSITION
    if request_kind == "land":
        assert ap.on_land(LandRequest(GCS, 21), now, hover) is Result.ACCEPTED
        expected = FlightMode.LAND
    elif request_kind == "takeoff":
        assert ap.on_takeoff(TakeoffRequest(None, GCS, 22), now, hover) is Result.ACCEPTED
        expected = FlightMode.TAKEOFF
    else:
        assert _mode(ap, FlightMode.LOITER, now, hover) is Result.ACCEPTED
        expected = FlightMode.LOITER
    assert not ap.status.failsafe
    _stream(ap, now + STREAM_DT_S, 4)
    assert ap.mode is expected and not ap.engaged


# -- hold modes, take-off, landing ------------------------------------------------------------
def test_a_hold_mode_holds_the_position_where_it_began(params: Params, hover: Truth) -> None:
    """Every hold mode: PD hold of the position where the mode began (docs/plant-sim.md)."""
    ap = _ap(params)
    began = _at(hover, x_m=1.0, z_m=5.0)
    ap.on_arm(ARM, 0.0, began, True)
    assert _mode(ap, FlightMode.LOITER, 0.0, began) is Result.ACCEPTED
    drifted = _at(hover, x_m=1.5, z_m=4.6, vx_m_s=0.2, vz_m_s=-0.1)
    for _ in range(2):
        assert ap.command(drifted) == hold_command(params, drifted, HoldPoint(1.0, 5.0))


@pytest.mark.parametrize(("flavour", "speed_m_s"), [(PX4, None), (ARDUPILOT, 0.5)])
def test_land_descends_at_the_landing_speed_holding_x_where_it_was_commanded(
    params: Params, hover: Truth, flavour: Flavour, speed_m_s: float | None
) -> None:
    """AUTO.LAND / NAV_LAND: down at MPC_LAND_SPEED (ArduCopter: LAND_SPEED, 50 cm/s),
    holding the x where the landing began."""
    ap = _ap(params, flavour)
    if speed_m_s is None:
        speed_m_s = ap.store.get("MPC_LAND_SPEED")
    began = _at(hover, x_m=1.0, z_m=5.0)
    ap.on_arm(ARM, 0.0, began, True)
    assert ap.on_land(LandRequest(GCS, 21), 0.0, began) is Result.ACCEPTED
    drifted = _at(hover, x_m=1.5, z_m=4.6, vx_m_s=0.2, vz_m_s=-0.1)
    for _ in range(2):
        theta, thrust = ap.command(drifted)
        assert theta == hold_x_theta(drifted, HoldPoint(1.0, 5.0))
        assert thrust == climb_rate_thrust(params, drifted, -speed_m_s)


def test_px4_takeoff_climbs_toward_the_altitude_holding_x_where_it_was_commanded(
    params: Params, hover: Truth
) -> None:
    """AUTO.TAKEOFF: climb at up to MPC_TKO_SPEED, slowing in the last metre and a half
    (TAKEOFF_KP_PER_S per metre to go), over the x where the take-off began."""
    ap = _ap(params)
    began = _at(hover, x_m=0.4, z_m=1.0)
    ap.on_arm(ARM, 0.0, began, True)
    assert ap.on_takeoff(TakeoffRequest(None, GCS, 22), 0.0, began) is Result.ACCEPTED
    target = ap.store.get("MIS_TAKEOFF_ALT")  # home at the local origin
    assert ap.mode is FlightMode.TAKEOFF and ap.status.landed_state is LandedState.TAKEOFF
    for climbing in (
        _at(hover, x_m=0.6, z_m=1.3, vx_m_s=0.1, vz_m_s=0.5),  # 1.2 m to go: 1.2 m/s
        _at(hover, x_m=0.5, z_m=target + 0.3, vz_m_s=0.2),  # overshot: back down
    ):
        theta, thrust = ap.command(climbing)
        rate = TAKEOFF_KP_PER_S * (target - climbing.z_m)
        assert theta == hold_x_theta(climbing, HoldPoint(0.4, target))
        assert thrust == climb_rate_thrust(params, climbing, rate)


@pytest.mark.parametrize(("flavour", "cap_m_s"), [(PX4, 2.0), (ARDUPILOT, 1.5)])
def test_takeoff_climb_rate_is_capped(
    params: Params, hover: Truth, flavour: Flavour, cap_m_s: float
) -> None:
    """Far below the altitude the climb rate is the cap: PX4's MPC_TKO_SPEED (set here to
    2 m/s), ArduCopter's 1.5 m/s in this plant."""
    ap = _ap(params, flavour)
    if flavour is PX4:
        ap.store.set("MPC_TKO_SPEED", cap_m_s)
    ap.on_arm(ARM, 0.0, hover, True)
    if flavour is ARDUPILOT:
        _mode(ap, FlightMode.GUIDED, 0.0, hover)
    request = TakeoffRequest(498.0 if flavour is PX4 else 10.0, GCS, 22)  # 10 m up
    assert ap.on_takeoff(request, 0.0, hover) is Result.ACCEPTED
    climbing = _at(hover, z_m=0.5, vz_m_s=cap_m_s - 0.1)  # near the cap: thrust not saturated
    assert ap.command(climbing)[1] == climb_rate_thrust(params, climbing, cap_m_s)


def test_after_takeoff_px4_loiters_at_the_takeoff_altitude(params: Params, hover: Truth) -> None:
    """AUTO.TAKEOFF hands over to AUTO.LOITER within 0.2 m of the altitude, which it then
    holds (not the height where the hand-over happened)."""
    ap = _ap(params)
    ap.on_arm(ARM, 0.0, hover, True)
    ap.on_takeoff(TakeoffRequest(None, GCS, 22), 0.0, hover)
    target = ap.store.get("MIS_TAKEOFF_ALT")
    ap.tick(1.0, _at(hover, x_m=0.5, z_m=target - 0.3, vz_m_s=0.3))
    assert ap.mode is FlightMode.TAKEOFF
    ap.tick(2.0, _at(hover, x_m=0.5, z_m=target - 0.1, vz_m_s=0.2))
    assert ap.mode is FlightMode.LOITER and ap.status.landed_state is LandedState.IN_AIR
    later = _at(hover, x_m=0.6, z_m=target - 0.05, vz_m_s=0.1)
    assert ap.command(later) == hold_command(params, later, HoldPoint(0.5, target))


def test_takeoff_altitudes_are_counted_from_home(params: Params, hover: Truth) -> None:
    """PX4 NAV_TAKEOFF: param7 above mean sea level (home 400 m AMSL here); MIS_TAKEOFF_ALT
    and ArduCopter's height: above home. Home lies 10 m below the local origin (`--start
    air`), so 15 m above home is z = 5 m."""
    home = Home(altitude_amsl_m=400.0, below_origin_m=10.0)
    at_target = _at(hover, z_m=4.9)

    by_nav_takeoff = _ap(params, home=home)
    by_nav_takeoff.on_arm(ARM, 0.0, hover, True)
    by_nav_takeoff.on_takeoff(TakeoffRequest(415.0, GCS, 22), 0.0, hover)
    by_mode = _ap(params, home=home)
    by_mode.store.set("MIS_TAKEOFF_ALT", 15.0)
    by_mode.on_arm(ARM, 0.0, hover, True)
    assert _mode(by_mode, FlightMode.TAKEOFF, 0.0, hover) is Result.ACCEPTED
    for ap in (by_nav_takeoff, by_mode):
        assert ap.mode is FlightMode.TAKEOFF
        ap.tick(1.0, at_target)
        assert ap.mode is FlightMode.LOITER

    ardu = _ap(params, ARDUPILOT, home=home)
    ardu.on_arm(ARM, 0.0, hover, True)
    _mode(ardu, FlightMode.GUIDED, 0.0, hover)
    ardu.on_takeoff(TakeoffRequest(15.0, GCS, 22), 0.0, hover)
    below = _at(hover, z_m=4.5)  # 0.5 m to go
    assert ardu.command(below)[1] == climb_rate_thrust(params, below, 0.5 * TAKEOFF_KP_PER_S)


def test_ardupilot_takeoff_without_a_height_climbs_to_the_default(
    params: Params, hover: Truth
) -> None:
    """NAV_TAKEOFF with no height (NaN): 2.5 m above home, as PX4's MIS_TAKEOFF_ALT default."""
    ap = _ap(params, ARDUPILOT)
    ap.on_arm(ARM, 0.0, hover, True)
    _mode(ap, FlightMode.GUIDED, 0.0, hover)
    assert ap.on_takeoff(TakeoffRequest(None, GCS, 22), 0.0, hover) is Result.ACCEPTED
    below = _at(hover, z_m=2.0)
    assert ap.command(below)[1] == climb_rate_thrust(params, below, 0.5 * TAKEOFF_KP_PER_S)


def test_ardupilot_takes_off_only_armed_in_guided_and_stays_in_guided(
    params: Params, hover: Truth
) -> None:
    """ArduCopter NAV_TAKEOFF: refused unless armed and in GUIDED; it has no take-off mode:
    it climbs in GUIDED and holds the height there."""
    refusal = [(Severity.WARNING, "Takeoff needs GUIDED and armed", None)]
    request = TakeoffRequest(4.0, GCS, 22)
    disarmed = _ap(params, ARDUPILOT)
    _mode(disarmed, FlightMode.GUIDED, 0.0, hover)
    disarmed.take_notices()
    assert disarmed.on_takeoff(request, 0.0, hover) is Result.FAILED
    assert _said(disarmed) == refusal
    not_guided = _ap(params, ARDUPILOT)
    not_guided.on_arm(ARM, 0.0, hover, True)
    not_guided.take_notices()
    assert not_guided.on_takeoff(request, 0.0, hover) is Result.FAILED
    assert not_guided.mode is FlightMode.ALTITUDE_HOLD and _said(not_guided) == refusal

    ap = _ap(params, ARDUPILOT)
    ap.on_arm(ARM, 0.0, hover, True)
    _mode(ap, FlightMode.GUIDED, 0.0, hover)
    assert ap.on_takeoff(request, 0.0, hover) is Result.ACCEPTED and ap.mode is FlightMode.GUIDED
    ap.tick(1.0, _at(hover, z_m=3.9, vz_m_s=0.1))
    assert ap.mode is FlightMode.GUIDED
    there = _at(hover, x_m=0.1, z_m=3.95)
    assert ap.command(there) == hold_command(params, there, HoldPoint(0.0, 4.0))


def test_takeoff_from_above_the_altitude_holds_where_the_vehicle_is(
    params: Params, hover: Truth
) -> None:
    """PX4: "Already higher than takeoff altitude": it holds its height (no descent). At
    exactly the altitude it is not higher."""
    ap = _ap(params)
    high = _at(hover, z_m=4.0)
    ap.on_arm(ARM, 0.0, high, True)
    ap.take_notices()
    assert ap.on_takeoff(TakeoffRequest(None, GCS, 22), 0.0, high) is Result.ACCEPTED
    assert _said(ap) == [(Severity.INFO, "Already higher than takeoff altitude", None)]
    assert ap.command(high)[1] == climb_rate_thrust(params, high, 0.0)

    level = _ap(params)
    level.store.set("MIS_TAKEOFF_ALT", 4.0)
    level.on_arm(ARM, 0.0, high, True)
    level.take_notices()
    level.on_takeoff(TakeoffRequest(None, GCS, 22), 0.0, high)
    assert _said(level) == []


def test_a_mode_change_ends_a_takeoff(params: Params, hover: Truth) -> None:
    """Leaving the take-off for another mode abandons it: PX4 in OFFBOARD flies the setpoints;
    ArduCopter back in GUIDED holds where it is (it does not resume the old climb)."""
    px4 = _ap(params)
    px4.on_arm(ARM, 0.0, hover, True)
    px4.on_takeoff(TakeoffRequest(None, GCS, 22), 0.0, hover)
    climbing = _at(hover, z_m=1.0, vz_m_s=0.8)
    last = _stream(px4, 0.0, 6, theta=0.05, thrust=0.55)
    assert _mode(px4, FlightMode.OFFBOARD, last, climbing) is Result.ACCEPTED
    assert px4.command(climbing) == pytest.approx(
        (0.05, 0.55 / 0.5 * params.physics.hover_thrust_n)
    )

    ardu = _ap(params, ARDUPILOT)
    ardu.on_arm(ARM, 0.0, hover, True)
    _mode(ardu, FlightMode.GUIDED, 0.0, hover)
    ardu.on_takeoff(TakeoffRequest(5.0, GCS, 22), 0.0, hover)
    for mode in (FlightMode.OFFBOARD, FlightMode.LAND):
        assert _mode(ardu, mode, 1.0, climbing) is Result.ACCEPTED
        assert _mode(ardu, FlightMode.GUIDED, 1.0, climbing) is Result.ACCEPTED
        assert ardu.command(climbing) == hold_command(params, climbing, HoldPoint(0.0, 1.0))


# -- landing detector and auto-disarm (PX4) ---------------------------------------------------
def test_auto_disarm_after_com_disarm_prflt_and_none_when_it_is_zero(
    params: Params, landed: Truth
) -> None:
    """COM_DISARM_PRFLT after arming without a take-off (once that long has passed);
    <= 0 disables it."""
    ap = _ap(params, ground_start=True)
    ap.store.set("COM_DISARM_PRFLT", 0.5)
    ap.on_arm(ARM, 1.0, landed, False)
    ap.tick(1.25, landed)
    assert ap.armed
    ap.tick(1.5, landed)
    assert not ap.armed
    assert _said(ap)[-1] == (Severity.INFO,) + ("Disarmed by auto preflight disarming",) * 2

    never = _ap(params, ground_start=True)
    never.store.set("COM_DISARM_PRFLT", 0.0)
    never.on_arm(ARM, 0.0, landed, False)
    never.tick(100.0, landed)
    assert never.armed


def test_landing_is_detected_and_disarms_after_com_disarm_land(
    params: Params, landed: Truth, hover: Truth
) -> None:
    """The land detector says "Takeoff detected" / "Landing detected" (+ events) when the
    contact changes; COM_DISARM_LAND after landing, it disarms."""
    ap = _ap(params, ground_start=True)
    ap.store.set("COM_DISARM_LAND", 0.5)
    ap.on_arm(ARM, 0.0, landed, False)
    ap.take_notices()
    airborne = _at(hover, z_m=0.3)
    assert airborne.contact is Contact.TAUT
    ap.tick(1.0, airborne)
    ap.tick(2.0, landed)
    both = [(Severity.INFO, w, w) for w in ("Takeoff detected", "Landing detected")]
    assert _said(ap) == both
    ap.tick(2.25, landed)
    assert ap.armed
    ap.tick(2.5, landed)
    assert not ap.armed and _said(ap)[-1] == (
        Severity.INFO,
        "Disarmed by landing",
        "Disarmed by landing",
    )


# -- ArduCopter GUIDED_NOGPS ------------------------------------------------------------------
def test_ardupilot_enters_guided_nogps_level_at_zero_climb_and_times_out_once(
    params: Params, hover: Truth
) -> None:
    """Entering GUIDED_NOGPS: level, zero climb rate until the first target; no target for
    GUID_TIMEOUT from entry: level, zero climb, announced once; the next target is announced
    as received again."""
    climbing = _at(hover, vz_m_s=0.4)
    ap = _engaged_ardupilot(params, climbing, now=10.0)
    assert ap.command(climbing) == (0.0, climb_rate_thrust(params, climbing, 0.0))
    timeout = ap.store.get("GUID_TIMEOUT")
    ap.tick(11.0, climbing)
    assert _said(ap) == []
    ap.tick(10.0 + timeout + 0.01, climbing)
    ap.tick(10.0 + timeout + 0.5, climbing)
    assert _said(ap) == [(Severity.WARNING, "Guided attitude target timeout: levelling", None)]
    assert ap.on_setpoint(_sp(theta=0.1), 14.0)
    assert _said(ap) == [(Severity.INFO, "Guided attitude target received again", None)]


@pytest.mark.parametrize("mode", [FlightMode.GUIDED, FlightMode.OFFBOARD])
def test_ardupilot_announces_a_target_received_again_only_after_a_timeout(
    params: Params, hover: Truth, mode: FlightMode
) -> None:
    ap = _ap(params, ARDUPILOT)
    assert _mode(ap, mode, 0.0, hover) is Result.ACCEPTED
    ap.take_notices()
    assert ap.on_setpoint(_sp(), 0.5)
    assert _said(ap) == []


def test_ardupilot_ignore_thrust_drops_the_target(params: Params, hover: Truth) -> None:
    """The ignore-thrust flag drops the target: level, zero climb rate (not taken)."""
    climbing = _at(hover, vz_m_s=0.4)
    ap = _engaged_ardupilot(params, climbing)
    assert ap.on_setpoint(_sp(theta=0.2, thrust=0.8), 0.1)
    assert not ap.on_setpoint(_sp(theta=0.2, thrust=None), 0.2)
    assert ap.command(climbing) == (0.0, climb_rate_thrust(params, climbing, 0.0))


def test_ardupilot_timeout_levels_at_zero_climb_also_when_thrust_is_thrust(
    params: Params, hover: Truth
) -> None:
    """GUID_OPTIONS bit 3: thrust is thrust; after GUID_TIMEOUT still level and zero climb."""
    climbing = _at(hover, vz_m_s=0.4)
    ap = _engaged_ardupilot(params, climbing)
    ap.store.set("GUID_OPTIONS", 8)
    assert ap.on_setpoint(_sp(theta=0.1, thrust=0.5), 0.1)
    ap.tick(0.1 + ap.store.get("GUID_TIMEOUT") + 0.01, climbing)
    assert ap.command(climbing) == (0.0, climb_rate_thrust(params, climbing, 0.0))


def test_ardupilot_lockstep_watchdog_levels_and_says_why_in_one_statustext(
    params: Params, hover: Truth
) -> None:
    """The lockstep watchdog acts as GUID_TIMEOUT: level, zero climb, still GUIDED_NOGPS,
    with the reason (cut to one STATUSTEXT); the next target is received again."""
    climbing = _at(hover, vz_m_s=0.4)
    ap = _engaged_ardupilot(params, climbing)
    assert ap.on_setpoint(_sp(theta=0.2, thrust=0.9), 0.1)
    ap.failsafe_now(0.2, climbing, "lockstep: no answer")
    assert _said(ap) == [
        (Severity.WARNING, "Guided timeout (lockstep: no answer): levelling", None)
    ]
    assert ap.mode is FlightMode.OFFBOARD and ap.engaged
    assert ap.command(climbing) == (0.0, climb_rate_thrust(params, climbing, 0.0))
    ap.failsafe_now(0.3, climbing, "a reason far too long to fit one STATUSTEXT at all")
    assert len(_said(ap)[0][1]) <= STATUSTEXT_MAX_CHARS
    assert ap.on_setpoint(_sp(), 0.4)
    assert _said(ap) == [(Severity.INFO, "Guided attitude target received again", None)]


def test_ardupilot_thrust_below_half_is_a_descent_rate(params: Params, hover: Truth) -> None:
    """Thrust as a climb rate (GUID_OPTIONS bit 3 clear): 0 = -WPNAV_SPEED_DN, 0.5 = hold;
    the vertical speed loop follows it."""
    ap = _engaged_ardupilot(params, hover)
    ap.store.set("WPNAV_SPEED_DN", 200.0)
    assert ap.on_setpoint(_sp(thrust=0.25), 0.1)  # half way down: -1 m/s
    assert ap.command(hover) == (0.0, climb_rate_thrust(params, hover, -1.0))


def test_ardupilot_climb_rate_is_linear_on_each_side_of_hold() -> None:
    """0.5 = hold, 0 = -WPNAV_SPEED_DN, linearly in between (cm/s -> m/s)."""
    assert climb_rate_from_thrust(0.25, 250, 150) == pytest.approx(-0.75)
    assert climb_rate_from_thrust(0.75, 250, 150) == pytest.approx(1.25)
