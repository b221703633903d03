"""The 3-D scenario API (issue 11): planar files as the x-z plane of the 3-D scenario, 3-D keys,
the lemniscate, compass-style wind and heading, the torque's 3-D force, the 3-D metrics."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from slung_load_model import (
    ConfigError,
    compute_metrics,
    compute_metrics3,
    load_scenario,
    scenario_names,
)
from slung_load_model.layout import S
from slung_load_model.layout3d import (
    S3,
    cable_from_swing,
    planar_disturbance_to_3d,
    planar_to_exact,
    state3,
    swing_azimuth_rad,
    swing_magnitude_rad,
)
from slung_load_model.scenario import MetricWindow, scenario_from_dict

PLANAR = ("damping", "disturbance", "hover", "step", "step_10m")
THREE_D = ("damping_3d", "figure8", "step_3d", "wind_3d")


def _scenario(**tables: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": "t",
        "duration_s": 5.0,
        "reference": [{"t_s": 0.0, "x_m": 0.0, "z_m": 0.0}],
    }
    data.update(tables)
    return data


def test_the_packaged_scenarios_are_the_planar_and_3d_ones() -> None:
    assert set(PLANAR) | set(THREE_D) <= set(scenario_names())
    for name in PLANAR:
        assert not load_scenario(name).is_3d, name
    for name in THREE_D:
        assert load_scenario(name).is_3d, name


@pytest.mark.parametrize("name", PLANAR)
def test_a_planar_file_is_the_3d_scenario_in_the_x_z_plane(name: str) -> None:
    s = load_scenario(name)
    np.testing.assert_array_equal(s.initial_state3, planar_to_exact(s.initial_state))
    assert s.yaw_rad == 0.0
    t = np.linspace(0.0, s.duration_s, 301)
    p, v = s.reference3(t)
    assert p.shape == v.shape == (t.size, 3)
    np.testing.assert_array_equal(p[:, 0], [s.reference_at(float(ti))[0] for ti in t])
    np.testing.assert_array_equal(p[:, 2], [s.reference_at(float(ti))[1] for ti in t])
    assert np.all(p[:, 1] == 0.0) and np.all(v == 0.0)
    # the disturbance in 3-D: planar_disturbance_to_3d at every cable angle of the plane
    for ti in (0.0, 1.3, 1.5, 5.0):
        for phi in (-1.2, 0.0, 0.4, 2.5):
            x3 = planar_to_exact(s.initial_state.copy())
            x3[S3.QX : S3.QZ + 1] = (math.sin(phi), 0.0, -math.cos(phi))
            want = planar_disturbance_to_3d(s.disturbance.at(ti), phi, 1.5)
            np.testing.assert_allclose(s.disturbance3(ti, x3, 1.5), want, atol=1e-15)


def test_a_waypoint_step_in_3d_holds_each_waypoint_at_zero_velocity() -> None:
    s = load_scenario("step_3d")
    p, v = s.reference3(np.array([0.0, 0.5, 1.0 - 1e-9, 1.0, 3.0, 1e3]))
    np.testing.assert_array_equal(
        p, [[0, 0, 0], [0, 0, 0], [0, 0, 0], [2, -2, 0], [2, -2, 0], [2, -2, 0]]
    )  # 2 m North and 2 m East: the model's y is West
    assert np.all(v == 0.0)
    assert s.reference_at(3.0) == (2.0, 0.0)  # the x-z projection
    assert s.metric_window == MetricWindow(1.0, 6.0)


def test_the_lemniscate_velocity_is_the_derivative_of_its_position() -> None:
    """Central differences of the position equal the analytic velocity to O(h^2): the error
    is a^(3) h^2 / 6 with |a^(3)| <= a w^3 (1 + 4) per axis, w = 2 pi / 15 s."""
    s = load_scenario("figure8")
    assert s.trajectory is not None
    t = np.linspace(0.0, 30.0, 997)
    _, v = s.reference3(t)
    w = 2.0 * math.pi / 15.0
    for h in (1e-2, 1e-3):
        p_plus, _ = s.reference3(t + h)
        p_minus, _ = s.reference3(t - h)
        fd = (p_plus - p_minus) / (2.0 * h)
        bound = 3.0 * w**3 * 5.0 * h * h / 6.0
        assert np.max(np.abs(fd - v)) <= bound
    p, _ = s.reference3(t)
    assert np.max(np.abs(p[:, 0])) == pytest.approx(3.0, abs=1e-3)  # half-width along North
    assert np.max(np.abs(p[:, 1])) == pytest.approx(1.5, abs=1e-3)
    assert np.all(p[:, 2] == 0.0)  # constant height
    p15, _ = s.reference3(np.array([0.0, 15.0]))
    np.testing.assert_allclose(p15[0], p15[1], atol=1e-12)  # one lap per period


def test_the_figure8_starts_on_the_curve_with_its_velocity_and_the_load_hanging() -> None:
    s = load_scenario("figure8")
    p0, v0 = s.reference3(np.zeros(1))
    x = s.initial_state3
    np.testing.assert_array_equal(x[S3.X : S3.Z + 1], p0[0])
    np.testing.assert_array_equal(x[S3.VX : S3.VZ + 1], v0[0])
    assert np.linalg.norm(v0[0]) > 1.0  # moving: a w sqrt(2) = 1.78 m/s
    np.testing.assert_array_equal(x[S3.QX :], [0, 0, -1, 0, 0, 0])
    assert s.metric_window == MetricWindow(15.0, 45.0)  # the second and third laps


def test_the_lemniscate_axis_is_a_compass_bearing() -> None:
    data = _scenario(trajectory={"kind": "lemniscate", "half_width_m": 2.0, "period_s": 8.0,
                                 "axis_deg": 90.0, "z_m": 1.0})  # fmt: skip
    del data["reference"]
    s = scenario_from_dict(data)
    p, _ = s.reference3(np.array([2.0]))  # a quarter lap: the tip of the long axis
    np.testing.assert_allclose(p[0], [0.0, -2.0, 1.0], atol=1e-12)  # East is -y


def test_damping_3d_starts_in_an_elliptical_swing_toward_the_north_east() -> None:
    s = load_scenario("damping_3d")
    x = s.initial_state3
    q, qd = x[S3.QX : S3.QZ + 1], x[S3.QDX : S3.QDZ + 1]
    assert math.degrees(swing_magnitude_rad(q)) == pytest.approx(60.0, abs=1e-12)
    assert math.degrees(swing_azimuth_rad(q)) == pytest.approx(-45.0, abs=1e-12)  # NE
    assert q @ qd == pytest.approx(0.0, abs=1e-15)
    # the sideways rate is across the vertical plane of the swing: elliptical, not planar
    normal = np.cross(q, [0.0, 0.0, 1.0])
    assert abs(qd @ normal) / np.linalg.norm(normal) == pytest.approx(math.radians(40.0))
    np.testing.assert_array_equal(x[: S3.VZ + 1], np.zeros(6))
    assert s.initial_state[S.PHI] == pytest.approx(math.atan2(q[0], -q[2]))  # x-z projection


def test_wind_from_a_compass_direction_pushes_toward_where_it_blows() -> None:
    """Wind from the East (90 deg) pushes West, +y; from the South-West (225 deg) pushes
    North-East; a gust without its own direction takes the steady wind's."""
    s = scenario_from_dict(_scenario(disturbance={
        "wind_from_deg": 90.0, "wind_force_n": 2.0, "wind_load_force_n": 0.5,
        "gust": [{"start_s": 1.0, "duration_s": 2.0, "wind_force_n": 1.0}],
    }))  # fmt: skip
    assert s.is_3d
    np.testing.assert_allclose(s.disturbance3(0.0, state3()), [0, 2, 0, 0, 0.5, 0], atol=1e-15)
    np.testing.assert_allclose(s.disturbance3(2.0, state3()), [0, 3, 0, 0, 0.5, 0], atol=1e-15)
    sw = scenario_from_dict(_scenario(disturbance={"wind_from_deg": 225.0, "wind_force_n": 1.0}))
    r = math.sqrt(0.5)
    np.testing.assert_allclose(sw.disturbance3(0.0, state3()), [r, -r, 0, 0, 0, 0], atol=1e-15)
    w3 = load_scenario("wind_3d")
    f = w3.disturbance3(0.0, w3.initial_state3)  # steady: 3 N from 110 deg
    b = math.radians(110.0 + 180.0)
    np.testing.assert_allclose(f[:3], [3 * math.cos(b), -3 * math.sin(b), 0.0], atol=1e-12)
    assert w3.yaw_rad == pytest.approx(-math.radians(45.0))  # compass 45 deg: model -45 deg


