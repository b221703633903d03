"""Plant-only physics of the ground and of a slack line, in 3-D (the planar rules of
`plant_sim.contact`, with the cable a direction on the sphere instead of an angle).

Three contact states on top of the shared exact 3-D model (`slung_load_model.dynamics3d`):

- LANDED: the vehicle rests on the ground (z = 0, at rest, level, its heading kept); nothing
  is integrated. It lifts off when the rotors' thrust exceeds its own weight (the load
  still rests).
- SLACK: the vehicle flies alone (mass M: the exact model with a massless load, whose thrust
  and forces on the body then give M r_ddot = F_b - M g e_z), the load rests on the ground
  where it touched down. The line becomes taut when the vehicle is a line length from the
  load and moving away from it: an inelastic jerk along the line (`taut_jerk3`) conserves
  the momentum of vehicle + load along the line and leaves no relative speed along it.
- TAUT: the shared exact model. The load touches down when it reaches the ground moving
  down (`touchdown3`): it stops, the line goes slack, the vehicle flies on unchanged.

States are `layout3d.S3` [position, velocity, q, q_dot] (model frame x North, y West, z up);
in SLACK and LANDED q is the direction of the (slack) line to the resting load, q_dot 0.
"""

from __future__ import annotations

import math

import numpy as np

from slung_load_model import FloatArray
from slung_load_model.layout3d import HANGING, S3
from slung_load_model.params import Physics

from .contact import GROUND_Z_M

_P = slice(S3.X, S3.Z + 1)
_V = slice(S3.VX, S3.VZ + 1)
_Q = slice(S3.QX, S3.QZ + 1)
_QD = slice(S3.QDX, S3.QDZ + 1)
_COINCIDENT_M = 1e-12


def load_position3(state: FloatArray, cable_m: float) -> FloatArray:
    """Where the load is on a taut line: r + l q."""
    return np.asarray(state[_P], dtype=float) + cable_m * np.asarray(state[_Q], dtype=float)


def load_velocity3(state: FloatArray, cable_m: float) -> FloatArray:
    return np.asarray(state[_V], dtype=float) + cable_m * np.asarray(state[_QD], dtype=float)


def line_direction3(vehicle_m: FloatArray, load_m: FloatArray) -> FloatArray:
    """Unit vector from the vehicle to the load (straight down when they coincide)."""
    d = np.asarray(load_m, dtype=float) - np.asarray(vehicle_m, dtype=float)
    n = float(np.linalg.norm(d))
    return HANGING.copy() if n < _COINCIDENT_M else d / n


def line_distance3(vehicle_m: FloatArray, load_m: FloatArray) -> float:
    return float(np.linalg.norm(np.asarray(load_m, dtype=float) - np.asarray(vehicle_m, float)))


def touchdown3(state: FloatArray, cable_m: float) -> bool:
    """The load (on the taut line) reaches the ground moving down."""
    return bool(
        load_position3(state, cable_m)[2] <= GROUND_Z_M and load_velocity3(state, cable_m)[2] < 0.0
    )


def on_ground3(state: FloatArray) -> bool:
    """The vehicle reaches the ground moving down."""
    return float(state[S3.Z]) <= GROUND_Z_M and float(state[S3.VZ]) <= 0.0


def becomes_taut3(state: FloatArray, load_m: FloatArray, cable_m: float) -> bool:
    """The vehicle is a line length from the resting load and moving away from it."""
    r = np.asarray(state[_P], dtype=float)
    if line_distance3(r, load_m) < cable_m:
        return False
    e = line_direction3(r, load_m)
    return float(np.asarray(state[_V], dtype=float) @ e) < 0.0


def slack_state3(state: FloatArray, load_m: FloatArray) -> FloatArray:
    """The state with the slack line pointing at the resting load (q_dot 0)."""
    out = np.array(state, dtype=float)
    out[_Q] = line_direction3(out[_P], load_m)
    out[_QD] = 0.0
    return out


def rest_on_ground3(state: FloatArray, load_m: FloatArray) -> FloatArray:
    """The vehicle at rest on the ground, the slack line pointing to the resting load."""
    out = np.array(state, dtype=float)
    out[S3.Z] = GROUND_Z_M
    out[_V] = 0.0
    return slack_state3(out, load_m)


def taut_jerk3(state: FloatArray, load_m: FloatArray, physics: Physics) -> FloatArray:
    """The state just after the line snaps taut on a load at rest (inelastic jerk).

    Impulse P along the line e (vehicle -> load): M v' = M v + P e, m u' = -P e (u = 0 before),
    with no relative speed left along the line: P = -(v . e) M m / (M + m). Across the line the
    load keeps its rest, so its velocity relative to the vehicle is -v_perp and
    q_dot = -(v - (v . e) e) / l. The load is put exactly a line length away along e.
    """
    big_m, small_m, cable = physics.vehicle_mass_kg, physics.load_mass_kg, physics.cable_length_m
    r = np.asarray(state[_P], dtype=float)
    v = np.asarray(state[_V], dtype=float)
    e = line_direction3(r, load_m)
    along = float(v @ e)
    impulse = -along * big_m * small_m / (big_m + small_m)
    out = np.array(state, dtype=float)
    out[_V] = v + impulse / big_m * e
    out[_Q] = e
    out[_QD] = -(v - along * e) / cable
    return out


def level_heading_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """[w, x, y, z] of a level body (FLU in NWU) at model yaw `yaw_rad`."""
    half = 0.5 * yaw_rad
    return math.cos(half), 0.0, 0.0, math.sin(half)
