"""The estimators' contract and what they must get right (docs/estimation.md).

Conformance (every estimator): it never raises, whatever arrives (NaN, missing parts, a
time that goes backwards, malformed arrays), waits for a position before it says anything
valid, and converges on the truth of a simulated flight with realistic sensor noise and no
load sensor. The planar EKF besides: the wind force and the hover thrust after a payload
mass step, and the offset-free NMPC: a steady wind leaves no steady offset.

Tolerances are the issue's targets (swing angle 2 deg, rate 5 deg/s RMS; hover thrust 2 %;
offset 0.02 m) or come from the sensor noise (a force on a 4 kg vehicle measured through
0.15 m/s^2 of accelerometer noise).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from closed_loop import measurement_of, run_closed_loop
from controller_support import compiled_controller

from offboard.controller_api import Reference
from offboard.controllers.ocp import Ocp
from offboard.estimation import (
    CommandInput,
    Estimate,
    Estimator,
    Measurement,
    PlanarEkf,
    SpatialEkf,
)
from offboard.estimation.disturbance_gate import gated_scalar, gated_vector
from plant_sim.physics import PlantPhysics
from plant_sim.physics3d import PlantPhysics3d
from plant_sim.sensors import NOISE_LEVELS, SensorModel, noise_level
from slung_load_model import ConfigError, Params, Scenario, load_scenario, state
from slung_load_model.frames import frd_to_model3, model3_to_frd, specific_force_frd_to_accel
from slung_load_model.layout3d import cable_from_swing, exact_to_angles, state3
from slung_load_model.scenario import scenario_from_dict

ESTIMATORS: dict[str, Callable[[Params], Estimator]] = {
    "planar_ekf": PlanarEkf,
    "spatial_ekf": SpatialEkf,
}
PERIOD_S = 0.02


def swing_scenario(phi_deg: float = 30.0) -> Scenario:
    return scenario_from_dict(
        {
            "name": "swing",
            "duration_s": 12.0,
            "initial_state": {"phi_deg": phi_deg},
            "reference": [{"t_s": 0.0, "x_m": 0.0, "z_m": 0.0}],
        }
    )


def fly_alongside(
    params: Params,
    scenario: Scenario,
    estimator: Estimator,
    *,
    noise: str = "realistic",
    seconds: float = 10.0,
    seed: int = 3,
) -> tuple[np.ndarray, np.ndarray, list[Estimate]]:
    """The plant flies open loop (hover thrust, a slow 3 deg pitch wave: the vehicle moves,
    the load swings freely); the estimator watches the sensors (no load sensor) and the
    commands. Returns (times, true states, estimates)."""
    plant = PlantPhysics(params, scenario)
    sensors = SensorModel(params, noise, seed=seed, load_sensor=False)
    estimator.reset()
    ts, truths, estimates = [], [], []
    flown: CommandInput | None = None
    for k in range(round(seconds / PERIOD_S) + 1):
        truth = plant.truth()
        reading = sensors.read_planar(truth, plant.params.physics)
        estimates.append(estimator.update(k * PERIOD_S, measurement_of(reading, params), flown))
        ts.append(k * PERIOD_S)
        truths.append(truth.state)
        theta = math.radians(3.0) * math.sin(2.0 * math.pi * 0.3 * k * PERIOD_S)
        thrust = params.physics.hover_thrust_n
        plant.advance(PERIOD_S, theta, thrust)
        flown = CommandInput(0.0, theta, thrust)
    return np.array(ts), np.array(truths), estimates


def planar_state(e: Estimate) -> np.ndarray:
    """The estimate as a planar state (a 3-D estimator's P3 read in the plane y = 0)."""
    x = np.asarray(e.x)
    if x.size == 6:
        return x
    return np.array([x[0], x[2], x[3], x[5], x[6], x[8]])


# --- conformance: every estimator --------------------------------------------------------
@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_honours_the_protocol(name: str, params: Params) -> None:
    est = ESTIMATORS[name](params)
    assert isinstance(est, Estimator)
    assert isinstance(est.name, str) and est.name


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_never_raises_on_bad_or_missing_inputs(name: str, params: Params) -> None:
    est = ESTIMATORS[name](params)
    good = Measurement(theta_rad=0.0, p_m=np.zeros(3), v_m_s=np.zeros(3), accel_m_s2=np.zeros(3))
    hover = CommandInput(0.0, 0.0, params.physics.hover_thrust_n)
    nan3 = np.full(3, math.nan)
    bad_inputs: list[tuple[float, Measurement, CommandInput | None]] = [
        (0.0, Measurement(theta_rad=None, roll_rad=None), None),
        (0.02, Measurement(p_m=nan3, v_m_s=np.zeros(3)), hover),
        (math.nan, good, hover),
        (math.inf, good, hover),
        (0.04, Measurement(p_m=np.zeros(2), v_m_s=np.zeros(7)), hover),  # malformed
        (0.06, Measurement(p_m=np.zeros(3), v_m_s=np.zeros(3), accel_m_s2=nan3), hover),
        (0.08, good, CommandInput(math.nan, math.nan, math.nan)),
        (0.10, Measurement(theta_rad=math.nan, p_m=np.zeros(3), v_m_s=np.zeros(3)), hover),
        (0.05, good, hover),  # time went backwards: a restart
        (0.07, Measurement(p_m=np.zeros(3), v_m_s=np.zeros(3), load_q=np.zeros(3)), hover),
        (0.09, Measurement(p_m=np.zeros(3), v_m_s=np.zeros(3), load_p_m=nan3), hover),
        (0.11, Measurement(p_m=np.full(3, 1e300), v_m_s=np.zeros(3)), hover),
        (0.13, good, CommandInput(0.0, 0.0, 1e300)),
    ]
    for t, m, c in bad_inputs:
        e = est.update(t, m, c)
        assert isinstance(e, Estimate)
        assert e.disturbance.shape in ((3,), (6,))
    est.reset()
    first = est.update(0.0, Measurement(), hover)
    assert not first.valid and first.message  # no position yet: nothing to say
    for k in range(1, 20):
        e = est.update(k * PERIOD_S, good, hover)
    assert e.valid and np.all(np.isfinite(e.x)) and np.all(np.isfinite(e.disturbance))


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_converges_on_the_truth_of_a_noisy_flight_without_load_sensor(
    name: str, params: Params
) -> None:
    t, truth, estimates = fly_alongside(params, swing_scenario(30.0), ESTIMATORS[name](params))
    assert all(e.valid for e in estimates)
    est = np.array([planar_state(e) for e in estimates])
    after = t >= 2.0  # the first swing periods are the filter's to converge in
    dphi = np.remainder(est[after, 4] - truth[after, 4] + math.pi, 2 * math.pi) - math.pi
    phi_err = np.degrees(np.sqrt(np.mean(dphi**2)))
    om_err = np.degrees(np.sqrt(np.mean((est[after, 5] - truth[after, 5]) ** 2)))
    assert phi_err <= 2.0, phi_err
    assert om_err <= 5.0, om_err
    # the swing really was there to find: 30 deg, barely damped (alpha = 0.1 1/s)
    assert np.degrees(np.abs(truth[after, 4]).max()) > 20.0
    pos_err = np.abs(est[after, :2] - truth[after, :2]).max()
    assert pos_err < 0.1  # 5 sigma of the realistic position noise plus its slow wander


def test_the_3d_filter_finds_a_swing_out_of_the_plane(params: Params) -> None:
    """A 3-D plant flight: a 25 deg swing toward North-West and a roll and pitch wave; the
    3-D EKF, on noisy sensors and no load sensor, finds both swing angles."""
    q0 = cable_from_swing(math.radians(25.0), math.radians(135.0))
    plant = PlantPhysics3d(params, state3(p_m=(0.0, 0.0, 10.0), q=q0), initial_yaw_rad=0.4)
    sensors = SensorModel(params, "realistic", seed=5, load_sensor=False)
    est = SpatialEkf(params)
    thrust = params.physics.hover_thrust_n
    flown: CommandInput | None = None
    errors = []
    for k in range(round(8.0 / PERIOD_S) + 1):
        truth = plant.truth()
        reading = sensors.read_3d(truth)
        m = measurement_of(reading, params)
        e = est.update(k * PERIOD_S, m, flown)
        if k * PERIOD_S >= 2.0:
            true_angles = exact_to_angles(truth.state)[6:10]
            errors.append(np.asarray(e.x[6:10]) - true_angles)
        wave = math.radians(3.0) * math.sin(2.0 * math.pi * 0.3 * k * PERIOD_S)
        plant.advance(PERIOD_S, 0.5 * wave, wave, 0.4, thrust)
        flown = CommandInput(0.5 * wave, wave, thrust)
    err = np.degrees(np.sqrt(np.mean(np.array(errors) ** 2, axis=0)))
    assert err[0] <= 2.0 and err[1] <= 2.0, err  # phi_x, phi_y [deg]
    assert err[2] <= 5.0 and err[3] <= 5.0, err  # their rates [deg/s]
    assert abs(e.hover_thrust_n - thrust) < 0.02 * thrust


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_reset_forgets_the_flight(name: str, params: Params) -> None:
    est = ESTIMATORS[name](params)
    _, _, estimates = fly_alongside(params, swing_scenario(20.0), est, seconds=1.0)
    assert estimates[-1].updates > 1
    est.reset()
    e = est.update(0.0, Measurement(), None)
    assert not e.valid and e.updates == 0


# --- the planar EKF: wind, hover thrust, the load sensor when there is one ---------------
def test_estimates_a_steady_wind_force(params: Params) -> None:
    _, _, estimates = fly_alongside(
        params, load_scenario("wind_steady"), PlanarEkf(params), noise="none", seconds=8.0
    )
    fx = np.array([e.force_n[0] for e in estimates[-100:]])
    # noise-free data: on average to 0.02 N; the pitch wave's thrust, which the attitude loop
    # makes a little different from the command (its rotor differential), leaves +/- 0.15 N
    assert abs(fx.mean() - (-3.5)) < 0.02, fx.mean()
    assert np.abs(fx - (-3.5)).max() < 0.15
    # the controller is fed the force shrunk by its significance (disturbance_gate)
    last = estimates[-1]
    k = PlanarEkf(params).tuning.disturbance_gate_sigmas
    fed = gated_scalar(float(last.force_n[0]), float(last.force_sigma_n[0]), k)
    assert last.disturbance[0] == fed
    assert abs(fed - last.force_n[0]) <= 0.5 * k * last.force_sigma_n[0]


def test_hover_thrust_follows_a_payload_mass_step_within_3_s(params: Params) -> None:
    scenario = load_scenario("mass_step")
    t, _, estimates = fly_alongside(params, scenario, PlanarEkf(params), seconds=10.0)
    change = scenario.plant_changes[0]
    true_hover = (params.physics.vehicle_mass_kg + change.load_mass_kg) * 9.81
    hover = np.array([e.hover_thrust_n for e in estimates])
    before = (t > 3.0) & (t < change.t_s)
    assert np.abs(hover[before] - params.physics.hover_thrust_n).max() < 0.02 * true_hover
    settled = t >= change.t_s + 3.0
    assert np.abs(hover[settled] - true_hover).max() <= 0.02 * true_hover
    # the controllers' disturbance carries the missing thrust as a downward force
    last = estimates[-1]
    shortfall = params.physics.hover_thrust_n - hover[-1]
    k = PlanarEkf(params).tuning.disturbance_gate_sigmas
    assert last.disturbance[1] == gated_scalar(shortfall, last.hover_thrust_sigma_n, k)
    assert last.disturbance[1] < -2.0


def test_fuses_a_load_sensor_or_the_payload_position(params: Params) -> None:
    est = PlanarEkf(params)
    phi = math.radians(20.0)
    q = np.array([math.sin(phi), 0.0, -math.cos(phi)])
    p = np.array([0.0, 0.0, 10.0])
    for source in ("load_q", "load_p_m"):
        est.reset()
        load = {"load_q": q} if source == "load_q" else {"load_p_m": p + 1.5 * q}
        e = est.update(0.0, Measurement(p_m=p, v_m_s=np.zeros(3), **load), None)
        assert e.x[4] == pytest.approx(phi, abs=1e-9)
        assert e.x_sigma[4] == pytest.approx(est.tuning.load_angle_sigma_rad)


def test_the_disturbance_gate_withholds_little_from_a_significant_force() -> None:
    sigma = 0.8
    for k in (0.5, 1.0, 2.0):
        for d in np.linspace(-10.0, 10.0, 201):
            fed = gated_scalar(float(d), sigma, k)
            # shrunk toward zero, never past it, by at most k sigma / 2 (at |d| = k sigma)
            assert 0.0 <= fed / d <= 1.0 if d else fed == 0.0
            assert abs(d - fed) <= 0.5 * k * sigma + 1e-12
        many = 10.0 * k * sigma  # ten gate widths out: within 1 % of the whole force
        assert gated_scalar(many, sigma, k) == pytest.approx(many, rel=0.01)
    assert gated_scalar(0.3, sigma, 0.0) == 0.3  # k = 0: fed as estimated
    assert gated_scalar(0.3, math.nan, 1.0) == 0.3  # no sigma: nothing to judge it by
    # a horizontal force is gated by its length: the same at every heading
    f, s = np.array([1.2, -0.4]), np.array([0.8, 0.8])
    for yaw in np.linspace(0.0, 2.0 * math.pi, 7):
        c, sn = math.cos(yaw), math.sin(yaw)
        turned = np.array([c * f[0] - sn * f[1], sn * f[0] + c * f[1]])
        fed = gated_vector(turned, s, 1.0)
        assert np.linalg.norm(fed) == pytest.approx(np.linalg.norm(gated_vector(f, s, 1.0)))
        assert np.allclose(fed / np.linalg.norm(fed), turned / np.linalg.norm(turned))


# --- offset-free NMPC --------------------------------------------------------------------
def test_zero_disturbance_leaves_the_nmpc_unchanged(params: Params) -> None:
    ctrl = compiled_controller("nmpc")
    x0, ref = state(phi_rad=0.3), Reference.hover_at(params)
    p = Ocp.parameters(np.append(x0, 0.0), ref.state, ref.input)
    assert np.array_equal(p[-3:], np.zeros(3))
    plain = ctrl.step(0.0, x0, ref).command
    ctrl.reset()
    zero = ctrl.step(0.0, x0, ref, disturbance=np.zeros(3)).command
    ctrl.reset()
    nan = ctrl.step(0.0, x0, ref, disturbance=np.full(3, math.nan)).command  # ignored
    assert plain == zero == nan


def test_the_nmpc_leans_into_a_predicted_wind(params: Params) -> None:
    ctrl = compiled_controller("nmpc")
    ref = Reference.hover_at(params)
    headwind = ctrl.step(0.0, state(), ref, disturbance=np.array([-3.5, 0.0, 0.0])).command
    # a wind toward -x is held by tilting the thrust toward +x: theta > 0
    assert headwind.theta_rad > 0.01
    ctrl.reset()
    heavy = ctrl.step(0.0, state(), ref, disturbance=np.array([0.0, -3.0, 0.0])).command
    assert heavy.thrust_n > params.physics.hover_thrust_n + 1.0


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["wind_steady", "wind_steady_7n"])
def test_a_steady_wind_leaves_no_steady_offset(scenario: str, params: Params) -> None:
    r = run_closed_loop(
        params,
        load_scenario(scenario),
        "nmpc",
        controller=compiled_controller("nmpc"),
        load_source="estimate",
        sensor_noise="realistic",
    )
    tail = r.t_s >= r.t_s[-1] - 5.0
    assert abs(float(np.mean(r.states[tail, 0]))) <= 0.02
    truth_fed = run_closed_loop(
        params, load_scenario(scenario), "nmpc", controller=compiled_controller("nmpc")
    )
    assert abs(float(np.mean(truth_fed.states[tail, 0]))) > 0.15  # the offset it removes


