"""The 3-D OCP: `ocp.py`'s multiple-shooting NLP on the 3-D prediction models (docs/model.md §5).

Prediction state: `P3` (10 numbers: position, velocity, the swing angles phi_x, phi_y and their
rates), input `U3` = [roll, theta, T] at yaw 0; the caller turns states and references into the
heading frame (docs/controllers.md, "3-D controllers"). With `[mpc] attitude_lag_s` = tau > 0
the state is augmented with the actual roll and theta (nx = 12), each following its command
through the first-order lag d/dt a = (a_cmd - a) / tau, and the model is driven by the actual
attitude.

Decision variables per stage, w = [x_0, u_0, s_0, x_1, u_1, s_1, ..., x_N] (fatrop's stage
order); s_k are the slacks of the soft state bounds (none without them, as in Table I).
Constraints: x_0 - p_x0 = 0, then per stage x_{k+1} - F_k(x_k, u_k) = 0 (RK4 over interval k)
followed by the stage's soft-bound rows if any (the planar OCP's layout, which fatrop's
structure detection accepts). Input bounds (|roll|, |theta| <= pitch_limit_rad; thrust as the
planar bounds), s_k >= 0 and, for the models with the load, |phi_y| <= 85 deg on the planned
nodes x_1..x_N (`SWING_Y_LIMIT_RAD`: the angles' map is singular at 90 deg) live in lbw/ubw.

Parameters p = [x_0 (nx), r_0, ..., r_N (6 each: position and velocity of the reference at each
node), u_ref (3), d (6, layout `D3`)]: the reference varies over the horizon, so a trajectory is
tracked (the plan knows where the reference will be), not chased point by point. d is the
external force on the vehicle and on the load (model frame, held over the horizon; zeros: no
disturbance), the hook of offset-free control: a force the plan knows of is compensated, not
left as a steady offset. The swing rates are referenced to zero and the swing angles to the
direction the load hangs in under d (hanging straight down for d = 0): a steady force on the
load deflects it for good, and a plan that fought that would trade position for nothing. The
load-blind model (NO_LOAD) lumps the load into the vehicle, so there a force on the load acts
on the lump: the plan sees d_vehicle + d_load on the vehicle.

Cost as the planar one, 1/2 sum_k w_k [e_k' Q e_k + (u_k - u*)' R (u_k - u*)] + 1/2 e_N' P e_N,
e_k = x_k - [r_k, phi_hang(d), 0, 0] (phi_hang = 0 for d = 0), w_k = dt_k / step_s. The
weights reuse the planar diagonals per axis: the planar x weights serve x and y, z's serve z,
phi's both swing angles, omega's both rates; theta's input weight serves roll and theta.
`[mpc] swing_weight_growth_per_s` scales the swing weights of node k by 1 + c t_k as in the
plane.

Soft state bounds (`[limits] x_error_soft_limit_m`, `swing_soft_limit_rad`; 0 = off, as in
Table I), the planar OCP's in the horizontal: the horizontal position error from the node's
reference, e_k = (x_k - x_ref,k, y_k - y_ref,k), and the swing angles (phi_x, phi_y), each bound
on its norm by a regular polygon of `SOFT_BOUND_DIRECTIONS` facet pairs whose first facet is
normal to x:

    |n_i . e_k| <= b_eff + s_k,    n_i = (cos a_i, sin a_i),  a_i = i pi / SOFT_BOUND_DIRECTIONS

with one slack per bound per stage, priced as in the plane (l1 s + 1/2 l2 s^2, weighted by
dt_k / step_s). Why a polygon of the norm, not a bound per axis: a box in the heading frame
lets a swing along its diagonal take the vehicle sqrt(2) b away (0.68 m for 0.48 m), so the
bound would depend on the heading; the polygon keeps the norm within b / cos(pi / 2n) (1.9 %
for n = 8) in every direction. Its rows are linear in the decision variables, so the problem
stays as convex in them as the planar one, the exact L1 penalty works as there, and the
stage-wise Hessian needs nothing for them. In the plane y = 0 (e_y = 0, phi_y = 0) the first
facet is the planar bound and every other is looser by its cos a_i, so it is exactly the planar
OCP's bound. The position bound is never tighter than the error at the start of the plan:
b_eff = max(b_x, ||e_0||_P), e_0 the horizontal error of x_0 from the reference's first node and
||e||_P = max_i |n_i . e| the polygon's own norm (`polygon_norm`; parameters only; in the plane
the planar |x_0 - x_ref|, the first facet being the planar one and every other looser). In the
polygon's norm and not the distance |e_0| (which is larger by up to 1 / cos(pi / 2n)): x_0 then
lies on the polygon and no planned node lies beyond it but for its slack: the plan goes no
farther out than it is. With |e_0| a start beyond b_x near a vertex direction let the plan go up
to 1.9 % farther than the start, again at every re-plan, and the closed loop crept outward
(damping_3d: 0.502 m of horizontal error under the 0.48 m bound; docs/three-d.md). The swing
bound is on the angles themselves (as the planar |phi| <= b_phi), not relative to the hanging
direction under a load force. (The planar plan is then a stationary point of this OCP, and its
solution with the roll held at 0; where the planar plan saturates pitch and thrust the 3-D
optimum rolls and leaves the plane: docs/three-d.md, "Why the tuned damping differs".)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, S, rk4_step
from slung_load_model.dynamics3d import build_model3d
from slung_load_model.layout3d import ND3, NP3, NU3, P3, U3

from .disturbance3d import hanging_angles_sx
from .ocp import interval_substeps
from .stage_grid import StageGrid
from .stagewise import StageLayout, stagewise_derivatives

NREF3 = 6  # reference per node: position (3) and velocity (3)
# |phi_y| bound on the planned nodes: the swing angles' map is singular at 90 deg
# (docs/model.md §5.4). Without it a cold start from a large oblique swing (phi_x 53 deg,
# phi_y -36 deg) took a first Newton step into the singularity and fatrop's restoration phase
# never returned; with it the same solve converges in about 25 iterations at the same cost.
SWING_Y_LIMIT_RAD = math.radians(85.0)
# facet pairs of the polygon that bounds the norm of a soft-bounded 2-vector (module docstring)
SOFT_BOUND_DIRECTIONS = 8


def soft_bound_normals(directions: int = SOFT_BOUND_DIRECTIONS) -> FloatArray:
    """(directions, 2) unit normals n_i = (cos a_i, sin a_i), a_i = i pi / directions: the
    first is the x axis (the planar bound), and +/- each one the facets of a regular polygon."""
    a = np.arange(directions) * math.pi / directions
    normals = np.column_stack([np.cos(a), np.sin(a)])
    normals[np.abs(normals) < 1e-15] = 0.0  # exact zeros: no spurious Jacobian entries
    return normals


def polygon_norm(e: FloatArray, normals: FloatArray | None = None) -> FloatArray:
    """max_i |n_i . e| over the last axis of `e` (..., 2): the polygon's own norm, the one the
    soft bounds hold (within [cos(pi / 2n) |e|, |e|], |e| along a facet's normal)."""
    m = soft_bound_normals() if normals is None else normals
    return np.asarray(np.abs(np.asarray(e, dtype=float) @ m.T).max(axis=-1))


def weights3(diag: tuple[float, ...]) -> FloatArray:
    """A planar state-weight diagonal [x, z, vx, vz, phi, omega] spread over `P3`."""
    d = np.asarray(diag, dtype=float)
    return d[[S.X, S.X, S.Z, S.VX, S.VX, S.VZ, S.PHI, S.PHI, S.OMEGA, S.OMEGA]]  # P3 order


def input_weights3(r_diag: tuple[float, ...]) -> FloatArray:
    """The planar [theta, T] input weights as [roll, theta, T]."""
    return np.array([r_diag[0], r_diag[0], r_diag[1]], dtype=float)


def input_bounds3(params: Params) -> tuple[FloatArray, FloatArray]:
    """(u_min, u_max) of [roll, theta, T]."""
    lim = params.limits.pitch_limit_rad
    return (
        np.array([-lim, -lim, params.thrust_min_n]),
        np.array([lim, lim, params.thrust_max_n]),
    )


@dataclass(frozen=True)
class Ocp3d(StageGrid):
    n_inputs: ClassVar[int] = NU3
    steps_s: tuple[float, ...]
    step_s: float
    nx: int  # 10, or 12 with the attitude lag (last two: actual roll, actual theta)
    n_soft: int  # soft bounds per stage (slack variables per stage); 0, 1 or 2
    n_path: int  # soft-bound rows per stage (two per facet pair and bound)
    nlp: dict[str, ca.SX]
    step_functions: tuple[ca.Function, ...]  # F_k(x, u, d) -> x_next over interval k
    lbw: FloatArray
    ubw: FloatArray
    lbg: FloatArray
    ubg: FloatArray
    u_min: FloatArray
    u_max: FloatArray

    @property
    def layout(self) -> StageLayout:
        """Where x_0 and d sit in p (for the stage-wise derivatives)."""
        d_start = self.nx + NREF3 * (self.horizon_steps + 1) + NU3
        return StageLayout(
            self.nx, NU3, (0, self.nx), (d_start, d_start + ND3), self.n_soft, self.n_path
        )

    def derivatives(self) -> dict[str, ca.Function]:
        """The NLP's constraint Jacobian and Lagrangian Hessian built stage by stage
        (`stagewise.py`): CasADi's derivatives, evaluated several times faster."""
        return stagewise_derivatives(self.nlp, self.step_functions, self.layout)

    @property
    def attitude_lag(self) -> bool:
        return self.nx > NP3

    def parameters(
        self,
        x0: FloatArray,
        ref_nodes: FloatArray,
        u_ref: FloatArray,
        disturbance: FloatArray | None = None,
    ) -> FloatArray:
        """x0 (nx), the reference at each node ((N + 1, 6): position, velocity), u_ref (3),
        the disturbance (6, `D3`; None = zeros)."""
        refs = np.asarray(ref_nodes, dtype=float).reshape(self.horizon_steps + 1, NREF3)
        d = np.zeros(ND3) if disturbance is None else np.asarray(disturbance, dtype=float)
        return np.concatenate([x0, refs.ravel(), u_ref, d.reshape(ND3)]).astype(float)


def build_ocp3d(kind: ModelKind, params: Params) -> Ocp3d:
    mpc, limits = params.mpc, params.limits
    steps_s = mpc.steps_s
    n = len(steps_s)
    model = build_model3d(kind, params.physics)
    f = _lumped(model.f) if kind is ModelKind.NO_LOAD else model.f
    tau = mpc.attitude_lag_s
    nx = NP3 + 2 if tau > 0 else NP3
    functions: dict[float, ca.Function] = {}
    for dt in steps_s:
        if dt not in functions:
            sub = interval_substeps(dt, mpc.step_s, mpc.rk4_substeps)
            functions[dt] = (
                _rk4_with_attitude_lag3(f, tau, dt, sub) if tau > 0 else rk4_step(f, dt, sub)
            )
    step_functions = tuple(functions[dt] for dt in steps_s)
    node_s = np.concatenate([[0.0], np.cumsum(steps_s)])
    growth = mpc.swing_weight_growth_per_s
    swing = [P3.PHI_X, P3.PHI_Y, P3.OMEGA_X, P3.OMEGA_Y]

    def q_at(t_s: float, diag: tuple[float, ...]) -> ca.DM:
        w = weights3(diag)
        w[swing] *= 1.0 + growth * t_s
        return ca.diag(ca.DM(w))

    r = ca.diag(ca.DM(input_weights3(mpc.r_diag)))
    p_term = q_at(float(node_s[-1]), mpc.p_diag)

    # Soft bounds as the planar OCP's: (what is bounded, bound, L1 price, L2 price) of those on.
    soft = [
        ("position", limits.x_error_soft_limit_m, mpc.x_slack_l1_per_m, mpc.x_slack_l2_per_m2),
        (
            "swing",
            limits.swing_soft_limit_rad,
            mpc.swing_slack_l1_per_rad,
            mpc.swing_slack_l2_per_rad2,
        ),
    ]
    soft = [b for b in soft if b[1] > 0.0]
    n_soft = len(soft)
    normals = soft_bound_normals()
    n_path = 2 * len(normals) * n_soft

    n_ref = nx + NREF3 * (n + 1)
    p = ca.SX.sym("p", n_ref + NU3 + ND3)
    x0 = p[:nx]
    refs = [p[nx + NREF3 * k : nx + NREF3 * (k + 1)] for k in range(n + 1)]
    u_ref = p[n_ref : n_ref + NU3]
    d = p[n_ref + NU3 :]
    xs = [ca.SX.sym(f"x_{k}", nx) for k in range(n + 1)]
    us = [ca.SX.sym(f"u_{k}", NU3) for k in range(n)]
    ss = [ca.SX.sym(f"s_{k}", n_soft) for k in range(n)]
    load_force = ca.DM.zeros(3) if kind is ModelKind.NO_LOAD else d[3:]
    swing_ref = ca.vertcat(hanging_angles_sx(load_force, params.physics), ca.DM.zeros(2))

    def error(k: int) -> ca.SX:
        return xs[k][:NP3] - ca.vertcat(refs[k], swing_ref)

    # the position bound relative to the node's reference, never tighter than the error at the
    # start in the polygon's own norm (x_0 lies on or inside the polygon; a function of p only)
    e0 = x0[[P3.X, P3.Y]] - refs[0][:2]
    start_norm = _polygon_norm_sx(normals, e0)

    def bounded(k: int, what: str, bound: float) -> tuple[ca.SX, ca.SX]:
        """The 2-vector a soft bound holds at stage k, and its bound's margin b_eff."""
        if what == "position":
            return xs[k][[P3.X, P3.Y]] - refs[k][:2], ca.fmax(bound, start_norm)
        return xs[k][[P3.PHI_X, P3.PHI_Y]], ca.SX(bound)

    w: list[ca.SX] = []
    g: list[ca.SX] = [xs[0] - x0]
    lbg: list[float] = [0.0] * nx
    ubg: list[float] = [0.0] * nx
    cost = ca.SX(0.0)
    for k in range(n):
        w += [xs[k], us[k], ss[k]]
        weight = steps_s[k] / mpc.step_s
        ex, eu = error(k), us[k] - u_ref
        stage_cost = 0.5 * ca.bilin(q_at(float(node_s[k]), mpc.q_diag), ex, ex) + 0.5 * ca.bilin(
            r, eu, eu
        )
        cost += stage_cost if weight == 1.0 else weight * stage_cost
        # fatrop's stage layout: the gap-closing constraint of stage k, then its path rows
        g.append(xs[k + 1] - step_functions[k](xs[k], us[k], d))
        lbg += [0.0] * nx
        ubg += [0.0] * nx
        for j, (what, bound, l1, l2) in enumerate(soft):
            e, b_eff = bounded(k, what, bound)
            s = ss[k][j]
            for normal in normals:
                along = _dot(normal, e)
                g += [along - s - b_eff, along + s + b_eff]  # |n . e| <= b_eff + s
                lbg += [-math.inf, 0.0]
                ubg += [0.0, math.inf]
            cost += weight * (l1 * s + 0.5 * l2 * s * s)
    w.append(xs[n])
    ex = error(n)
    cost += 0.5 * ca.bilin(p_term, ex, ex)

    u_min, u_max = input_bounds3(params)
    free = np.full(nx, np.inf)
    # The planned nodes keep phi_y off the swing angles' singular map (|phi_y| = 90 deg); the
    # first node is the measured state (pinned by its equality, so left free).
    # (The load-blind model carries the swing states without using them: no bound there.)
    planned = free.copy()
    if kind is not ModelKind.NO_LOAD:
        planned[P3.PHI_Y] = SWING_Y_LIMIT_RAD
    s_lo, s_hi = np.zeros(n_soft), np.full(n_soft, np.inf)
    lbw = np.concatenate([-free, u_min, s_lo, *([-planned, u_min, s_lo] * (n - 1)), -planned])
    ubw = np.concatenate([free, u_max, s_hi, *([planned, u_max, s_hi] * (n - 1)), planned])
    nlp = {"x": ca.vertcat(*w), "p": p, "f": cost, "g": ca.vertcat(*g)}
    return Ocp3d(
        steps_s,
        mpc.step_s,
        nx,
        n_soft,
        n_path,
        nlp,
        step_functions,
        lbw,
        ubw,
        np.array(lbg),
        np.array(ubg),
        u_min,
        u_max,
    )


def _polygon_norm_sx(normals: FloatArray, e: ca.SX) -> ca.SX:
    """max_i |n_i . e| (`polygon_norm`) of a symbolic 2-vector."""
    reach = ca.fabs(_dot(normals[0], e))
    for normal in normals[1:]:
        reach = ca.fmax(reach, ca.fabs(_dot(normal, e)))
    return reach


def _dot(normal: FloatArray, e: ca.SX) -> ca.SX:
    """n . e without terms for the normal's zero entries (and no product for a 1)."""
    terms = [e[i] if c == 1.0 else c * e[i] for i, c in enumerate(normal) if c != 0.0]
    return terms[0] if len(terms) == 1 else terms[0] + terms[1]


def _lumped(f: ca.Function) -> ca.Function:
    """The load-blind model driven by D3: the force on the load acts on the lump."""
    x, u, d = ca.SX.sym("x", NP3), ca.SX.sym("u", NU3), ca.SX.sym("d", ND3)
    on_lump = ca.vertcat(d[:3] + d[3:], ca.DM.zeros(3))
    return ca.Function("f3_no_load_lumped", [x, u, d], [f(x, u, on_lump)])


def _rk4_with_attitude_lag3(f: ca.Function, tau_s: float, dt: float, substeps: int) -> ca.Function:
    """One step of [x, roll, theta] with both angles lagging their held commands by tau:
    a(t) = a_cmd + (a_0 - a_cmd) e^(-t/tau) exactly, RK4 on the model driven by it."""
    xa, u, d = ca.SX.sym("xa", NP3 + 2), ca.SX.sym("u", NU3), ca.SX.sym("d", ND3)
    cmd = u[[U3.ROLL, U3.THETA]]
    att0 = xa[NP3:]

    def fx(x: ca.SX, t: float) -> ca.SX:
        att = cmd + (att0 - cmd) * math.exp(-t / tau_s)
        return f(x, ca.vertcat(att, u[U3.THRUST]), d)

    h, xk = dt / substeps, xa[:NP3]
    for i in range(substeps):
        t0 = i * h
        k1 = fx(xk, t0)
        k2 = fx(xk + h / 2 * k1, t0 + h / 2)
        k3 = fx(xk + h / 2 * k2, t0 + h / 2)
        k4 = fx(xk + h * k3, t0 + h)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    att_end = cmd + (att0 - cmd) * math.exp(-dt / tau_s)
    return ca.Function("F3_rk4_lag", [xa, u, d], [ca.vertcat(xk, att_end)])
