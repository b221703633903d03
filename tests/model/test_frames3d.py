"""The 3-D frame conversions (docs/conventions.md): NWU model <-> NED wire, and attitudes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slung_load_model.frames import (
    attitude3_to_quaternion,
    euler_to_quaternion,
    model3_to_ned,
    ned_to_model3,
    quaternion_to_attitude3,
    rotate_about_z,
    theta_to_quaternion,
)
from slung_load_model.layout3d import thrust_direction


def rotation_ned_to_frd(q: tuple[float, ...]) -> np.ndarray:
    """The matrix of a [w, x, y, z] quaternion (body axes expressed in NED as its columns)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_positions_round_trip_and_map_the_axes() -> None:
    ned = model3_to_ned(1.0, 2.0, 3.0)
    assert (ned.north_m, ned.east_m, ned.down_m) == (1.0, -2.0, -3.0)  # y West, z up
    assert ned_to_model3(ned.north_m, ned.east_m, ned.down_m) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    ("roll_deg", "theta_deg"), [(0.0, 0.0), (10.0, 0.0), (0.0, 20.0), (-15.0, 25.0), (30.0, -40.0)]
)
def test_the_thrust_direction_of_the_quaternion_is_the_models(
    roll_deg: float, theta_deg: float
) -> None:
    """The body's up axis (-z FRD) of the wire quaternion, mapped to the model frame, is the
    model's thrust direction R_y(theta) R_x(roll) e_z at yaw 0."""
    roll, theta = math.radians(roll_deg), math.radians(theta_deg)
    r = rotation_ned_to_frd(attitude3_to_quaternion(roll, theta, 0.0))
    up_ned = -r[:, 2]
    up_model = np.array(ned_to_model3(*up_ned))
    np.testing.assert_allclose(up_model, thrust_direction(roll, theta), atol=1e-12)


def test_positive_roll_tilts_the_thrust_east_and_positive_theta_north() -> None:
    east = model3_to_ned(*thrust_direction(math.radians(10), 0.0)).east_m
    north = model3_to_ned(*thrust_direction(0.0, math.radians(10))).north_m
    assert east > 0 and north > 0


def test_attitudes_round_trip_and_the_planar_case_is_unchanged() -> None:
    for roll, theta, yaw in ((0.1, -0.2, 0.3), (-0.5, 0.4, -2.0), (0.0, 0.3, 0.0)):
        back = quaternion_to_attitude3(attitude3_to_quaternion(roll, theta, yaw))
        np.testing.assert_allclose(back, (roll, theta, yaw), atol=1e-12)
    assert attitude3_to_quaternion(0.0, 0.3, 0.0) == pytest.approx(theta_to_quaternion(0.3))
    assert attitude3_to_quaternion(0.2, 0.0, 0.0) == pytest.approx(euler_to_quaternion(0.2, 0, 0))


def test_a_heading_rotates_the_thrust_about_the_vertical() -> None:
    """At NED yaw psi the thrust direction is the yaw-0 one turned by -psi about model +z."""
    roll, theta, yaw_ned = 0.2, 0.3, 0.7
    r = rotation_ned_to_frd(attitude3_to_quaternion(roll, theta, yaw_ned))
    up_model = np.array(ned_to_model3(*(-r[:, 2])))
    expected = rotate_about_z(thrust_direction(roll, theta), -yaw_ned)
    np.testing.assert_allclose(up_model, expected, atol=1e-12)
