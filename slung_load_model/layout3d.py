"""State, input and disturbance layout of the 3-D model, and its frame (docs/model.md §5).

Model frame (3-D): right-handed **x North, y West, z up** (NWU), gravity -g e_z. The planar
model is its x-z plane (y = 0): a planar position (x, z) reads unchanged.

The cable direction is the unit vector q from the vehicle to the load (the load sits at
r + l q; hanging straight down is q = (0, 0, -1)). The plant integrates q and its rate
directly (`S3`), which has no singular configuration. The prediction models of the
controllers use two swing angles instead (`P3`):

    q(phi_x, phi_y) = (sin phi_x cos phi_y,  sin phi_y,  -cos phi_x cos phi_y)

phi_x swings the load toward +x (North) in the x-z plane exactly as the planar phi does, and
phi_y toward +y (West). The map is singular only where cos phi_y = 0 (the cable along +/-y),
so it covers every configuration with |phi_y| < 90 deg, the whole x-z plane included; the
controllers are meant for swings well inside that (docs/model.md §5.4).

Inputs: roll (FRD = FLU roll, + = right side down, tilting the thrust toward -y = East),
theta (the planar model's pitch, + = nose down, tilting the thrust toward +x; = -FRD pitch) and
the collective thrust T. With the heading held at yaw 0 (nose North) the thrust force is
T (cos roll sin theta, -sin roll, cos roll cos theta) (`thrust_direction`).

Disturbances: a force on the vehicle (fx, fy, fz) and a force on the load (flx, fly, flz) [N].
The planar torque on the load about the pivot, T_phi, is a load force T_phi / l across the
cable (`planar_disturbance_to_3d`).
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from .layout import FloatArray, S


class S3(IntEnum):
    """The exact 3-D state: position, velocity, cable direction q (unit) and its rate."""

    X = 0
    Y = 1
    Z = 2
    VX = 3
    VY = 4
    VZ = 5
    QX = 6
    QY = 7
    QZ = 8
    QDX = 9
    QDY = 10
    QDZ = 11


class P3(IntEnum):
    """The controllers' 3-D prediction state: position, velocity, two swing angles, rates."""

    X = 0
    Y = 1
    Z = 2
    VX = 3
    VY = 4
    VZ = 5
    PHI_X = 6
    PHI_Y = 7
    OMEGA_X = 8
    OMEGA_Y = 9


class U3(IntEnum):
    """The 3-D input: roll, pitch (theta, + = nose down) and collective thrust."""

    ROLL = 0
    THETA = 1
    THRUST = 2


class D3(IntEnum):
    """Forces on the vehicle and on the load [N], model frame."""

    FX = 0
    FY = 1
    FZ = 2
    FLX = 3
    FLY = 4
    FLZ = 5


NX3 = len(S3)
NP3 = len(P3)
NU3 = len(U3)
ND3 = len(D3)
STATE3_NAMES = (
    "x_m",
    "y_m",
    "z_m",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "qx",
    "qy",
    "qz",
    "qdx_1_s",
    "qdy_1_s",
    "qdz_1_s",
)
PREDICTION3_NAMES = (
    "x_m",
    "y_m",
    "z_m",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "phi_x_rad",
    "phi_y_rad",
    "omega_x_rad_s",
    "omega_y_rad_s",
)
INPUT3_NAMES = ("roll_rad", "theta_rad", "thrust_n")
DISTURBANCE3_NAMES = ("fx_n", "fy_n", "fz_n", "flx_n", "fly_n", "flz_n")

HANGING = np.array([0.0, 0.0, -1.0])


def thrust_direction(roll_rad: float, theta_rad: float) -> FloatArray:
    """Unit thrust direction for a roll and a model pitch at yaw 0 (nose North)."""
    cr = math.cos(roll_rad)
    return np.array([cr * math.sin(theta_rad), -math.sin(roll_rad), cr * math.cos(theta_rad)])


def cable_direction(phi_x_rad: float, phi_y_rad: float) -> FloatArray:
    """q of two swing angles (see the module docstring)."""
    cy = math.cos(phi_y_rad)
    return np.array([math.sin(phi_x_rad) * cy, math.sin(phi_y_rad), -math.cos(phi_x_rad) * cy])


def cable_from_swing(magnitude_rad: float, azimuth_rad: float) -> FloatArray:
    """q of a swing of `magnitude` from hanging toward the horizontal direction `azimuth`
    (measured from +x toward +y, i.e. from North toward West)."""
    s = math.sin(magnitude_rad)
    return np.array(
        [s * math.cos(azimuth_rad), s * math.sin(azimuth_rad), -math.cos(magnitude_rad)]
    )


