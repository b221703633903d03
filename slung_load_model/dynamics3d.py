"""The 3-D equations of motion, in CasADi symbolics (docs/model.md §5).

Frame, layouts and the swing-angle map: `layout3d`. Three variants, as in the plane:

- ``EXACT``: a point-mass vehicle and a point-mass load on a rigid cable of length l, the
  cable direction integrated as the unit vector q with its rate (state `S3`, 12 numbers):
  no configuration is singular. This is what the plant integrates. Its thrust enters as a
  force vector in the model frame (`Model3d.f_force`), so a plant with a rigid body and any
  yaw feeds it directly; `Model3d.f` takes (roll, theta, T) at yaw 0 like the controllers.
- ``SIMPLIFIED``: the NMPC's prediction model. Two swing angles (state `P3`, 10 numbers), the
  pendulum driven by the acceleration of its pivot, and the quasi-static cable force
  S = m (g cos(beta) + l |q_dot|^2) + q . F_L on the vehicle (beta: the swing from hanging;
  F_L the force on the load, whose pull along the cable the planar model, with its torque
  across the cable only, never has), as the planar `SIMPLIFIED` model (docs/model.md §1.5).
  At rest under steady forces it is in the exact model's equilibrium.
- ``NO_LOAD``: the load lumped into the vehicle (M + m), the swing angles decaying on their
  own, for the load-blind MPC.

Restricted to the plane y = 0 every variant is the planar model of the same kind
(tests/model/test_model3d_physics.py checks trajectories against `dynamics.build_model`).

The exact equations. With F_b the force on the vehicle (thrust plus external force), F_L the
force on the load (external force plus the swing damping -m alpha l q_dot, which acts across
the cable as in the plane) and S the cable tension:

    M r_ddot   = F_b - M g e_z + S q
    m r_L_ddot = F_L - m g e_z - S q,        r_L = r + l q
    S          = (m M l |q_dot|^2 + M q . F_L - m q . F_b) / (M + m)
    l q_ddot   = F_L / m - F_b / M - S q (M + m) / (m M)

S follows from the constraint q . q = 1 (so q . q_ddot = -|q_dot|^2), and with it the flow
keeps |q| = 1 and q . q_dot = 0 exactly; a numerical integrator keeps them to its own
accuracy, and `project_exact_state` restores them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dynamics import ModelKind
from .layout import FloatArray
from .layout3d import ND3, NP3, NU3, NX3, S3
from .params import Physics


@dataclass(frozen=True)
class Model3d:
    """A 3-D variant: `f(x, u, d) -> xdot` (u = [roll, theta, T], yaw 0) and `tension`.

    For ``EXACT``, `f_force(x, f_thrust, d)` and `tension_force(x, f_thrust, d)` take the
    thrust as a force vector [N] in the model frame instead (the plant's rigid body supplies
    it at any attitude and yaw).
    """

    kind: ModelKind
    physics: Physics
    f: ca.Function
    tension: ca.Function
    f_force: ca.Function | None = None
    tension_force: ca.Function | None = None

    @property
    def nx(self) -> int:
        return int(self.f.size1_in(0))

    def xdot(self, x: FloatArray, u: FloatArray, d: FloatArray | None = None) -> FloatArray:
        dd = np.zeros(ND3) if d is None else d
        return np.asarray(self.f(x, u, dd), dtype=float).reshape(self.nx)

    def tension_n(self, x: FloatArray, u: FloatArray, d: FloatArray | None = None) -> float:
        dd = np.zeros(ND3) if d is None else d
        return float(self.tension(x, u, dd))


def thrust_direction_sx(roll: ca.SX, theta: ca.SX) -> ca.SX:
    """Unit thrust direction at yaw 0: R_y(theta) R_x(roll) e_z in the NWU model frame."""
    return ca.vertcat(ca.cos(roll) * ca.sin(theta), -ca.sin(roll), ca.cos(roll) * ca.cos(theta))


def cable_direction_sx(phi_x: ca.SX, phi_y: ca.SX) -> ca.SX:
    return ca.vertcat(ca.sin(phi_x) * ca.cos(phi_y), ca.sin(phi_y), -ca.cos(phi_x) * ca.cos(phi_y))


def build_model3d(kind: ModelKind | str, physics: Physics) -> Model3d:
    kind = ModelKind(kind)
    if kind is ModelKind.EXACT:
        return _exact(physics)
    return _angles(kind, physics)


def _exact(physics: Physics) -> Model3d:
    g = physics.gravity_m_s2
    M = physics.vehicle_mass_kg
    m = physics.load_mass_kg
    l = physics.cable_length_m
    alpha = physics.swing_damping_per_s
    x = ca.SX.sym("x", NX3)
    f_thrust = ca.SX.sym("f_thrust", 3)
    d = ca.SX.sym("d", ND3)
    v = x[S3.VX : S3.VZ + 1]
    q = x[S3.QX : S3.QZ + 1]
    qd = x[S3.QDX : S3.QDZ + 1]
    e_z = ca.DM([0.0, 0.0, 1.0])
    f_b = f_thrust + d[0:3]
    f_l = d[3:6] - m * alpha * l * qd
    s = (m * M * l * ca.dot(qd, qd) + M * ca.dot(q, f_l) - m * ca.dot(q, f_b)) / (M + m)
    acc = (f_b + s * q) / M - g * e_z
    if m > 0.0:
        qdd = (f_l / m - f_b / M - s * q * (M + m) / (m * M)) / l
    else:  # a massless load: the cable direction follows the pivot's acceleration alone
        a_rel = -(acc + g * e_z) - alpha * l * qd
        qdd = (a_rel - ca.dot(q, a_rel) * q) / l - ca.dot(qd, qd) * q
    xdot = ca.vertcat(v, acc, qd, qdd)
    f_force = ca.Function(
        "f3_exact_force", [x, f_thrust, d], [xdot], ["x", "f_thrust", "d"], ["xdot"]
    )
    tension_force = ca.Function("tension3_exact_force", [x, f_thrust, d], [s])
    u = ca.SX.sym("u", NU3)
    ft = u[2] * thrust_direction_sx(u[0], u[1])
    f = ca.Function("f3_exact", [x, u, d], [f_force(x, ft, d)], ["x", "u", "d"], ["xdot"])
    tension = ca.Function(
        "tension3_exact", [x, u, d], [tension_force(x, ft, d)], ["x", "u", "d"], ["S"]
    )
    return Model3d(ModelKind.EXACT, physics, f, tension, f_force, tension_force)


def _angles(kind: ModelKind, physics: Physics) -> Model3d:
    g = physics.gravity_m_s2
    M = physics.vehicle_mass_kg
    m = physics.load_mass_kg
    l = physics.cable_length_m
    alpha = physics.swing_damping_per_s
    x = ca.SX.sym("x", NP3)
    u = ca.SX.sym("u", NU3)
    d = ca.SX.sym("d", ND3)
    v = x[3:6]
    phis = x[6:8]
    om = x[8:10]
    e_z = ca.DM([0.0, 0.0, 1.0])
    f_b = u[2] * thrust_direction_sx(u[0], u[1]) + d[0:3]
    if kind is ModelKind.NO_LOAD:
        s = ca.SX(0.0) + m * g  # the lumped model carries the load's weight rigidly
        acc = f_b / (M + m) - g * e_z
        om_dot = -alpha * om
    else:
        # The pendulum on an accelerating pivot, l q_ddot = -(a + g e_z) - alpha l q_dot + F_L/m
        # across the cable, in the angles: J^T (q_ddot - J_dot omega) = J^T J omega_dot with
        # J = dq/d(phi_x, phi_y) = [cos phi_y (cx, 0, sx), (-sx sy, cy, cx sy)] (orthogonal,
        # J^T J = diag(cy^2, 1)). Written out (docs/model.md §5.3): J^T q = 0, so the tension
        # drops out of J^T a, and J^T J_dot omega = (-2 sy cy wx wy, sy cy wx^2). A closed
        # form: the same equations as forming J and J_dot omega symbolically, in about 30 %
        # fewer operations (which the NMPC's derivatives multiply).
        sx, cx = ca.sin(phis[0]), ca.cos(phis[0])
        sy, cy = ca.sin(phis[1]), ca.cos(phis[1])
        wx, wy = om[0], om[1]
        q = ca.vertcat(sx * cy, sy, -cx * cy)
        s = m * (g * cx * cy + l * (cy * cy * wx * wx + wy * wy))
        if m > 0.0:  # a force on the load pulls along the cable too (0 for the planar T_phi)
            s = s + ca.dot(q, d[3:6])
        acc = (f_b + s * q) / M - g * e_z

        def across(force: ca.SX) -> tuple[ca.SX, ca.SX]:
            """(J_x^T F / cy, J_y^T F): a force's components along the two swing directions."""
            return (
                cx * force[0] + sx * force[2],
                -sx * sy * force[0] + cy * force[1] + cx * sy * force[2],
            )

        bx, by = across(f_b)
        push_x, push_y = -bx / M, -by / M
        if m > 0.0:
            lx, ly = across(d[3:6])
            push_x, push_y = push_x + lx / m, push_y + ly / m
        om_dot = ca.vertcat(
            push_x / (l * cy) - alpha * wx + 2.0 * sy / cy * wx * wy,
            push_y / l - alpha * wy - sy * cy * wx * wx,
        )
    xdot = ca.vertcat(v, acc, om, om_dot)
    f = ca.Function(f"f3_{kind.value}", [x, u, d], [xdot], ["x", "u", "d"], ["xdot"])
    tension = ca.Function(f"tension3_{kind.value}", [x, u, d], [s], ["x", "u", "d"], ["S"])
    return Model3d(kind, physics, f, tension)


def project_exact_state(x: FloatArray) -> FloatArray:
    """The nearest state on the cable constraint: |q| = 1 and q . q_dot = 0."""
    out = np.array(x, dtype=float)
    q = out[S3.QX : S3.QZ + 1]
    q = q / np.linalg.norm(q)
    qd = out[S3.QDX : S3.QDZ + 1]
    out[S3.QX : S3.QZ + 1] = q
    out[S3.QDX : S3.QDZ + 1] = qd - float(q @ qd) * q
    return out


def hover_input3(physics: Physics) -> FloatArray:
    """Level, hover thrust: [roll 0, theta 0, (M + m) g]."""
    return np.array([0.0, 0.0, physics.hover_thrust_n])
