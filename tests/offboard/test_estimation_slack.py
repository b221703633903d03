"""The estimator through a slack line (offboard/estimation/slack.py): in process, the plant's
own physics with the ground, its sensors at the `realistic` level, no load sensor.

The flight: take off (the line snaps taut at 1.5 m), hover at 2.5 m, descend to 1.0 m so the
load lands and the line goes slack, move 0.8 m North over the resting load, climb back to
2.5 m: the line snaps taut 32 deg off the vertical and the load swings. A taut-line filter
explains the missing pull with its hover thrust and wind and finds the swing again only
slowly (today's filter before the slack watch, measured on this flight: 6.3 and 18.6 deg RMS
of swing error from 1 s after the re-taut on seeds 0 and 1); with the slack watch it flies the
vehicle alone while slack and restarts the swing from the cable's pull.

Tolerances from the sensors: the pull's direction is known per sample to about
sqrt(2) M sigma_a / (m g) = sqrt(2) 4 kg 0.15 m/s^2 / 9.81 N = 5 deg; the filter averages
over about a quarter of a swing period (27 samples at 50 Hz), 1 deg; three times that is the
bound on the swing angle's RMS error, and the rate's is that angle over the pendulum's
1 / omega_n = 0.35 s (8.6 deg/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from closed_loop import measurement_of

from offboard.estimation import CommandInput, Measurement, PlanarEkf, SpatialEkf
from offboard.estimation.slack import LineWatch, cable_pull_n, taut_tension_n
from plant_sim.contact import Contact
from plant_sim.physics import PlantPhysics
from plant_sim.plant3d import Plant3d
from plant_sim.sensors import NoisyTelemetry, SensedTruth3d, SensorModel
from slung_load_model import ModelKind, Params, build_model, load_scenario
from slung_load_model.frames import specific_force_frd_to_accel
from slung_load_model.layout3d import cable_direction

DT_S = 0.02
ESTIMATE_FROM_S = 5.0  # hovering, the line taut
END_S = 18.0
ANGLE_BOUND_DEG = 3.0  # see the module docstring
RATE_BOUND_DEG_S = 8.6
DIRECTION_BOUND_DEG = math.sqrt(2.0) * ANGLE_BOUND_DEG  # 3-D: two angles' errors together


def _reference(t: float) -> tuple[float, float]:
    """(x, z): up to 2.5 m; from 8 s down to 1.0 m (the load lands), 10-12 s 0.8 m North,
    12-13.5 s back up to 2.5 m."""
    if t < 8.0:
        z = 2.5
    elif t < 12.0:
        z = 2.5 - 1.5 * min(1.0, (t - 8.0) / 2.0)
    else:
        z = 1.0 + 1.5 * min(1.0, (t - 12.0) / 1.5)
    x = 0.0 if t < 10.0 else 0.8 * min(1.0, (t - 10.0) / 2.0)
    return x, z


@dataclass(frozen=True)
class Sample:
    t_s: float
    taut: bool  # the plant's line
    phi_rad: float
    omega_rad_s: float
    est_phi_rad: float
    est_omega_rad_s: float
    est_line: str
    est_hover_n: float


def _fly(params: Params, seed: int) -> list[Sample]:
    """The flight of the module docstring, flown by a PD on the plant's truth (the flight
    script is not under test); the estimator sees the sensors and the commands."""
    p = params.physics
    m_v, m_l, g = p.vehicle_mass_kg, p.load_mass_kg, p.gravity_m_s2
    plant = PlantPhysics(params, load_scenario("hover"), ground_start=True)
    sensors = SensorModel(params, "realistic", seed=seed, load_sensor=False)
    est = PlanarEkf(params)
    flown: CommandInput | None = None
    out: list[Sample] = []
    for k in range(round(END_S / DT_S)):
        t = k * DT_S
        truth = plant.truth()
        x_ref, z_ref = _reference(t)
        taut = truth.contact is Contact.TAUT
        az = 4.0 * (z_ref - truth.z_m) - 4.0 * truth.vz_m_s
        ax = 1.0 * (x_ref - truth.x_m) - 1.5 * truth.vx_m_s
        theta = max(-0.15, min(0.15, ax / g))
        thrust = ((m_v + (m_l if taut else 0.0)) * g + (m_v + m_l) * az) / math.cos(theta)
        if truth.contact is Contact.LANDED:
            thrust = 1.3 * m_v * g
        if t >= ESTIMATE_FROM_S:
            e = est.update(t, measurement_of(sensors.read_planar(truth), params), flown)
            assert e.valid
            out.append(
                Sample(
                    t,
                    taut,
                    truth.phi_rad,
                    truth.omega_rad_s,
                    float(e.x[4]),
                    float(e.x[5]),
                    e.line,
                    e.hover_thrust_n,
                )
            )
            flown = CommandInput(0.0, theta, thrust)
        plant.advance(DT_S, theta, thrust)
    return out


def _rms_deg(values: list[float]) -> float:
    return math.degrees(math.sqrt(float(np.mean(np.square(values)))))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_swing_is_found_again_after_a_slack_line(params: Params, seed: int) -> None:
    samples = _fly(params, seed)
    slack = [s for s in samples if not s.taut]
    assert slack, "the flight has a slack phase"
    t_retaut = next(s.t_s for s in samples if s.taut and s.t_s > slack[-1].t_s)
    # the estimator saw the slack line: all of it but the 60 ms it takes to decide
    seen = [s for s in slack if s.t_s > slack[0].t_s + 0.1]
    assert seen and all(s.est_line == "slack" for s in seen)
    after = [s for s in samples if s.t_s >= t_retaut + 1.0]
    assert all(s.est_line == "taut" for s in after)
    angle = _rms_deg([s.phi_rad - s.est_phi_rad for s in after])
    rate = _rms_deg([s.omega_rad_s - s.est_omega_rad_s for s in after])
    assert angle <= ANGLE_BOUND_DEG, f"swing angle RMS error {angle:.2f} deg after the re-taut"
    assert rate <= RATE_BOUND_DEG_S, f"swing rate RMS error {rate:.2f} deg/s after the re-taut"
    # the slack phase did not drag the hover thrust off: within 2 % of (M + m) g at the end
    hover = np.mean([s.est_hover_n for s in samples[-50:]])
    assert hover == pytest.approx(params.physics.hover_thrust_n, rel=0.02)
    # the swing after the re-taut is a real one (the test would be empty otherwise)
    assert max(abs(s.phi_rad) for s in after) > math.radians(10.0)


def test_the_3d_filter_finds_the_cable_again_after_a_slack_line(params: Params) -> None:
    """The same flight on the 3-D plant (its ground, its slack line, its sensors as the plant
    process sends them: `NoisyTelemetry`, HIGHRES_IMU's specific force), the 3-D filter:
    the angle between the estimated and the true cable direction from 1 s after the re-taut,
    two angles' errors (sqrt(2) x the planar bound). The 3-D filter without the slack watch:
    13.7 deg on this flight."""
    p = params.physics
    m_v, m_l, g = p.vehicle_mass_kg, p.load_mass_kg, p.gravity_m_s2
    plant = Plant3d(params, load_scenario("hover"), ground_start=True)
    sensors = NoisyTelemetry(params, "realistic", seed=0)
    est = SpatialEkf(params)
    flown: CommandInput | None = None
    rows: list[tuple[float, bool, float, str]] = []
    for k in range(round(END_S / DT_S)):
        t = k * DT_S
        truth = plant.truth()
        x_ref, z_ref = _reference(t)
        taut = truth.contact is Contact.TAUT
        az = 4.0 * (z_ref - truth.z_m) - 4.0 * truth.vz_m_s
        ax = 1.0 * (x_ref - truth.x_m) - 1.5 * truth.vx_m_s
        theta = max(-0.15, min(0.15, ax / g))
        thrust = ((m_v + (m_l if taut else 0.0)) * g + (m_v + m_l) * az) / math.cos(theta)
        if truth.contact is Contact.LANDED:
            thrust = 1.3 * m_v * g
        if t >= ESTIMATE_FROM_S:
            seen = sensors.with_imu(truth)
            assert isinstance(seen, SensedTruth3d)
            x3 = seen.exact_state
            attitude = (seen.roll_angle_rad, seen.theta_rad, seen.yaw_angle_rad)
            accel = specific_force_frd_to_accel(list(seen.specific_force_frd_m_s2), *attitude, g)
            meas = Measurement(
                roll_rad=attitude[0], theta_rad=attitude[1], yaw_rad=attitude[2],
                p_m=np.array(x3[0:3]), v_m_s=np.array(x3[3:6]), accel_m_s2=np.array(accel),
            )  # fmt: skip
            e = est.update(t, meas, flown)
            assert e.valid
            q_true = np.asarray(truth.exact_state[6:9], dtype=float)
            q_est = cable_direction(float(e.x[6]), float(e.x[7]))
            angle = math.acos(max(-1.0, min(1.0, float(q_true @ q_est))))
            rows.append((t, taut, angle, e.line))
            flown = CommandInput(0.0, theta, thrust)
        plant.advance(DT_S, (0.0, theta, 0.0, thrust))
    slack = [r for r in rows if not r[1]]
    assert slack
    t_retaut = next(r[0] for r in rows if r[1] and r[0] > slack[-1][0])
    assert all(r[3] == "slack" for r in slack if r[0] > slack[0][0] + 0.1)
    error = _rms_deg([r[2] for r in rows if r[0] >= t_retaut + 1.0])
    assert error <= DIRECTION_BOUND_DEG, f"cable direction RMS error {error:.2f} deg"


def test_the_taut_tension_is_the_models(params: Params) -> None:
    """`taut_tension_n` is the exact model's tension, and the pull measured from the model's
    own acceleration is S q."""
    p = params.physics
    model = build_model(ModelKind.EXACT, p)
    x = np.array([0.3, 2.0, 0.4, -0.2, math.radians(35.0), 1.2])
    theta, thrust, fx = math.radians(-8.0), 53.0, 1.5
    s_model = model.tension_n(x, np.array([theta, thrust]), np.array([fx, 0.0, 0.0]))
    q = np.array([math.sin(x[4]), 0.0, -math.cos(x[4])])
    f_thrust = thrust * np.array([math.sin(theta), 0.0, math.cos(theta)])
    force = np.array([fx, 0.0, 0.0])
    s = taut_tension_n(p, q, float(x[5]) ** 2, f_thrust, force)
    assert s == pytest.approx(s_model, rel=1e-12)
    xdot = model.xdot(x, np.array([theta, thrust]), np.array([fx, 0.0, 0.0]))
    accel = np.array([xdot[2], 0.0, xdot[3]])
    pull = cable_pull_n(p, accel, np.zeros(3), f_thrust, force)
    assert pull == pytest.approx(s * q, abs=1e-9)


def test_a_hard_swings_low_tension_is_not_slack(params: Params) -> None:
    """75 deg at its turning point: S = m T cos(75 deg) / (M + m) = 2.5 N, predicted as low as
    it is measured: never slack. A pull of nothing against 9.8 N predicted: slack after three
    samples, taut again two samples after the pull is back."""
    watch = LineWatch(params.physics)
    for _ in range(50):
        assert watch.observe(2.5, 2.54, 0.9) == ""
    assert watch.taut and not watch.pending
    assert [watch.observe(0.4, 9.8, 0.9) for _ in range(3)] == ["", "", "slack"]
    assert not watch.taut
    assert [watch.observe(9.0, 9.8, 0.9) for _ in range(2)] == ["", "taut"]
    assert watch.taut and watch.slack_phases == 1