def swing_magnitude_rad(q: FloatArray) -> float:
    """Angle between the cable and the downward vertical [rad], 0 = hanging."""
    qz = float(np.clip(-q[2] / max(float(np.linalg.norm(q)), 1e-300), -1.0, 1.0))
    return math.acos(qz)


def swing_azimuth_rad(q: FloatArray) -> float:
    """Horizontal direction of the load from the vehicle (from +x toward +y) [rad]."""
    return math.atan2(float(q[1]), float(q[0]))


def state3(
    p_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    v_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    q: FloatArray | tuple[float, float, float] = (0.0, 0.0, -1.0),
    qdot_1_s: FloatArray | tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> FloatArray:
    """An exact 3-D state. q is normalised and q_dot made tangent (q . q_dot = 0)."""
    qv = np.asarray(q, dtype=float)
    qv = qv / np.linalg.norm(qv)
    qd = np.asarray(qdot_1_s, dtype=float)
    qd = qd - float(qv @ qd) * qv
    return np.concatenate([np.asarray(p_m, float), np.asarray(v_m_s, float), qv, qd])


def angles_to_exact(x: FloatArray) -> FloatArray:
    """A prediction state (`P3`) as the exact state (`S3`)."""
    px, py, ox, oy = x[P3.PHI_X], x[P3.PHI_Y], x[P3.OMEGA_X], x[P3.OMEGA_Y]
    q = cable_direction(px, py)
    dqx = np.array([math.cos(px) * math.cos(py), 0.0, math.sin(px) * math.cos(py)])  # d q / d phi_x
    dqy = np.array([-math.sin(px) * math.sin(py), math.cos(py), math.cos(px) * math.sin(py)])
    return np.concatenate([x[:6], q, dqx * ox + dqy * oy])


def exact_to_angles(x: FloatArray) -> FloatArray:
    """An exact state (`S3`) as the prediction state (`P3`); valid while |phi_y| < 90 deg."""
    q = np.asarray(x[S3.QX : S3.QZ + 1], dtype=float)
    q = q / np.linalg.norm(q)
    qd = np.asarray(x[S3.QDX : S3.QDZ + 1], dtype=float)
    py = math.asin(float(np.clip(q[1], -1.0, 1.0)))
    px = math.atan2(float(q[0]), float(-q[2]))
    cy, sy = math.cos(py), math.sin(py)
    dqx = np.array([math.cos(px) * cy, 0.0, math.sin(px) * cy])
    dqy = np.array([-math.sin(px) * sy, cy, math.cos(px) * sy])
    # J^T J = diag(cos^2 phi_y, 1): the two tangent vectors are orthogonal
    ox = float(dqx @ qd) / max(cy * cy, 1e-12)
    oy = float(dqy @ qd)
    return np.concatenate([np.asarray(x[:6], dtype=float), [px, py, ox, oy]])


def planar_to_exact(x: FloatArray) -> FloatArray:
    """A planar state [x, z, vx, vz, phi, omega] as the exact 3-D state in the plane y = 0."""
    phi, om = float(x[S.PHI]), float(x[S.OMEGA])
    return np.array(
        [
            x[S.X],
            0.0,
            x[S.Z],
            x[S.VX],
            0.0,
            x[S.VZ],
            math.sin(phi),
            0.0,
            -math.cos(phi),
            om * math.cos(phi),
            0.0,
            om * math.sin(phi),
        ]
    )


def planar_to_angles(x: FloatArray) -> FloatArray:
    """A planar state as the 3-D prediction state in the plane y = 0."""
    return np.array([x[S.X], 0.0, x[S.Z], x[S.VX], 0.0, x[S.VZ], x[S.PHI], 0.0, x[S.OMEGA], 0.0])


def planar_disturbance_to_3d(d: FloatArray, phi_rad: float, cable_m: float) -> FloatArray:
    """Planar [Fx, Fz, T_phi] as 3-D forces: T_phi is a load force T_phi / l across the cable
    in the direction phi grows, e_t = (cos phi, 0, sin phi)."""
    f_across = float(d[2]) / cable_m
    return np.array(
        [d[0], 0.0, d[1], f_across * math.cos(phi_rad), 0.0, f_across * math.sin(phi_rad)]
    )
