"""The 3-D plant: rigid body, rotors, mixer, roll/pitch/yaw inner loops over the exact 3-D model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_sim.errors import PhysicsError
from plant_sim.physics import PlantPhysics
from plant_sim.physics3d import I_QUAT, I_RATES, PlantPhysics3d
from slung_load_model import ConfigError, Params, load_params, load_scenario
from slung_load_model.frames import model3_to_ned, quaternion_to_attitude3
from slung_load_model.layout3d import HANGING, cable_from_swing, planar_to_exact, state3

DT_S = 1e-3


def _hover_state() -> np.ndarray:
    return state3()


def test_planar_restriction_reproduces_the_planar_plant(params: Params) -> None:
    """roll = yaw = 0, an x-z-plane state: the planar plant, step by step. The planar plant has
    no rotor reaction torque, so k = 0 here; what is left is the difference between RK4 on the
    pitch angle and RK4 on the quaternion (O(h^4), far below 1e-8)."""
    p = params.replace(airframe={"rotor_torque_coeff_n_m_s2": 0.0})
    scenario = load_scenario("damping")  # released 75 deg from hanging
    planar = PlantPhysics(p, scenario)
    plant = PlantPhysics3d(p, planar_to_exact(scenario.initial_state))
    hover = p.physics.hover_thrust_n
    worst_state, worst_theta = 0.0, 0.0
    for i in range(150):  # 3 s at 50 Hz, pitch and thrust commands varying
        theta_cmd = 0.1 * math.sin(2 * math.pi * i / 50)
        thrust = hover * (1 + 0.05 * math.cos(i / 7))
        planar.advance(0.02, theta_cmd, thrust)
        plant.advance(0.02, 0.0, theta_cmd, 0.0, thrust)
        a, b = planar.truth(), plant.truth()
        worst_state = max(worst_state, float(np.max(np.abs(planar_to_exact(a.state) - b.state))))
        worst_theta = max(worst_theta, abs(a.theta_rad - b.theta_rad))
        assert b.rotor_speeds_rad_s == pytest.approx(a.rotor_speeds_rad_s, abs=1e-6)
        assert b.thrust_n == pytest.approx(a.thrust_n, abs=1e-8)
        assert b.tension_n == pytest.approx(a.tension_n, abs=1e-6)
    print(f"planar restriction: max state error {worst_state:.2e}, theta {worst_theta:.2e}")
    assert worst_state < 1e-8 and worst_theta < 1e-8
    assert b.roll_rad == 0.0 and b.yaw_rad == 0.0 and b.state[1] == 0.0


def test_rotor_torque_yaws_the_planar_flight_only_slightly(params: Params) -> None:
    """With the X-4's k the pitch differential makes a yaw torque -2 k u_theta^2 (front and rear
    spin the same way); the yaw loop holds the heading, so the flight stays close to planar."""
    scenario = load_scenario("damping")
    planar = PlantPhysics(params, scenario)
    plant = PlantPhysics3d(params, planar_to_exact(scenario.initial_state))
    hover = params.physics.hover_thrust_n
    worst_yaw, worst_xz = 0.0, 0.0
    for i in range(150):
        theta_cmd = 0.1 * math.sin(2 * math.pi * i / 50)
        planar.advance(0.02, theta_cmd, hover)
        plant.advance(0.02, 0.0, theta_cmd, 0.0, hover)
        worst_yaw = max(worst_yaw, abs(plant.truth().yaw_rad))
        diff = planar_to_exact(planar.truth().state) - plant.truth().state
        worst_xz = max(worst_xz, float(np.max(np.abs(diff))))
    print(f"with k: max yaw {math.degrees(worst_yaw):.4f} deg, max state difference {worst_xz:.2e}")
    assert 0.0 < worst_yaw < math.radians(0.1)
    assert worst_xz < 1e-3


def test_hover_is_an_equilibrium_at_any_heading(params: Params) -> None:
    hover = params.physics.hover_thrust_n
    for yaw in (0.0, math.radians(40.0)):
        plant = PlantPhysics3d(params, _hover_state(), initial_yaw_rad=yaw)
        plant.advance(5.0, 0.0, 0.0, yaw, hover)
        truth = plant.truth()
        assert truth.t_s == pytest.approx(5.0)
        np.testing.assert_allclose(truth.state, state3(), atol=1e-9)
        assert truth.yaw_rad == pytest.approx(yaw, abs=1e-12)
        assert abs(truth.roll_rad) < 1e-12 and abs(truth.theta_rad) < 1e-12
        assert truth.thrust_n == pytest.approx(hover)
        assert truth.tension_n == pytest.approx(params.physics.load_mass_kg * 9.81)
        w_hover = math.sqrt(hover / (4 * params.airframe.rotor_thrust_coeff_n_s2))
        assert truth.rotor_speeds_rad_s == pytest.approx((w_hover,) * 4)
        assert truth.torque_flu_n_m == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_roll_step_settles_like_the_pitch_step(params: Params) -> None:
    """The X-4 is symmetric (Jxx = Jyy, same arm, same gains): the roll response equals the
    pitch response of the planar plant (eq. (8), derivative on the measurement: 1.5 %
    overshoot), and a right-side-down roll moves the vehicle East (-y). Without rotor torque
    (k = 0) only RK4's O(h^4) remains; with the X-4's k the roll differential makes a yaw torque
    2 k u_roll^2 that the yaw loop answers, a small cross-coupling (measured, below 1e-4)."""
    step = math.radians(0.5)
    hover = params.physics.hover_thrust_n
    planar = PlantPhysics(params, load_scenario("hover"), truth_rate_hz=1000.0)
    planar.advance(3.0, step, hover)
    pitch = np.array([s.theta_rad for s in planar.drain_samples()])
    p0 = params.replace(airframe={"rotor_torque_coeff_n_m_s2": 0.0})
    for p, tolerance in ((p0, 1e-9), (params, 1e-4)):
        plant = PlantPhysics3d(p, _hover_state(), truth_rate_hz=1000.0)
        plant.advance(3.0, step, 0.0, 0.0, hover)
        samples = plant.drain_samples()
        roll = np.array([s.roll_rad for s in samples])
        assert len(roll) == len(pitch) == 3000
        worst = float(np.max(np.abs(roll - pitch))) / step
        print(f"roll vs planar pitch (k = {p.airframe.rotor_torque_coeff_n_m_s2}): {worst:.2e}")
        assert worst < tolerance
        overshoot = (roll.max() / step - 1.0) * 100.0
        assert 1.3 < overshoot < 1.7  # docs/model.md §2.4
        assert max(abs(s.theta_rad) for s in samples) < 1e-9  # pitch untouched
        last = samples[-1]
        assert last.state[1] < -0.1 and last.state[4] < 0.0  # toward -y = East
        assert model3_to_ned(*last.p_m).east_m > 0.1
        assert abs(last.state[0]) < 1e-3 * abs(last.state[1])  # (almost) nothing North


def test_yaw_loop_reaches_and_holds_the_commanded_yaw(params: Params) -> None:
    """A 30 deg yaw step while holding roll 2 deg and pitch 3 deg: the yaw loop (critically
    damped design, rate-limited) reaches the heading without overshoot and holds it; roll and
    pitch stay at their commands within a small fraction of a degree."""
    hover = params.physics.hover_thrust_n
    roll_cmd, theta_cmd, yaw_cmd = math.radians(2.0), math.radians(3.0), math.radians(30.0)
    plant = PlantPhysics3d(params, _hover_state(), truth_rate_hz=100.0)
    plant.advance(2.0, roll_cmd, theta_cmd, 0.0, hover)  # settle the tilt first
    plant.drain_samples()
    plant.advance(8.0, roll_cmd, theta_cmd, yaw_cmd, hover)
    samples = plant.drain_samples()
    yaw = np.array([s.yaw_rad for s in samples])
    roll_dev = max(abs(s.roll_rad - roll_cmd) for s in samples)
    theta_dev = max(abs(s.theta_rad - theta_cmd) for s in samples)
    t90 = samples[int(np.argmax(yaw >= 0.9 * yaw_cmd))].t_s - 2.0
    print(
        f"yaw step 30 deg: t90 {t90:.2f} s, overshoot {math.degrees(yaw.max() - yaw_cmd):.4f} deg,"
        f" final error {math.degrees(yaw[-1] - yaw_cmd):.5f} deg, roll dev"
        f" {math.degrees(roll_dev):.4f} deg, pitch dev {math.degrees(theta_dev):.4f} deg"
    )
    assert yaw.max() < yaw_cmd * 1.01
    assert abs(yaw[-1] - yaw_cmd) < math.radians(0.05)
    assert np.all(np.abs(yaw[-100:] - yaw_cmd) < math.radians(0.05))  # held for the last 1 s
    assert roll_dev < math.radians(0.1) and theta_dev < math.radians(0.1)
    rates = np.array([s.body_rates_frd_rad_s[2] for s in samples])
    # model yaw + = toward West = NED yaw -, so the FRD yaw rate is negative while turning
    assert rates.min() < 0.0 and abs(rates).max() <= plant.yaw_loop.rate_limit_rad_s * 1.05


def test_yaw_error_is_wrapped_the_short_way(params: Params) -> None:
    hover = params.physics.hover_thrust_n
    plant = PlantPhysics3d(params, _hover_state(), initial_yaw_rad=math.radians(170.0))
    plant.advance(0.5, 0.0, 0.0, math.radians(-170.0), hover)
    # the short way is +20 deg through 180 deg: the yaw grows (or has wrapped to -180 ...)
    yaw = plant.truth().yaw_rad
    assert yaw > math.radians(170.0) or yaw < math.radians(-170.0) + 1e-9
    plant.advance(8.0, 0.0, 0.0, math.radians(-170.0), hover)
    assert plant.truth().yaw_rad == pytest.approx(math.radians(-170.0), abs=math.radians(0.05))


def test_mixer_rotor_torques_sum_to_the_body_torques(params: Params) -> None:
    """tau = (d b (wl^2 - wr^2), d b (wrear^2 - wf^2), k (wl^2 + wr^2 - wf^2 - wrear^2)), and
    Euler's equation turns it into the yaw acceleration (checked over one 1 ms step, the
    torque averaged over its ends: O(h^2) error)."""
    af = params.airframe
    b, k, d = af.rotor_thrust_coeff_n_s2, af.rotor_torque_coeff_n_m_s2, af.arm_length_m
    plant = PlantPhysics3d(params, _hover_state())
    hover = params.physics.hover_thrust_n
    plant.advance(0.3, math.radians(1.0), math.radians(-1.0), math.radians(20.0), hover)
    checked = 0
    for _ in range(5):
        before = plant.truth()
        r0 = float(plant.plant_state[I_RATES + 2])
        plant.advance(DT_S, *before.command)
        after = plant.truth()
        r1 = float(plant.plant_state[I_RATES + 2])
        for t in (before, after):
            wf, wr, wl, wri = (w * w for w in t.rotor_speeds_rad_s)
            tx, ty, tz = t.torque_flu_n_m
            assert tx == pytest.approx(d * b * (wl - wri), rel=1e-12, abs=1e-15)
            assert ty == pytest.approx(d * b * (wr - wf), rel=1e-12, abs=1e-15)
            assert tz == pytest.approx(k * (wl + wri - wf - wr), rel=1e-12, abs=1e-15)
        tz_mean = 0.5 * (before.torque_flu_n_m[2] + after.torque_flu_n_m[2])
        assert abs(tz_mean) > 1e-3  # the yaw loop is pushing
        rates = np.array(before.body_rates_frd_rad_s) * np.array([1, -1, -1])  # FRD -> FLU
        jx, jy, jz = af.inertia_xx_kg_m2, af.inertia_yy_kg_m2, af.inertia_zz_kg_m2
        gyro = (jy - jx) * rates[0] * rates[1]  # (J w x w)_z, 0 for Jxx = Jyy
        assert (r1 - r0) / DT_S == pytest.approx((tz_mean + gyro) / jz, rel=1e-3)
        checked += 1
    assert checked == 5


def test_quaternion_stays_unit_and_the_frames_agree(params: Params) -> None:
    """A tilted, yawed, swinging flight: the integrated quaternion stays unit, the NED -> FRD
    quaternion reads back through frames as (roll, theta, -yaw), and a nose-down pitch at
    heading West (yaw 90 deg) accelerates toward West (+y)."""
    hover = params.physics.hover_thrust_n
    x0 = state3(q=cable_from_swing(math.radians(40.0), math.radians(45.0)), qdot_1_s=(0, 1.0, 0))
    plant = PlantPhysics3d(params, x0, initial_yaw_rad=math.radians(90.0), truth_rate_hz=50.0)
    plant.advance(4.0, math.radians(3.0), math.radians(5.0), math.radians(90.0), hover)
    samples = plant.drain_samples()
    for s in samples:
        roll, theta, yaw_ned = quaternion_to_attitude3(s.attitude_q_wxyz)
        assert roll == pytest.approx(s.roll_rad, abs=1e-12)
        assert theta == pytest.approx(s.theta_rad, abs=1e-12)
        assert yaw_ned == pytest.approx(-s.yaw_rad, abs=1e-12)
        assert np.linalg.norm(s.attitude_q_wxyz) == pytest.approx(1.0, abs=1e-12)
        assert np.linalg.norm(s.q_cable) == pytest.approx(1.0, abs=1e-6)
    quat = plant.plant_state[I_QUAT : I_QUAT + 4]
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-14)
    level = PlantPhysics3d(params, state3(), initial_yaw_rad=math.radians(90.0))
    level.advance(2.0, 0.0, math.radians(5.0), math.radians(90.0), hover)
    v = level.truth().v_m_s
    assert v[1] > 0.1 and abs(v[0]) < 1e-3 * v[1]  # West, not North


def test_free_swing_conserves_momentum_and_energy(params: Params) -> None:
    """No damping, level body, hover thrust (a constant upward force (M + m) g): the total
    momentum is constant and the energy KE + PE - T z is conserved, to RK4 accuracy, through
    an elliptic (non-planar) swing released at 60 deg, azimuth 45 deg."""
    p = params.replace(physics={"swing_damping_per_s": 0.0})
    ph = p.physics
    big_m, m, l, g = ph.vehicle_mass_kg, ph.load_mass_kg, ph.cable_length_m, ph.gravity_m_s2
    q0 = cable_from_swing(math.radians(60.0), math.radians(45.0))
    x0 = state3(q=q0, qdot_1_s=(-0.8, 0.8, 0.0))
    plant = PlantPhysics3d(p, x0, truth_rate_hz=100.0)
    plant.advance(5.0, 0.0, 0.0, 0.0, ph.hover_thrust_n)

    def invariants(state: np.ndarray) -> tuple[np.ndarray, float]:
        r, v, q, qd = state[0:3], state[3:6], state[6:9], state[9:12]
        v_load = v + l * qd
        momentum = big_m * v + m * v_load
        z_load = r[2] + l * q[2]
        energy = (
            0.5 * big_m * v @ v
            + 0.5 * m * v_load @ v_load
            + big_m * g * r[2]
            + m * g * z_load
            - ph.hover_thrust_n * r[2]
        )
        return momentum, float(energy)

    p0, e0 = invariants(x0)
    samples = plant.drain_samples()
    swing_q = np.array([s.q_cable for s in samples])
    assert np.ptp(swing_q[:, 1]) > 0.5  # the load really swings out of the x-z plane
    for s in samples:
        p_s, e_s = invariants(s.state)
        np.testing.assert_allclose(p_s, p0, atol=1e-9)
        assert e_s == pytest.approx(e0, abs=1e-6 * m * g * l)
        assert s.roll_rad == 0.0 and s.theta_rad == 0.0  # the load does not tilt the body
    assert not np.allclose(samples[-1].q_cable, HANGING)


def test_disturbance_forces_change_the_momentum_by_their_impulse(params: Params) -> None:
    """D3 forces: 1 N West on the vehicle and 0.5 N North on the load for 1 s (level body,
    hover thrust, no swing damping, which is an external force too): the total momentum grows
    by the impulse, (0.5, 1.0, 0) N s."""
    params = params.replace(physics={"swing_damping_per_s": 0.0})
    ph = params.physics
    big_m, m, l = ph.vehicle_mass_kg, ph.load_mass_kg, ph.cable_length_m
    force = np.array([0.0, 1.0, 0.0, 0.5, 0.0, 0.0])

    def disturbance(t_s: float, x_s3: np.ndarray) -> np.ndarray:
        return force if t_s < 1.0 - 1e-9 else np.zeros(6)

    # evaluated step by step (the default) and chunk-wise (promised independent of the state)
    for uses_state in (True, False):
        plant = PlantPhysics3d(
            params, state3(), disturbance=disturbance, disturbance_uses_state=uses_state
        )
        plant.advance(1.5, 0.0, 0.0, 0.0, ph.hover_thrust_n)
        s = plant.truth().state
        momentum = big_m * s[3:6] + m * (s[3:6] + l * s[9:12])
        np.testing.assert_allclose(momentum, [0.5, 1.0, 0.0], atol=1e-9)
        assert np.all(plant.truth().disturbance == 0.0)
        assert plant.truth().roll_rad == 0.0  # forces at the CoG do not tilt the body


def test_a_state_dependent_disturbance_sees_each_steps_state(params: Params) -> None:
    """A load force that always pushes across the cable (the planar torque's 3-D form), from a
    hanging start: evaluated at each step's state, step by step and in samples, it equals a
    loop of one-step advances through the chunked path (each takes the force at the state of
    its own start)."""
    hover = params.physics.hover_thrust_n

    def across(t_s: float, x_s3: np.ndarray) -> np.ndarray:
        q = x_s3[6:9] / np.linalg.norm(x_s3[6:9])
        return np.concatenate([np.zeros(3), np.cross([0.0, -0.5, 0.0], q)])

    chunked = PlantPhysics3d(params, state3(), disturbance=across, truth_rate_hz=100.0)
    chunked.advance(0.5, 0.0, 0.0, 0.0, hover)
    single = PlantPhysics3d(params, state3(), disturbance=across, disturbance_uses_state=False)
    for _ in range(500):
        single.advance(0.001, 0.0, 0.0, 0.0, hover)
    np.testing.assert_allclose(chunked.plant_state, single.plant_state, rtol=0, atol=1e-12)
    samples = chunked.drain_samples()
    assert len(samples) == 50
    last = samples[-1]
    np.testing.assert_allclose(last.disturbance, across(last.t_s, last.state), atol=1e-15)
    assert last.q_cable[0] > 0.01  # pushed toward North, as the planar T_phi > 0 would


def test_stepping_does_not_depend_on_chunking(params: Params) -> None:
    hover = params.physics.hover_thrust_n
    x0 = state3(q=cable_from_swing(math.radians(30.0), math.radians(120.0)))
    one = PlantPhysics3d(params, x0)
    one.advance(0.6, 0.02, -0.03, 0.1, hover * 1.02)
    many = PlantPhysics3d(params, x0)
    for _ in range(30):
        many.advance(0.02, 0.02, -0.03, 0.1, hover * 1.02)
    assert many.steps == one.steps == 600
    np.testing.assert_allclose(many.plant_state, one.plant_state, rtol=0, atol=1e-12)


def test_bad_input_raises_physics_error(params: Params) -> None:
    with pytest.raises(PhysicsError):
        PlantPhysics3d(params, np.zeros(6))
    plant = PlantPhysics3d(params, _hover_state())
    with pytest.raises(PhysicsError):
        plant.advance(0.1, math.nan, 0.0, 0.0, 40.0)
    with pytest.raises(PhysicsError):
        plant.advance(-1.0, 0.0, 0.0, 0.0, 40.0)


def test_airframe_carries_the_x4_inertia_and_rotor_torque(params: Params) -> None:
    for preset in (params, load_params("tuned")):
        af = preset.airframe
        assert (af.inertia_xx_kg_m2, af.inertia_yy_kg_m2, af.inertia_zz_kg_m2) == (
            0.082,
            0.082,
            0.149,
        )
        assert af.rotor_torque_coeff_n_m_s2 == 1.0697e-7  # docs/model.md §2.1
    for key, bad in (("inertia_xx_kg_m2", 0.0), ("inertia_zz_kg_m2", -1.0)):
        with pytest.raises(ConfigError, match=key):
            params.replace(airframe={key: bad})
    with pytest.raises(ConfigError, match="rotor_torque_coeff_n_m_s2"):
        params.replace(airframe={"rotor_torque_coeff_n_m_s2": -1e-7})
