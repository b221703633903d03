"""Plant-only physics of the ground and of a line that can go slack.

The shared model (`slung_load_model`) is an airborne vehicle with the load on a taut cable; a
real flight starts and ends on the ground, where the load rests and the line hangs slack. The
plant adds three contact states on top of the model, kept here apart from it:

- LANDED: the vehicle rests on the ground (z = 0, at rest, level); nothing is integrated.
  It lifts off when the rotors' thrust exceeds its own weight (the load still rests).
- SLACK: the vehicle flies alone (mass M; `free_vehicle_model`), the load rests on the ground
  where it touched down. The line becomes taut when the vehicle is a line length away from the
  load while moving away from it: an inelastic jerk along the line (`taut_jerk`) conserves
  the momentum of vehicle + load along the line and removes their relative speed along it.
- TAUT: the shared exact model. The load touches down when it reaches the ground moving down
  (`touchdown`): it stops, the line goes slack, the vehicle flies on unchanged.

The vehicle's state keeps the model's layout [x, z, vx, vz, phi, omega]; in SLACK and LANDED
phi is the direction of the (slack) line to the load, omega 0.
"""

from __future__ import annotations

import math
from enum import StrEnum

import casadi as ca
import numpy as np

from slung_load_model import FloatArray
from slung_load_model.layout import ND, NU, NX
from slung_load_model.params import Physics

GROUND_Z_M = 0.0
LIFTOFF_MARGIN_N = 1e-6  # thrust above the vehicle's weight that lifts it


class Contact(StrEnum):
    LANDED = "landed"
    SLACK = "slack"
    TAUT = "taut"


def free_vehicle_model(physics: Physics) -> ca.Function:
    """f(x, u, d) of the vehicle alone (the line slack): phi and omega do not change."""
    x, u, d = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("d", ND)
    mass, g = physics.vehicle_mass_kg, physics.gravity_m_s2
    theta, thrust = u[0], u[1]
    ax = (thrust * ca.sin(theta) + d[0]) / mass
    az = (thrust * ca.cos(theta) - mass * g + d[1]) / mass
    xdot = ca.vertcat(x[2], x[3], ax, az, 0.0, 0.0)
    return ca.Function("f_free_vehicle", [x, u, d], [xdot], ["x", "u", "d"], ["xdot"])


def line_angle(vehicle_xz_m: tuple[float, float], load_xz_m: tuple[float, float]) -> float:
    """phi of the line from the vehicle to the load (0 = straight down, + = load toward +x)."""
    dx, dz = load_xz_m[0] - vehicle_xz_m[0], load_xz_m[1] - vehicle_xz_m[1]
    if abs(dx) < 1e-12 and abs(dz) < 1e-12:
        return 0.0
    return math.atan2(dx, -dz)


def line_distance(vehicle_xz_m: tuple[float, float], load_xz_m: tuple[float, float]) -> float:
    return math.hypot(load_xz_m[0] - vehicle_xz_m[0], load_xz_m[1] - vehicle_xz_m[1])


def becomes_taut(state: FloatArray, load_xz_m: tuple[float, float], cable_m: float) -> bool:
    """The vehicle is a line length from the resting load and moving away from it."""
    r = (float(state[0]), float(state[1]))
    if line_distance(r, load_xz_m) < cable_m:
        return False
    phi = line_angle(r, load_xz_m)
    e = (math.sin(phi), -math.cos(phi))  # unit vector from the vehicle to the load
    return float(state[2]) * e[0] + float(state[3]) * e[1] < 0.0


def taut_jerk(state: FloatArray, load_xz_m: tuple[float, float], physics: Physics) -> FloatArray:
    """The model state just after the line snaps taut on a load at rest (inelastic jerk).

    Impulse P along the line e (vehicle -> load): M v' = M v + P e, m u' = -P e, with no
    relative speed left along the line: P = -(v . e) M m / (M + m). The load's speed across the
    line is the vehicle's (the load was at rest), so omega = -(v . t) / l with t = de/dphi.
    The load is put exactly a line length away along the line (it was at most a step beyond).
    """
    big_m, small_m, cable = physics.vehicle_mass_kg, physics.load_mass_kg, physics.cable_length_m
    r = (float(state[0]), float(state[1]))
    phi = line_angle(r, load_xz_m)
    e = np.array([math.sin(phi), -math.cos(phi)])
    t = np.array([math.cos(phi), math.sin(phi)])
    v = np.array([float(state[2]), float(state[3])])
    impulse = -float(v @ e) * big_m * small_m / (big_m + small_m)
    v_after = v + impulse / big_m * e
    out = np.array(state, dtype=float)
    out[2], out[3] = v_after
    out[4] = phi
    out[5] = -float(v @ t) / cable
    return out


def load_position(state: FloatArray, cable_m: float) -> tuple[float, float]:
    phi = float(state[4])
    return float(state[0]) + cable_m * math.sin(phi), float(state[1]) - cable_m * math.cos(phi)


def touchdown(state: FloatArray, cable_m: float) -> bool:
    """The load (on the taut line) reaches the ground moving down."""
    _, z_load = load_position(state, cable_m)
    vz_load = float(state[3]) + cable_m * float(state[5]) * math.sin(float(state[4]))
    return z_load <= GROUND_Z_M and vz_load < 0.0


def on_ground(state: FloatArray) -> bool:
    """The vehicle reaches the ground moving down."""
    return float(state[1]) <= GROUND_Z_M and float(state[3]) <= 0.0


def rest_on_ground(state: FloatArray, load_xz_m: tuple[float, float]) -> FloatArray:
    """The vehicle at rest on the ground, the slack line pointing to the resting load."""
    out = np.array(state, dtype=float)
    out[1] = GROUND_Z_M
    out[2] = out[3] = 0.0
    out[4] = line_angle((float(out[0]), GROUND_Z_M), load_xz_m)
    out[5] = 0.0
    return out
