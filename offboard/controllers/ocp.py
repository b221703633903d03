"""The optimal control problem of the paper's eq. (7) as a multiple-shooting NLP.

Decision variables are ordered per stage, w = [x_0, u_0, s_0, x_1, u_1, s_1, ..., x_N]
(fatrop detects its stage structure from this order); s_k are the slacks of the soft state
bounds (none without them). Constraints: x_0 - p_x0 = 0 first, then per stage k
x_{k+1} - F_k(x_k, u_k) = 0 with F_k = RK4 over interval k, followed by the soft bounds of x_k
if any (fatrop's stage layout: the gap-closing constraint, then the stage's path
constraints). Input bounds and s_k >= 0 live in lbw/ubw.
Parameters p = [x_0 (nx), x_ref (6), u_ref (2), d (3)]: d = [Fx, Fz, T_phi] is the disturbance
held over the whole horizon (zeros by default: the paper's prediction, which assumes none; an
estimator's force and hover-thrust estimates make the controller offset-free,
docs/estimation.md).
With `cable_parameter` (an option, off by default: off gives the same NLP as before it
existed) p ends with one more number, the cable length l the prediction uses (an online
estimate, `adaptation.py`), and the soft x bound scales with it: b_x l / l_nominal (the
swing's horizontal reach grows with the cable).

Beyond the paper (all off in Table I's configuration, which gives the paper's NLP exactly):
- a non-uniform grid ([mpc] fine_steps intervals of fine_step_s, then step_s). Stage k's
  running cost is weighted by dt_k / step_s, so the cost keeps its meaning (a Riemann sum in
  units of the regular step) whatever the grid; the RK4 sub-steps of a short interval are
  reduced in proportion (never longer than the regular step's).
- soft bounds |x_k - x_ref| <= max(b_x, |x_0 - x_ref|) + s_x,k (never tighter than the
  error now, so a step is not rushed) and |phi_k| <= b_phi + s_phi,k ([limits]
  x_error_soft_limit_m, swing_soft_limit_rad), s >= 0 priced by an exact L1 penalty plus a
  small quadratic one: l1 s + 1/2 l2 s^2 (weighted by dt_k / step_s like the running cost).
- a time-weighted swing cost ([mpc] swing_weight_growth_per_s = c): the phi and omega weights
  of node k are multiplied by 1 + c t_k, so a swing left for later costs more.

With `[mpc] attitude_lag_s` = tau > 0 (beyond the paper) the OCP state is augmented with the
actual pitch, nx = 7: theta_dot = (theta_cmd - theta) / tau, and the model is driven by the
actual pitch instead of the command. The autopilot's pitch loop is not instantaneous (the
X-4's rises in ~0.2 s); a plan that ignores it is fine when re-solved at 50 Hz, but at the
paper's 1/3 s re-solve the unmodelled lag makes the closed loop limit-cycle.

Cost: 1/2 (x_N - x*)' P (x_N - x*) + 1/2 sum_k [(x_k - x*)' Q (x_k - x*) + (u_k - u*)' R (u_k - u*)]
(eq. (7) is ambiguous about the 1/2 on the input term; the usual reading applies it to both).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from slung_load_model import NU, NX, FloatArray, ModelKind, Params, S, build_model, rk4_step
from slung_load_model.dynamics import build_model_cable_input
from slung_load_model.layout import ND

from .stage_grid import StageGrid
from .stagewise import StageLayout


@dataclass(frozen=True)
class Ocp(StageGrid):
    n_inputs: ClassVar[int] = NU
    steps_s: tuple[float, ...]  # length of each interval, k = 0..N-1
    step_s: float  # the regular (Table I) step: the unit of the stage-cost weights
    nx: int  # OCP state size: 6, or 7 with the attitude lag (last = actual pitch)
    n_soft: int  # soft bounds per stage (slack variables per stage); 0, 1 or 2
    nlp: dict[str, ca.SX]  # x, p, f, g: the nlpsol problem
    step_functions: tuple[ca.Function, ...]  # F_k(x, u, d) -> x_next over interval k
    lbw: FloatArray
    ubw: FloatArray
    lbg: FloatArray
    ubg: FloatArray
    u_min: FloatArray
    u_max: FloatArray
    cable_parameter: bool = False  # p ends with the cable length the prediction uses

    @property
    def n_path(self) -> int:
        """Soft-bound constraints per stage (two per bound: upper and lower side)."""
        return 2 * self.n_soft

    @property
    def attitude_lag(self) -> bool:
        return self.nx > NX

    @property
    def layout(self) -> StageLayout:
        """Where the stages sit in w and p (`stagewise.StageLayout`): x_0 first in p, the
        disturbance (and the cable length with `cable_parameter`) last."""
        d_start = self.nx + NX + NU
        n_p = int(self.nlp["p"].numel())
        return StageLayout(self.nx, NU, (0, self.nx), (d_start, n_p), self.n_soft, self.n_path)

    @property
    def step(self) -> ca.Function:
        """F over the first interval (the only one on a uniform grid)."""
        return self.step_functions[0]

    @staticmethod
    def parameters(
        x0: FloatArray,
        x_ref: FloatArray,
        u_ref: FloatArray,
        disturbance: FloatArray | None = None,
        cable_length_m: float | None = None,
    ) -> FloatArray:
        """p of the NLP; `disturbance` [Fx, Fz, T_phi] held over the horizon (None: zeros);
        `cable_length_m` only for an OCP built with `cable_parameter` (then required)."""
        d = np.zeros(ND) if disturbance is None else np.asarray(disturbance, dtype=float)
        cable = [] if cable_length_m is None else [float(cable_length_m)]
        return np.concatenate([x0, x_ref, u_ref, d.reshape(ND), cable]).astype(float)


def interval_substeps(dt_s: float, step_s: float, substeps: int) -> int:
    """RK4 sub-steps of an interval of dt_s: no longer than the regular step's sub-steps."""
    return max(1, math.ceil(substeps * dt_s / step_s - 1e-9))


