"""Every frame conversion between the planar model frame and MAVLink's NED / FRD.

Model frame: x forward = North, z UP; theta > 0 tilts thrust toward +x (= nose DOWN);
phi > 0 = load displaced toward +x (North). MAVLink: local NED (z DOWN), body FRD, pitch
positive nose UP. So, in the vertical North-Down plane with yaw = 0:

    north_m = x_m          down_m = -z_m          pitch_frd_rad = -theta_rad
    vn_m_s  = vx_m_s       vd_m_s = -vz_m_s       load phi on the wire = phi_rad

Quaternions are [w, x, y, z] (Hamilton, scalar first), rotating local NED into body FRD, as in
SET_ATTITUDE_TARGET and ATTITUDE_QUATERNION.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Ned:
    north_m: float
    east_m: float
    down_m: float


def model_to_ned(x_m: float, z_m: float) -> Ned:
    return Ned(north_m=x_m, east_m=0.0, down_m=-z_m)


def ned_to_model(north_m: float, down_m: float) -> tuple[float, float]:
    """(x_m, z_m) of a NED position (east is outside the model plane and is dropped)."""
    return north_m, -down_m


def velocity_model_to_ned(vx_m_s: float, vz_m_s: float) -> Ned:
    return Ned(north_m=vx_m_s, east_m=0.0, down_m=-vz_m_s)


def velocity_ned_to_model(vn_m_s: float, vd_m_s: float) -> tuple[float, float]:
    return vn_m_s, -vd_m_s


def theta_to_pitch_frd(theta_rad: float) -> float:
    return -theta_rad


def pitch_frd_to_theta(pitch_rad: float) -> float:
    return -pitch_rad


def euler_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, ...]:
    """[w, x, y, z] of the ZYX (yaw, pitch, roll) rotation NED -> FRD."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a [w, x, y, z] quaternion (need not be exactly unit)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def theta_to_quaternion(theta_rad: float) -> tuple[float, ...]:
    """Attitude quaternion for a model pitch theta, wings level, yaw North."""
    return euler_to_quaternion(0.0, theta_to_pitch_frd(theta_rad), 0.0)


def quaternion_to_theta(q: Sequence[float]) -> float:
    return pitch_frd_to_theta(quaternion_to_euler(q)[1])


def quaternion_norm(q: Sequence[float]) -> float:
    return math.sqrt(sum(c * c for c in q))


# -- the 3-D scene (Foxglove): world frame NWU, x North, y West, z up -------------------------
# The model's plane is y = 0: model x (North) is world x, model z (up) is world z. The body
# frame is FLU; model pitch theta (+ = nose down) is a rotation by +theta about the body y axis.
Vec3 = tuple[float, float, float]
QuatXYZW = tuple[float, float, float, float]


def model_to_world(x_m: float, z_m: float) -> Vec3:
    """A model-frame position (x North, z up) in the 3-D world frame (NWU)."""
    return (x_m, 0.0, z_m)


def pitch_quaternion(theta_rad: float) -> QuatXYZW:
    """Orientation of the FLU body in the NWU world for model pitch theta (+ = nose down), yaw
    North, wings level: a rotation by theta about +y, as (x, y, z, w) (Foxglove's order)."""
    half = 0.5 * theta_rad
    return (0.0, math.sin(half), 0.0, math.cos(half))


def model3_to_world(x_m: float, y_m: float, z_m: float) -> Vec3:
    """A 3-D model position (x North, y West, z up) in the scene's world frame: the same NWU
    axes, so it reads unchanged."""
    return (x_m, y_m, z_m)


def attitude3_world_quaternion(roll_rad: float, theta_rad: float, yaw_rad: float) -> QuatXYZW:
    """Orientation of the FLU body in the NWU world for a 3-D attitude, R = R_z(yaw)
    R_y(theta) R_x(roll) (roll + = right side down, theta + = nose down, yaw the model yaw,
    North toward West), as (x, y, z, w). At roll = yaw = 0 it is `pitch_quaternion(theta)`."""
    w, x, y, z = euler_to_quaternion(roll_rad, theta_rad, yaw_rad)  # the same ZYX product
    return (x, y, z, w)