# --- the plant side: sensors and the mass step -------------------------------------------
def test_sensor_model_is_seeded_and_none_is_the_truth(params: Params) -> None:
    plant = PlantPhysics(params, swing_scenario(10.0))
    truth = plant.truth()
    exact = SensorModel(params, "none", load_sensor=True).read_planar(truth)
    assert np.array_equal(exact.p_m, [truth.state[0], 0.0, truth.state[1]])
    assert exact.theta_rad == truth.theta_rad
    accel = specific_force_frd_to_accel(exact.specific_force_frd_m_s2, 0.0, exact.theta_rad)
    assert np.allclose(accel, SensorModel(params, "none").true_accel_planar(truth), atol=1e-12)
    assert exact.load_q is not None and exact.load_q[0] == pytest.approx(math.sin(0.1745), 1e-3)
    assert SensorModel(params, "none", load_sensor=False).read_planar(truth).load_q is None
    a = SensorModel(params, "realistic", seed=7).read_planar(truth)
    b = SensorModel(params, "realistic", seed=7).read_planar(truth)
    c = SensorModel(params, "realistic", seed=8).read_planar(truth)
    assert np.array_equal(a.specific_force_frd_m_s2, b.specific_force_frd_m_s2)
    assert not np.array_equal(a.specific_force_frd_m_s2, c.specific_force_frd_m_s2)