def test_the_torque_is_a_load_force_across_the_cable_out_of_the_plane_too() -> None:
    s = scenario_from_dict(_scenario(disturbance={"tphi_n_m": 0.3}))
    assert not s.is_3d and s.disturbance3_uses_state
    q = cable_from_swing(0.7, 2.0)
    f = s.disturbance3(0.0, state3(q=q), 1.5)[3:6]
    assert f @ q == pytest.approx(0.0, abs=1e-15)  # across the cable
    torque = 1.5 * np.cross(q, f)
    tau = np.array([0.0, -0.3, 0.0])
    np.testing.assert_allclose(torque, tau - (tau @ q) * q, atol=1e-15)  # tau's part across q
    assert not load_scenario("wind_3d").disturbance3_uses_state


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"initial_state": {"swing_dg": 3.0}}, r"unknown key\(s\) 'swing_dg'.*allowed keys"),
        ({"initial_state": {"phi_deg": 3.0, "swing_deg": 3.0}}, "not both"),
        ({"initial_state": {"swing_deg": 190.0}}, r"swing_deg = 190.0 is out of range"),
        ({"yaw_deg": "north"}, "yaw_deg: expected a number"),
        ({"disturbance": {"wind_force_n": 1.0}}, "need wind_from_deg"),
        ({"disturbance": {"wind_force_n": -1.0, "wind_from_deg": 0.0}}, "out of range"),
        ({"disturbance": {"gust": [{"start_s": 1.0, "fy_n": 1.0}]}}, "missing.*duration_s"),
        ({"disturbance": {"wind_to_deg": 1.0}}, r"unknown key\(s\) 'wind_to_deg'"),
        ({"reference": [{"t_s": 0.0, "x_m": 0.0, "z_m": 0.0, "e_m": 1.0}]}, "'e_m'"),
        ({"trajectory": {"kind": "lemniscate", "half_width_m": 1.0, "period_s": 5.0}},
         "either"),
        ({"initial_state": []}, "expected a table"),
    ],
)  # fmt: skip
def test_bad_3d_keys_are_config_errors_naming_the_key(tables: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        scenario_from_dict(_scenario(**tables))


def test_bad_trajectory_tables_are_config_errors() -> None:
    def traj(**t: Any) -> dict[str, Any]:
        d = _scenario(trajectory=t)
        del d["reference"]
        return d

    with pytest.raises(ConfigError, match="kind = 'circle': unknown; choose one of lemniscate"):
        scenario_from_dict(traj(kind="circle", half_width_m=1.0, period_s=5.0))
    with pytest.raises(ConfigError, match=r"missing required key\(s\) period_s"):
        scenario_from_dict(traj(kind="lemniscate", half_width_m=1.0))
    with pytest.raises(ConfigError, match="vehicle starts on it"):
        scenario_from_dict(
            {**traj(kind="lemniscate", half_width_m=1.0, period_s=5.0),
             "initial_state": {"x_m": 1.0}}
        )  # fmt: skip
    with pytest.raises(ConfigError, match=r"missing required key.*reference"):
        scenario_from_dict({"name": "t", "duration_s": 1.0})


# --- 3-D metrics and the summary -------------------------------------------------------------
def _planar_flight() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A made-up planar trajectory (a decaying swing while the vehicle wanders)."""
    t = np.arange(0.0, 8.0, 0.02)
    xs = np.zeros((t.size, 6))
    xs[:, S.X] = 0.3 * np.sin(0.9 * t)
    xs[:, S.Z] = 0.05 * np.cos(t)
    xs[:, S.PHI] = math.radians(60.0) * np.exp(-0.5 * t) * np.cos(2.86 * t)
    xs[:, S.OMEGA] = np.gradient(xs[:, S.PHI], t)
    return t, xs, 0.1 * np.sin(t)


def test_3d_metrics_of_a_flight_in_the_plane_are_the_planar_metrics() -> None:
    t, xs, theta = _planar_flight()
    window = MetricWindow(0.0, 6.0)
    m2 = compute_metrics(t, xs, theta, np.full(t.size, 0.1), window)
    xs3 = np.array([planar_to_exact(x) for x in xs])
    p_ref = np.column_stack([np.full(t.size, 0.1), np.zeros(t.size), np.zeros(t.size)])
    m3 = compute_metrics3(t, xs3, theta, p_ref, window)
    for key, a in m2.as_dict().items():
        b = m3.as_dict()[key]
        assert (a is None and b is None) or b == pytest.approx(a, rel=1e-12, abs=1e-12), key
    assert m2.rms_xy_m == m2.rms_x_m and m2.swing_settle_s == m2.settle_5deg_s
    assert m2.max_swing_deg == pytest.approx(60.0, rel=1e-9)


def test_3d_metrics_see_the_swing_and_error_out_of_the_plane() -> None:
    """A conical swing of 10 deg and a 0.3 m offset West: the x-z projection sees no x error
    but rms_xy does, and the swing magnitude stays 10 deg (never settles under 5 deg)."""
    t = np.arange(0.0, 6.0, 0.02)
    xs3 = np.array(
        [state3(p_m=(0.0, 0.3, 0.0), q=cable_from_swing(math.radians(10.0), 2.0 * ti))
         for ti in t]
    )  # fmt: skip
    m = compute_metrics3(t, xs3, np.zeros(t.size), np.zeros((t.size, 3)), MetricWindow(0, 6))
    assert m.rms_x_m == 0.0 and m.rms_xy_m == pytest.approx(0.3)
    assert m.max_swing_deg == pytest.approx(10.0)
    assert m.swing_settle_s is None