def load_on_line(x_m: float, z_m: float, phi_rad: float, cable_m: float) -> tuple[float, float]:
    """The load's (x, z) at the end of a taut line: r + l (sin phi, -cos phi)."""
    return x_m + cable_m * math.sin(phi_rad), z_m - cable_m * math.cos(phi_rad)


# -- the 3-D model frame (NWU: x North, y West, z up; slung_load_model/layout3d.py) ------------
# NED is NWU turned half a turn about North: east = -y, down = -z. The same turn maps body FLU
# to FRD, so roll is unchanged and pitch and yaw change sign: the model's theta (+ = nose down)
# is -pitch_frd, and a model yaw (from North toward West) is -yaw_ned.
def model3_to_ned(x_m: float, y_m: float, z_m: float) -> Ned:
    """A 3-D model position (or velocity, or cable direction) in NED."""
    return Ned(north_m=x_m, east_m=-y_m, down_m=-z_m)


def ned_to_model3(north_m: float, east_m: float, down_m: float) -> Vec3:
    """A NED position (or velocity, or direction) in the 3-D model frame."""
    return (north_m, -east_m, -down_m)


def attitude3_to_quaternion(
    roll_rad: float, theta_rad: float, yaw_ned_rad: float
) -> tuple[float, ...]:
    """[w, x, y, z] (NED -> FRD) of a model roll and pitch theta at heading `yaw_ned_rad`
    (NED yaw: from North toward East)."""
    return euler_to_quaternion(roll_rad, theta_to_pitch_frd(theta_rad), yaw_ned_rad)


def quaternion_to_attitude3(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, theta, yaw_ned) [rad] of a [w, x, y, z] NED -> FRD quaternion."""
    roll, pitch, yaw = quaternion_to_euler(q)
    return roll, pitch_frd_to_theta(pitch), yaw


def yaw_model_to_ned(yaw_rad: float) -> float:
    """NED yaw (from North toward East) of a model yaw (from North toward West). Written
    0 - yaw so that a zero yaw stays +0.0 on the wire."""
    return 0.0 - yaw_rad


def yaw_ned_to_model(yaw_ned_rad: float) -> float:
    """Model yaw (from North toward West) of a NED yaw (from North toward East)."""
    return 0.0 - yaw_ned_rad


def rotate_about_z(v: Sequence[float], angle_rad: float) -> Vec3:
    """v turned by `angle_rad` about +z (counter-clockwise seen from above: North toward West
    in the model frame)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], float(v[2]))


def planar_tilt_to_quaternion(theta_rad: float, yaw_ned_rad: float) -> tuple[float, ...]:
    """[w, x, y, z] (NED -> FRD) tilting the thrust toward North by the planar theta while the
    nose points at NED yaw `yaw_ned_rad`: the thrust direction is the same at every heading
    (at yaw 0 this is `theta_to_quaternion`). Body z (down) = (-sin theta, 0, cos theta) in
    NED, seen in the yaw-turned frame: roll = asin(-sin yaw sin theta), pitch =
    atan2(-cos yaw sin theta, cos theta)."""
    s_t, c_t = math.sin(theta_rad), math.cos(theta_rad)
    roll = math.asin(max(-1.0, min(1.0, -math.sin(yaw_ned_rad) * s_t)))
    pitch = math.atan2(-math.cos(yaw_ned_rad) * s_t, c_t)
    return euler_to_quaternion(roll, pitch, yaw_ned_rad)


def compass_to_model_rad(bearing_deg: float) -> float:
    """A compass-style angle (NED yaw or bearing: from North toward East) [deg] as a model
    angle (from North toward West) [rad]: its negative."""
    return 0.0 - math.radians(bearing_deg)  # 0.0 - : no negative zero