def test_sensor_noise_has_the_documented_spread(params: Params) -> None:
    plant = PlantPhysics(params, swing_scenario(0.0))
    truth = plant.truth()
    level = noise_level("realistic")
    sensors = SensorModel(params, level, seed=1)
    n = 4000
    readings = [sensors.read(0.0, np.zeros(3), np.zeros(3), (0, 0, 0), np.zeros(3), None)]
    readings += [
        sensors.read(0.0, np.zeros(3), np.zeros(3), (0, 0, 0), np.zeros(3), None)
        for _ in range(n - 1)
    ]
    f = np.array([r.specific_force_frd_m_s2 for r in readings])
    # white part: the sample spread is within 5 % of sigma (n = 4000: its own sigma is 1.1 %)
    assert np.std(f[:, 0]) == pytest.approx(level.accel_m_s2, rel=0.05)
    v = np.array([r.v_m_s for r in readings])
    assert np.std(v[:, 2]) == pytest.approx(level.velocity_m_s, rel=0.05)
    assert truth.state[4] == 0.0
    with pytest.raises(ValueError, match="realistic"):
        noise_level("loud")
    assert set(NOISE_LEVELS) == {"none", "realistic", "high"}


def test_body_frame_conversions_invert_and_read_gravity(params: Params) -> None:
    v = (0.3, -1.2, 2.5)
    for att in ((0.0, 0.0, 0.0), (0.2, -0.4, 1.0), (-0.5, 0.7, -2.0)):
        back = model3_to_frd(frd_to_model3(v, *att), *att)
        assert np.allclose(back, v, atol=1e-12)
    # level and at rest, an accelerometer reads -g on its down axis: acceleration zero
    assert np.allclose(specific_force_frd_to_accel((0.0, 0.0, -9.81), 0.0, 0.0), 0.0)
    # a thrust of T/M along the body's up axis pitched by theta points along (sin, 0, cos)
    up = frd_to_model3((0.0, 0.0, -1.0), 0.0, 0.3)
    assert np.allclose(up, (math.sin(0.3), 0.0, math.cos(0.3)))