def build_ocp(kind: ModelKind, params: Params, cable_parameter: bool = False) -> Ocp:
    """The NLP of `kind` on `params`; with `cable_parameter` the cable length is the last
    entry of p (see the module docstring), else params' own (the paper's NLP)."""
    mpc, limits = params.mpc, params.limits
    steps_s = mpc.steps_s
    n = len(steps_s)
    f_model = (
        build_model_cable_input(kind, params.physics)
        if cable_parameter
        else build_model(kind, params.physics).f
    )
    tau = mpc.attitude_lag_s
    nx = NX + 1 if tau > 0 else NX
    functions: dict[float, ca.Function] = {}
    for dt in steps_s:
        if dt not in functions:
            sub = interval_substeps(dt, mpc.step_s, mpc.rk4_substeps)
            if tau > 0:
                functions[dt] = _rk4_with_attitude_lag(f_model, tau, dt, sub)
            else:
                functions[dt] = rk4_step(f_model, dt, sub)
    step_functions = tuple(functions[dt] for dt in steps_s)
    node_s = np.concatenate([[0.0], np.cumsum(steps_s)])
    growth = mpc.swing_weight_growth_per_s

    def q_at(t_s: float, diag: tuple[float, ...]) -> ca.DM:
        w = np.array(diag, dtype=float)
        w[[S.PHI, S.OMEGA]] *= 1.0 + growth * t_s
        return ca.diag(ca.DM(w))

    r = ca.diag(ca.DM(mpc.r_diag))
    p_term = q_at(float(node_s[-1]), mpc.p_diag)

    # Soft bounds: (state index, bound, L1 price, L2 price) of those that are on.
    soft = [
        (S.X, limits.x_error_soft_limit_m, mpc.x_slack_l1_per_m, mpc.x_slack_l2_per_m2),
        (
            S.PHI,
            limits.swing_soft_limit_rad,
            mpc.swing_slack_l1_per_rad,
            mpc.swing_slack_l2_per_rad2,
        ),
    ]
    soft = [b for b in soft if b[1] > 0.0]
    n_soft = len(soft)

    p = ca.SX.sym("p", nx + NX + NU + ND + (1 if cable_parameter else 0))
    x0, x_ref = p[:nx], p[nx : nx + NX]
    u_ref, dist = p[nx + NX : nx + NX + NU], p[nx + NX + NU :]
    # with the cable parameter, dist = [Fx, Fz, T_phi, l] (what the model's input takes)
    x_bound_scale = dist[ND] / params.physics.cable_length_m if cable_parameter else None
    xs = [ca.SX.sym(f"x_{k}", nx) for k in range(n + 1)]
    us = [ca.SX.sym(f"u_{k}", NU) for k in range(n)]
    ss = [ca.SX.sym(f"s_{k}", n_soft) for k in range(n)]

    w: list[ca.SX] = []
    g: list[ca.SX] = [xs[0] - x0]
    lbg: list[float] = [0.0] * nx
    ubg: list[float] = [0.0] * nx
    cost = ca.SX(0.0)
    for k in range(n):
        w += [xs[k], us[k], ss[k]]
        weight = steps_s[k] / mpc.step_s
        ex, eu = xs[k][:NX] - x_ref, us[k] - u_ref
        q = q_at(float(node_s[k]), mpc.q_diag)
        stage_cost = 0.5 * ca.bilin(q, ex, ex) + 0.5 * ca.bilin(r, eu, eu)
        cost += stage_cost if weight == 1.0 else weight * stage_cost
        # fatrop's stage layout: the gap-closing constraint of stage k, then its path
        # constraints (those on x_k, u_k, s_k).
        g.append(xs[k + 1] - step_functions[k](xs[k], us[k], dist))
        lbg += [0.0] * nx
        ubg += [0.0] * nx
        for j, (index, bound, l1, l2) in enumerate(soft):
            if index == S.X:
                # Relative to the reference, and never tighter than the error at the start:
                # a step (an error of metres at once) is not rushed by the bound, only its
                # overshoot and a hold are bounded. b_eff depends on parameters only.
                e = ex[index]
                b_x = bound if x_bound_scale is None else bound * x_bound_scale
                b_eff = ca.fmax(b_x, ca.fabs(x0[S.X] - x_ref[S.X]))
            else:
                e, b_eff = xs[k][index], ca.SX(bound)
            s = ss[k][j]
            g += [e - s - b_eff, e + s + b_eff]  # |e| <= b_eff + s
            lbg += [-math.inf, 0.0]
            ubg += [0.0, math.inf]
            cost += weight * (l1 * s + 0.5 * l2 * s * s)
    w.append(xs[n])
    ex = xs[n][:NX] - x_ref
    cost += 0.5 * ca.bilin(p_term, ex, ex)

    u_min = np.array([-params.limits.pitch_limit_rad, params.thrust_min_n])
    u_max = np.array([params.limits.pitch_limit_rad, params.thrust_max_n])
    free = np.full(nx, np.inf)
    s_lo, s_hi = np.zeros(n_soft), np.full(n_soft, np.inf)
    lbw = np.concatenate([*([-free, u_min, s_lo] * n), -free])
    ubw = np.concatenate([*([free, u_max, s_hi] * n), free])
    nlp = {"x": ca.vertcat(*w), "p": p, "f": cost, "g": ca.vertcat(*g)}
    return Ocp(
        steps_s,
        mpc.step_s,
        nx,
        n_soft,
        nlp,
        step_functions,
        lbw,
        ubw,
        np.array(lbg),
        np.array(ubg),
        u_min,
        u_max,
        cable_parameter,
    )