def bearing_to_model3(bearing_deg: float) -> Vec3:
    """The horizontal unit vector toward a compass bearing [deg] (from North toward East) in
    the 3-D model frame (x North, y West)."""
    b = math.radians(bearing_deg)
    return (math.cos(b), -math.sin(b), 0.0)


def _body_flu_to_model3(roll_rad: float, theta_rad: float, yaw_rad: float) -> list[list[float]]:
    """Rotation matrix body FLU -> 3-D model frame (NWU): R_z(yaw) R_y(theta) R_x(roll), with
    the model yaw from North toward West (= -NED yaw) and theta + = nose down. Written out
    term by term in the product's order (the estimator calls it every cycle: the generator
    sums cost more than the arithmetic)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    # R_y(theta) R_x(roll) = [[ct, st sr, st cr], [0, cr, -sr], [-st, ct sr, ct cr]]
    a00, a01, a02 = ct, st * sr, st * cr
    a10, a11, a12 = 0.0, cr, -sr
    a20, a21, a22 = -st, ct * sr, ct * cr
    # R_z(yaw) = [[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]
    return [
        [
            0.0 + cy * a00 + -sy * a10 + 0.0 * a20,
            0.0 + cy * a01 + -sy * a11 + 0.0 * a21,
            0.0 + cy * a02 + -sy * a12 + 0.0 * a22,
        ],
        [
            0.0 + sy * a00 + cy * a10 + 0.0 * a20,
            0.0 + sy * a01 + cy * a11 + 0.0 * a21,
            0.0 + sy * a02 + cy * a12 + 0.0 * a22,
        ],
        [
            0.0 + 0.0 * a00 + 0.0 * a10 + 1.0 * a20,
            0.0 + 0.0 * a01 + 0.0 * a11 + 1.0 * a21,
            0.0 + 0.0 * a02 + 0.0 * a12 + 1.0 * a22,
        ],
    ]


def frd_to_model3(
    v_frd: Sequence[float], roll_rad: float, theta_rad: float, yaw_rad: float = 0.0
) -> Vec3:
    """A body-FRD vector (an IMU's specific force, HIGHRES_IMU xacc/yacc/zacc) in the 3-D model
    frame, for the attitude (roll, model theta, model yaw from North toward West)."""
    f0, f1, f2 = float(v_frd[0]), -float(v_frd[1]), -float(v_frd[2])  # FLU
    r0, r1, r2 = _body_flu_to_model3(roll_rad, theta_rad, yaw_rad)
    return (
        0.0 + r0[0] * f0 + r0[1] * f1 + r0[2] * f2,
        0.0 + r1[0] * f0 + r1[1] * f1 + r1[2] * f2,
        0.0 + r2[0] * f0 + r2[1] * f1 + r2[2] * f2,
    )


def model3_to_frd(
    v_model: Sequence[float], roll_rad: float, theta_rad: float, yaw_rad: float = 0.0
) -> Vec3:
    """The inverse of `frd_to_model3`: a model-frame vector in body FRD."""
    r = _body_flu_to_model3(roll_rad, theta_rad, yaw_rad)
    flu = [sum(r[j][i] * float(v_model[j]) for j in range(3)) for i in range(3)]
    return (flu[0], -flu[1], -flu[2])


def specific_force_frd_to_accel(
    f_frd_m_s2: Sequence[float],
    roll_rad: float,
    theta_rad: float,
    yaw_rad: float = 0.0,
    gravity_m_s2: float = 9.81,
) -> Vec3:
    """The vehicle's acceleration in the model frame (gravity removed) from an accelerometer's
    specific force in body FRD: a = R f - g e_z (at rest and level an IMU reads f = -g on its
    down axis)."""
    x, y, z = frd_to_model3(f_frd_m_s2, roll_rad, theta_rad, yaw_rad)
    return (x, y, z - gravity_m_s2)