def test_plant_changes_the_load_mass_at_the_scenario_time(params: Params) -> None:
    plant = PlantPhysics(params, load_scenario("mass_step"))
    plant.advance(4.98, 0.0, params.physics.hover_thrust_n)
    assert plant.params.physics.load_mass_kg == 1.0
    assert plant.truth().tension_n == pytest.approx(9.81, rel=1e-3)
    plant.advance(0.04, 0.0, params.physics.hover_thrust_n)
    assert plant.params.physics.load_mass_kg == 1.3
    assert plant.steps == 5020
    # the heavier load now pulls harder: tension near 1.3 g, the vehicle starts to sink
    assert plant.truth().tension_n > 1.2 * 9.81
    assert plant.truth().state[3] < 0.0


def test_a_bad_plant_change_is_a_config_error() -> None:
    base = {"name": "x", "duration_s": 1.0, "reference": [{"t_s": 0.0, "x_m": 0.0, "z_m": 0.0}]}
    with pytest.raises(ConfigError, match="plant_change"):
        scenario_from_dict({**base, "plant_change": [{"t_s": 1.0, "mass": 2.0}]})
    with pytest.raises(ConfigError, match="increase"):
        scenario_from_dict(
            {
                **base,
                "plant_change": [
                    {"t_s": 2.0, "load_mass_kg": 1.2},
                    {"t_s": 1.0, "load_mass_kg": 1.3},
                ],
            }
        )


