"""The 3-D OCP: `ocp.py`'s multiple-shooting NLP on the 3-D prediction models (docs/model.md §5).

Prediction state: `P3` (10 numbers: position, velocity, the swing angles phi_x, phi_y and their
rates), input `U3` = [roll, theta, T] at yaw 0; the caller turns states and references into the
heading frame (docs/controllers.md, "3-D controllers"). With `[mpc] attitude_lag_s` = tau > 0
the state is augmented with the actual roll and theta (nx = 12), each following its command
through the first-order lag d/dt a = (a_cmd - a) / tau, and the model is driven by the actual
attitude.

Decision variables per stage, w = [x_0, u_0, x_1, u_1, ..., x_N] (fatrop's stage order);
constraints: x_0 - p_x0 = 0, then x_{k+1} - F_k(x_k, u_k) = 0 (RK4 over interval k). Input bounds
(|roll|, |theta| <= pitch_limit_rad; thrust as the planar bounds) and |phi_y| <= 85 deg on the
planned nodes x_1..x_N (`SWING_Y_LIMIT_RAD`: the angles' map is singular at 90 deg) live in
lbw/ubw.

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
plane. The planar soft state bounds ([limits] x_error_soft_limit_m, swing_soft_limit_rad) are
not part of the 3-D OCP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from slung_load_model import FloatArray, ModelKind, Params, S, rk4_step
from slung_load_model.dynamics3d import build_model3d
from slung_load_model.layout3d import ND3, NP3, NU3, P3, U3

from .disturbance3d import hanging_angles_sx
from .ocp import interval_substeps
from .stagewise import StageLayout, stagewise_derivatives

NREF3 = 6  # reference per node: position (3) and velocity (3)
# |phi_y| bound on the planned nodes: the swing angles' map is singular at 90 deg
# (docs/model.md §5.4). Without it a cold start from a large oblique swing (phi_x 53 deg,
# phi_y -36 deg) took a first Newton step into the singularity and fatrop's restoration phase
# never returned; with it the same solve converges in about 25 iterations at the same cost.
SWING_Y_LIMIT_RAD = math.radians(85.0)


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
class Ocp3d:
    steps_s: tuple[float, ...]
    step_s: float
    nx: int  # 10, or 12 with the attitude lag (last two: actual roll, actual theta)
    nlp: dict[str, ca.SX]
    step_functions: tuple[ca.Function, ...]  # F_k(x, u, d) -> x_next over interval k
    lbw: FloatArray
    ubw: FloatArray
    lbg: FloatArray
    ubg: FloatArray
    u_min: FloatArray
    u_max: FloatArray

    @property
    def horizon_steps(self) -> int:
        return len(self.steps_s)

    @property
    def layout(self) -> StageLayout:
        """Where x_0 and d sit in p (for the stage-wise derivatives)."""
        d_start = self.nx + NREF3 * (self.horizon_steps + 1) + NU3
        return StageLayout(self.nx, NU3, (0, self.nx), (d_start, d_start + ND3))

    def derivatives(self) -> dict[str, ca.Function]:
        """The NLP's constraint Jacobian and Lagrangian Hessian built stage by stage
        (`stagewise.py`): CasADi's derivatives, evaluated several times faster."""
        return stagewise_derivatives(self.nlp, self.step_functions, self.layout)

    @cached_property
    def node_times_s(self) -> FloatArray:
        """Time of each node from the start of the plan, N + 1 values (computed once: the warm
        start asks for it at every node)."""
        times = np.concatenate([[0.0], np.cumsum(self.steps_s)])
        times.setflags(write=False)
        return times

    @property
    def horizon_s(self) -> float:
        return float(sum(self.steps_s))

    @property
    def stage_size(self) -> int:
        return self.nx + NU3

    @property
    def n_w(self) -> int:
        return self.horizon_steps * self.stage_size + self.nx

    @property
    def n_g(self) -> int:
        return self.nx * (self.horizon_steps + 1)

    @property
    def equality(self) -> list[bool]:
        return [True] * self.n_g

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

    def interval_at(self, t_s: float) -> int:
        k = int(np.searchsorted(self.node_times_s, t_s + 1e-9, side="right")) - 1
        return min(max(k, 0), self.horizon_steps - 1)

    def unpack(self, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """w -> (states (N + 1, nx), inputs (N, 3))."""
        n, size = self.horizon_steps, self.stage_size
        flat = np.asarray(w, dtype=float)
        stages = flat[: n * size].reshape(n, size)
        return np.vstack([stages[:, : self.nx], flat[n * size :]]), stages[:, self.nx :].copy()

    def pack(self, states: FloatArray, inputs: FloatArray) -> FloatArray:
        stages = np.hstack([states[:-1], inputs]).ravel()
        return np.concatenate([stages, states[-1]])

    def split_g(self, g: FloatArray) -> FloatArray:
        """Constraint-sized vector -> per node (N + 1, nx)."""
        return np.asarray(g, dtype=float).reshape(self.horizon_steps + 1, self.nx)


def build_ocp3d(kind: ModelKind, params: Params) -> Ocp3d:
    mpc = params.mpc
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

    n_ref = nx + NREF3 * (n + 1)
    p = ca.SX.sym("p", n_ref + NU3 + ND3)
    x0 = p[:nx]
    refs = [p[nx + NREF3 * k : nx + NREF3 * (k + 1)] for k in range(n + 1)]
    u_ref = p[n_ref : n_ref + NU3]
    d = p[n_ref + NU3 :]
    xs = [ca.SX.sym(f"x_{k}", nx) for k in range(n + 1)]
    us = [ca.SX.sym(f"u_{k}", NU3) for k in range(n)]
    load_force = ca.DM.zeros(3) if kind is ModelKind.NO_LOAD else d[3:]
    swing_ref = ca.vertcat(hanging_angles_sx(load_force, params.physics), ca.DM.zeros(2))

    def error(k: int) -> ca.SX:
        return xs[k][:NP3] - ca.vertcat(refs[k], swing_ref)

    w: list[ca.SX] = []
    g: list[ca.SX] = [xs[0] - x0]
    cost = ca.SX(0.0)
    for k in range(n):
        w += [xs[k], us[k]]
        weight = steps_s[k] / mpc.step_s
        ex, eu = error(k), us[k] - u_ref
        stage_cost = 0.5 * ca.bilin(q_at(float(node_s[k]), mpc.q_diag), ex, ex) + 0.5 * ca.bilin(
            r, eu, eu
        )
        cost += stage_cost if weight == 1.0 else weight * stage_cost
        g.append(xs[k + 1] - step_functions[k](xs[k], us[k], d))
    w.append(xs[n])
    ex = error(n)
    cost += 0.5 * ca.bilin(p_term, ex, ex)

    u_min, u_max = input_bounds3(params)
    free = np.full(nx, np.inf)
    # The planned nodes keep phi_y off the swing angles' singular map (|phi_y| = 90 deg); the
    # first node is the measured state (pinned by its equality, so left free).
    planned = free.copy()
    planned[P3.PHI_Y] = SWING_Y_LIMIT_RAD
    lbw = np.concatenate([-free, u_min, *([-planned, u_min] * (n - 1)), -planned])
    ubw = np.concatenate([free, u_max, *([planned, u_max] * (n - 1)), planned])
    nlp = {"x": ca.vertcat(*w), "p": p, "f": cost, "g": ca.vertcat(*g)}
    zeros_g = np.zeros(nx * (n + 1))
    return Ocp3d(
        steps_s,
        mpc.step_s,
        nx,
        nlp,
        step_functions,
        lbw,
        ubw,
        zeros_g,
        zeros_g.copy(),
        u_min,
        u_max,
    )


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