def _rk4_with_attitude_lag(f: ca.Function, tau_s: float, dt: float, substeps: int) -> ca.Function:
    """One OCP step of [x, theta] with theta_dot = (theta_cmd - theta) / tau.

    The lag is linear and the command is held, so theta(t) = cmd + (theta_0 - cmd) e^(-t/tau)
    exactly; RK4 integrates the model driven by that theta(t). (Plain RK4 on the stiff lag
    state would need sub-steps shorter than tau, about twice the work, to stay accurate.)
    """
    xa, u, d = ca.SX.sym("xa", NX + 1), ca.SX.sym("u", NU), ca.SX.sym("d", f.size1_in(2))
    cmd, thrust, theta0 = u[0], u[1], xa[NX]

    def fx(x: ca.SX, t: float) -> ca.SX:
        theta = cmd + (theta0 - cmd) * math.exp(-t / tau_s)
        return f(x, ca.vertcat(theta, thrust), d)

    h, xk = dt / substeps, xa[:NX]
    for i in range(substeps):
        t0 = i * h
        k1 = fx(xk, t0)
        k2 = fx(xk + h / 2 * k1, t0 + h / 2)
        k3 = fx(xk + h / 2 * k2, t0 + h / 2)
        k4 = fx(xk + h * k3, t0 + h)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    theta_end = cmd + (theta0 - cmd) * math.exp(-dt / tau_s)
    return ca.Function("F_rk4_lag", [xa, u, d], [ca.vertcat(xk, theta_end)])