@pytest.mark.slow
def test_nmpc3d_on_the_3d_estimate_holds_against_a_wind_from_an_unknown_direction(
    params: Params,
) -> None:
    from closed_loop3d import run_closed_loop3d

    from offboard.controllers import make_controller3d

    ctrl = make_controller3d("nmpc3d", params)
    scenario = load_scenario("wind_steady_3d")
    r = run_closed_loop3d(
        params, scenario, "nmpc3d", controller=ctrl, load_source="estimate", duration_s=15.0
    )
    tail = r.t_s >= r.t_s[-1] - 5.0
    offset = np.mean(r.states3[tail, :3] - r.p_ref_m[tail], axis=0)
    assert math.hypot(offset[0], offset[1]) <= 0.02, offset
    assert r.est_force_n is not None
    # the wind (3.5 N from compass 200 deg: toward 20 deg, x North, y West) was found
    wind = 3.5 * np.array([math.cos(math.radians(20.0)), -math.sin(math.radians(20.0))])
    assert np.allclose(np.mean(r.est_force_n[tail], axis=0), wind, atol=0.3)
    truth_fed = run_closed_loop3d(params, scenario, "nmpc3d", controller=ctrl, duration_s=15.0)
    truth_offset = np.mean(truth_fed.states3[tail, :3] - truth_fed.p_ref_m[tail], axis=0)
    assert math.hypot(truth_offset[0], truth_offset[1]) > 0.15


