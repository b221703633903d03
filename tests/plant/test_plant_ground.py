"""The ground and the slack line (plant_sim.contact), and PX4's ways on the ground: take-off,
land detector, auto-disarm, landing, the failsafe's words. In process, without sockets.

Tolerances come from the physics: the jerk conserves momentum along the line exactly (up to
float rounding), a free climb follows constant acceleration up to the RK4 error at 1 kHz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge import px4_events
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import (
    ArmRequest,
    AttitudeSetpoint,
    LandRequest,
    ModeRequest,
    Peer,
    Result,
    TakeoffRequest,
)
from mavlink_bridge.vehicle_state import Home, LandedState
from plant_sim.autopilot import Autopilot
from plant_sim.contact import Contact, taut_jerk
from plant_sim.params import ParamStore
from plant_sim.physics import PlantPhysics
from slung_load_model import Params, load_scenario, state
from slung_load_model.frames import theta_to_quaternion

GCS = Peer(245, 190)
STEP_S = 0.02


def _weight_n(params: Params) -> float:
    return params.physics.vehicle_mass_kg * params.physics.gravity_m_s2


def test_a_landed_vehicle_stays_put_until_its_thrust_exceeds_its_own_weight(
    params: Params,
) -> None:
    plant = PlantPhysics(params, load_scenario("hover"), ground_start=True)
    assert plant.truth().contact is Contact.LANDED and plant.truth().z_m == 0.0
    plant.advance(1.0, 0.0, 0.99 * _weight_n(params))  # the load rests: only M g to lift
    assert plant.truth().landed and plant.truth().z_m == 0.0 and plant.truth().tension_n == 0.0
    plant.advance(0.2, 0.0, 1.2 * _weight_n(params))
    t = plant.truth()
    assert t.contact is Contact.SLACK and t.z_m > 0.0


def test_the_line_snaps_taut_a_line_length_up_with_momentum_shared(params: Params) -> None:
    """Straight up: M v = (M + m) v' (the load, at rest, is jerked to the vehicle's speed)."""
    p = params.physics
    plant = PlantPhysics(params, load_scenario("hover"), ground_start=True)
    thrust = 1.3 * _weight_n(params)
    v_before = 0.0
    while plant.truth().contact is not Contact.TAUT:
        v_before = plant.truth().vz_m_s
        plant.advance(0.001, 0.0, thrust)
        assert plant.t_s < 5.0
    t = plant.truth()
    assert plant.jerks == 1
    assert t.z_m == pytest.approx(p.cable_length_m, abs=0.02)  # within the 10 ms check
    assert t.phi_rad == pytest.approx(0.0, abs=1e-12)
    # the last free-flight speed plus at most one step of 0.3 g, shared with the load
    a_free = thrust / p.vehicle_mass_kg - p.gravity_m_s2
    v_limits = (v_before, v_before + a_free * 0.001 + 1e-9)
    ratio = p.vehicle_mass_kg / p.total_mass_kg
    assert v_limits[0] * ratio - 1e-9 <= t.vz_m_s <= v_limits[1] * ratio + 1e-9


@pytest.mark.parametrize("angle_deg", [0.0, 20.0, -35.0, 60.0])
def test_the_jerk_conserves_momentum_along_the_line_and_removes_the_stretching_speed(
    params: Params, angle_deg: float
) -> None:
    p = params.physics
    phi = math.radians(angle_deg)
    load = (0.3, 0.0)
    vehicle = (load[0] - p.cable_length_m * math.sin(phi), p.cable_length_m * math.cos(phi))
    x = state(x_m=vehicle[0], z_m=vehicle[1], vx_m_s=0.7, vz_m_s=1.9)
    after = taut_jerk(x, load, p)
    e = np.array([math.sin(phi), -math.cos(phi)])  # vehicle -> load
    t = np.array([math.cos(phi), math.sin(phi)])
    v0, v1 = x[2:4], after[2:4]
    load_v = v1 + p.cable_length_m * after[5] * t  # the load's velocity after
    assert after[4] == pytest.approx(phi, abs=1e-12)
    assert float((load_v - v1) @ e) == pytest.approx(0.0, abs=1e-12)  # no stretching speed
    momentum_before = p.vehicle_mass_kg * v0  # the load was at rest
    momentum_after = p.vehicle_mass_kg * v1 + p.load_mass_kg * load_v
    # along the line the impulse is internal; across it the line carries none: the load
    # starts with no speed of its own across the line (rigid-line kinematics: omega from v)
    assert float(momentum_after @ e) == pytest.approx(float(momentum_before @ e), abs=1e-12)
    assert float(v1 @ t) == pytest.approx(float(v0 @ t), abs=1e-12)


def test_the_load_touches_down_first_then_the_vehicle_lands(params: Params) -> None:
    p = params.physics
    plant = PlantPhysics(params, load_scenario("hover"), ground_start=True)
    plant.advance(3.0, 0.0, 1.3 * _weight_n(params))
    assert plant.truth().contact is Contact.TAUT
    hover = p.total_mass_kg * p.gravity_m_s2
    plant.advance(1.0, 0.0, 0.8 * hover)  # sink
    contacts = []
    for _ in range(2000):
        plant.advance(0.01, 0.0, 0.95 * plant.truth().thrust_cmd_n)
        contacts.append(plant.truth().contact)
        if plant.truth().landed:
            break
    assert Contact.SLACK in contacts and contacts[-1] is Contact.LANDED
    first_slack = contacts.index(Contact.SLACK)
    assert Contact.TAUT not in contacts[first_slack:]
    t = plant.truth()
    assert t.z_m == 0.0 and t.vz_m_s == 0.0 and plant.load_rest_xz_m[1] == 0.0


# -- PX4 on the ground ------------------------------------------------------------------------
class _Flight:
    """An autopilot and the physics stepped together every 20 ms, as the plant process does."""

    def __init__(self, params: Params, flavour: Flavour = Flavour.PX4) -> None:
        self.store = ParamStore(flavour)
        self.ap = Autopilot(
            flavour, params, self.store, ground_start=True, home=Home(altitude_amsl_m=488.0)
        )
        self.physics = PlantPhysics(params, load_scenario("hover"), ground_start=True)
        self.t_s = 0.0
        self.texts: list[str] = []
        self.events: list[str] = []

    def run(self, duration_s: float, each: object = None) -> None:
        for _ in range(round(duration_s / STEP_S)):
            if callable(each):
                each()
            truth = self.physics.truth()
            self.ap.tick(self.t_s, truth)
            theta, thrust = self.ap.command(self.physics.truth())
            self.physics.advance(STEP_S, theta, thrust)
            self.t_s += STEP_S
            for n in self.ap.take_notices():
                self.texts.append(n.text)
                if n.event is not None:
                    self.events.append(n.event.text())

    def arm(self) -> Result:
        req = ArmRequest(arm=True, force=False, peer=GCS, command=400)
        return self.ap.on_arm(req, self.t_s, self.physics.truth(), not self.physics.truth().landed)

    def disarm(self) -> Result:
        req = ArmRequest(arm=False, force=False, peer=GCS, command=400)
        return self.ap.on_arm(req, self.t_s, self.physics.truth(), not self.physics.truth().landed)


def test_px4_boots_landed_in_auto_loiter_and_takes_off_to_an_altitude_above_sea_level(
    params: Params,
) -> None:
    f = _Flight(params)
    assert f.ap.mode is FlightMode.LOITER and not f.ap.armed
    assert f.ap.status.landed_state is LandedState.ON_GROUND
    assert f.arm() is Result.ACCEPTED  # arming on the ground is accepted
    f.run(1.0)
    assert f.physics.truth().landed  # armed in Hold on the ground: it stays there
    # param7 is AMSL: home 488 m + 4 m
    takeoff = TakeoffRequest(altitude_m=492.0, peer=GCS, command=22)
    assert f.ap.on_takeoff(takeoff, f.t_s, f.physics.truth()) is Result.ACCEPTED
    assert f.ap.mode is FlightMode.TAKEOFF
    f.run(0.5)
    assert f.ap.status.landed_state is LandedState.TAKEOFF
    f.run(9.5)
    truth = f.physics.truth()
    assert f.ap.mode is FlightMode.LOITER and truth.contact is Contact.TAUT
    assert truth.z_m == pytest.approx(4.0, abs=0.25)
    assert "Takeoff detected" in f.texts and "Takeoff detected" in f.events
    assert f.ap.status.landed_state is LandedState.IN_AIR
    # in the air a disarm is refused, with PX4's words and event
    assert f.disarm() is Result.DENIED
    f.run(0.02)
    assert "Disarming denied: not landed" in f.texts
    assert "Disarming denied: not landed" in f.events


def test_px4_lands_and_disarms_after_com_disarm_land(params: Params) -> None:
    f = _Flight(params)
    f.arm()
    f.ap.on_takeoff(TakeoffRequest(None, GCS, 22), f.t_s, f.physics.truth())  # MIS_TAKEOFF_ALT
    f.run(8.0)
    assert f.physics.truth().z_m == pytest.approx(2.5, abs=0.25)
    assert f.ap.on_land(LandRequest(GCS, 21), f.t_s, f.physics.truth()) is Result.ACCEPTED
    assert f.ap.status.landed_state is LandedState.LANDING
    landed_at = None
    for _ in range(600):
        f.run(STEP_S)
        if landed_at is None and f.physics.truth().landed:
            landed_at = f.t_s
        if not f.ap.armed:
            break
    assert landed_at is not None and "Landing detected" in f.texts
    assert not f.ap.armed and "Disarmed by landing" in f.events
    assert f.t_s - landed_at == pytest.approx(f.store.get("COM_DISARM_LAND"), abs=2 * STEP_S)


def test_px4_disarms_after_com_disarm_prflt_without_a_takeoff(params: Params) -> None:
    f = _Flight(params)
    f.arm()
    f.run(f.store.get("COM_DISARM_PRFLT") - 0.1)
    assert f.ap.armed
    f.run(0.2)
    assert not f.ap.armed and "Disarmed by auto preflight disarming" in f.events


def test_px4_offboard_loss_says_failsafe_activated_and_the_event_names_the_fallback(
    params: Params,
) -> None:
    f = _Flight(params)
    q = tuple(theta_to_quaternion(0.0))
    hover_norm = f.store.get("MPC_THR_HOVER")

    def setpoint() -> None:
        sp = AttitudeSetpoint(int(f.t_s * 1000), q, 0.6 * hover_norm / 0.5, 1, 1, GCS)
        f.ap.on_setpoint(sp, f.t_s)

    f.run(1.2, setpoint)
    f.arm()
    mode = ModeRequest(FlightMode.OFFBOARD, "main 6", GCS, 176)
    assert f.ap.on_mode(mode, f.t_s, f.physics.truth()) is Result.ACCEPTED
    f.run(2.0, setpoint)  # take-off by thrust in OFFBOARD
    assert f.ap.mode is FlightMode.OFFBOARD and not f.physics.truth().landed
    assert "Takeoff detected" in f.texts
    f.run(1.2)  # setpoints stop for longer than COM_OF_LOSS_T
    assert f.ap.mode is FlightMode.POSITION and f.ap.failsafe
    assert "Failsafe activated" in f.texts
    assert "Failsafe activated: switching to Position mode" in f.events
    # PX4 keeps the user's intention: when the setpoints come back, so does OFFBOARD
    f.run(0.1, setpoint)
    assert f.ap.mode is FlightMode.OFFBOARD and not f.ap.failsafe


def test_the_failsafe_event_goes_on_the_wire_as_px4_sends_it(params: Params) -> None:
    ev = px4_events.make_event("commander_failsafe_enter_generic", FlightMode.OFFBOARD, 2, level=2)
    assert ev.id == 0x01DEDBD0 and ev.arguments == bytes([0, 0, 6, 0, 2])
    assert ev.log_levels == 0x22
    assert ev.text() == "Failsafe activated: switching to Position mode"


def test_the_accelerometer_reads_the_vehicle_alone_while_the_line_is_slack(
    params: Params,
) -> None:
    """Lifted off, the load still resting: the IMU shows the vehicle's own acceleration (its
    velocity's change over one 1 ms physics step once the pitch has settled: the acceleration
    changes by well under 1e-3 m/s^2 in a step), not the taut model's pull of a load on the
    line (m g / M = 2.5 m/s^2 more downward); landed it shows none."""
    from plant_sim.sensors import SensorModel

    sensors = SensorModel(params, "none", load_sensor=False)
    plant = PlantPhysics(params, load_scenario("hover"), ground_start=True)
    landed = sensors.true_accel_planar(plant.truth())
    assert np.array_equal(landed, np.zeros(3))
    theta, thrust = 0.05, 1.2 * _weight_n(params)
    plant.advance(0.8, theta, thrust)
    before = plant.truth()
    assert before.contact is Contact.SLACK
    read = sensors.true_accel_planar(before)
    plant.advance_steps(1, theta, thrust)
    after = plant.truth()
    measured = (after.state[2:4] - before.state[2:4]) / plant.dt_s
    assert read[[0, 2]] == pytest.approx(measured, abs=1e-3)
    m_v, g = params.physics.vehicle_mass_kg, params.physics.gravity_m_s2
    assert read[2] == pytest.approx(before.thrust_n * math.cos(theta) / m_v - g, abs=1e-3)
