"""A known external force in the 3-D controllers (offset-free control, issue 12).

The force is `D3`: on the vehicle (fx, fy, fz) and on the load (flx, fly, flz) [N], model
frame at yaw 0 (the heading frame, like the state), held over the prediction. Where it comes
from (an estimator, a wind model) is the caller's business; the controllers take it through
`Controller3d.step(..., disturbance=d)`.

What changes with a force d that is known:
- the steady input: the thrust vector must balance the reference's thrust minus the force
  (`compensating_input3`), so the input cost is centred there rather than at hover (a plan
  priced against hover would trade a steady offset for a smaller tilt);
- the swing at rest: the load hangs along F_L - m g e_z (`hanging_angles_sx`), the swing
  reference of the OCP and the LQR's set-point;
- the prediction: the OCP's RK4 steps take d (`ocp3d`).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from slung_load_model import FloatArray
from slung_load_model.dynamics3d import thrust_direction_sx
from slung_load_model.layout3d import ND3, U3
from slung_load_model.params import Physics


def finite_disturbance3(d: object) -> FloatArray | None:
    """The disturbance as 6 floats, or None (no disturbance) if absent, of the wrong size or
    not finite: an estimator that has lost its way must not take the controller with it."""
    if d is None:
        return None
    try:
        dv = np.asarray(d, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if dv.size != ND3 or not np.all(np.isfinite(dv)):
        return None
    return dv


def hanging_angles_sx(load_force_n: ca.SX | ca.DM, physics: Physics) -> ca.SX:
    """(phi_x, phi_y) of the cable at rest under gravity and a steady force on the load: the
    load hangs along F_L - m g e_z (`layout3d`'s swing-angle map inverted). Exactly zero for
    F_L = 0 (the error terms then read as with a fixed zero reference). A massless load hangs
    straight."""
    m = physics.load_mass_kg
    if m <= 0.0:
        return ca.SX.zeros(2)
    pull = load_force_n - ca.DM([0.0, 0.0, m * physics.gravity_m_s2])
    q = pull / ca.norm_2(pull)
    return ca.vertcat(ca.atan2(q[0], -q[2]), ca.asin(q[1]))


@lru_cache(maxsize=8)
def _hanging_angles_fn(physics: Physics) -> ca.Function:
    f = ca.SX.sym("f", 3)
    return ca.Function("hanging_angles", [f], [hanging_angles_sx(f, physics)])


def hanging_angles3(load_force_n: FloatArray, physics: Physics) -> FloatArray:
    """`hanging_angles_sx` in numbers."""
    fn = _hanging_angles_fn(physics)
    return np.asarray(fn(np.asarray(load_force_n, dtype=float)), dtype=float).reshape(2)


_u = ca.SX.sym("u", 3)
_THRUST_FORCE = ca.Function(
    "thrust_force", [_u], [_u[U3.THRUST] * thrust_direction_sx(_u[U3.ROLL], _u[U3.THETA])]
)


def compensating_input3(u_ref: FloatArray, d: FloatArray) -> FloatArray:
    """[roll, theta, T] whose thrust force is u_ref's minus the total external force
    (vehicle + load): the input that holds the reference's state still against d.
    Thrust direction at yaw 0: (cos roll sin theta, -sin roll, cos roll cos theta)."""
    f = np.asarray(_THRUST_FORCE(np.asarray(u_ref, dtype=float)), dtype=float).ravel()
    f = f - np.asarray(d[:3], dtype=float) - np.asarray(d[3:], dtype=float)
    thrust = float(np.linalg.norm(f))
    roll = float(np.arcsin(np.clip(-f[1] / thrust, -1.0, 1.0))) if thrust > 0.0 else 0.0
    theta = float(np.arctan2(f[0], f[2]))
    return np.array([roll, theta, thrust])