@pytest.mark.slow
def test_the_3d_estimate_follows_a_large_oblique_swing_without_sensor_noise(
    params: Params,
) -> None:
    """damping_3d (60 deg, oblique) on the 3-D estimate, noise-free: the filter's model is the
    plant's exact one, so the cable direction's error is only what the thrust's uncertainty
    leaves while the attitude loop chases roll and pitch and what the unmeasured initial swing
    rate costs (under 2 deg RMS). Before the 3-D filter's own tuning (`spatial_tuning`) the
    two force states took up the swing's pull: 6.5 deg RMS, 7.3 deg at 3 s (docs/estimation.md
    §6)."""
    from closed_loop3d import run_closed_loop3d

    from slung_load_model.layout3d import S3, angles_to_exact

    r = run_closed_loop3d(
        params,
        load_scenario("damping_3d"),
        "nmpc3d",
        duration_s=3.0,
        load_source="estimate",
        sensor_noise="none",
    )
    assert r.est_states is not None
    q_est = np.array([angles_to_exact(x)[S3.QX : S3.QZ + 1] for x in r.est_states])
    q_true = r.states3[:, S3.QX : S3.QZ + 1]
    q_true = q_true / np.linalg.norm(q_true, axis=1)[:, None]
    error_deg = np.degrees(np.arccos(np.clip(np.sum(q_est * q_true, axis=1), -1.0, 1.0)))
    assert math.sqrt(float(np.mean(error_deg**2))) <= 2.0, error_deg.max()
    last_second = r.t_s >= r.t_s[-1] - 1.0
    assert float(error_deg[last_second].max()) <= 1.5, error_deg[last_second]


def test_the_offboard_process_flies_the_3d_filter_on_its_own_tuning(params: Params) -> None:
    """The offboard process builds its filter through `EstimateLoadSource`: in 3-D it must be
    the in-process loop's (`SpatialEkf`'s default, `spatial_tuning`), in 2-D the planar one."""
    from offboard.estimation import EkfTuning, SpatialEkf, spatial_tuning
    from offboard.load_sources.estimate import EstimateLoadSource

    three_d = EstimateLoadSource(params, three_d=True, say=lambda _: None)
    assert isinstance(three_d.estimator, SpatialEkf)
    assert three_d.estimator.tuning == spatial_tuning() == SpatialEkf(params).tuning
    assert spatial_tuning() != EkfTuning()
    planar = EstimateLoadSource(params, three_d=False, say=lambda _: None)
    assert planar.estimator.tuning == EkfTuning()  # type: ignore[attr-defined]
