"""The constraint Jacobian and the Lagrangian Hessian of a multiple-shooting NLP, stage by stage.

CasADi differentiates an SX NLP as one expression graph: the generated C code of the Lagrangian
Hessian repeats the same RK4 derivative once per interval, straight-line. For the 3-D
prediction model that is ~730 000 instructions, several megabytes of machine code that no
instruction cache holds, so every evaluation streams its code from memory. Here the derivatives
of ONE interval are SX functions (what CasADi would compute for that interval, ~46 000
instructions for the Hessian), mapped over the horizon (a loop in C), and the NLP's Jacobian
and Hessian are assembled from their blocks. The functions are the exact derivatives, equal to
CasADi's own to rounding (tests/offboard/test_stagewise.py), and are handed to the solver under
the names it looks up (`nlp_jac_g`, `nlp_hess_l`), so the solver's iterations do not change.

Layout (ocp3d's): w = [x_0, u_0, s_0, x_1, u_1, s_1, ..., x_N] (stage size nz = nx + nu + ns,
ns slacks per stage, none without soft bounds); g = [x_0 - p_x0, x_1 - F_0(x_0, u_0, d), c_0,
..., x_N - F_{N-1}(x_{N-1}, u_{N-1}, d), c_{N-1}], the disturbance d read from p and held over
the horizon, c_k the stage's n_path path rows (the soft bounds), which must be linear in w (their
Jacobian is a constant and they add nothing to the Hessian; checked); the cost f is any function
of (w, p) whose Hessian does not depend on w (a quadratic cost: its Hessian is a constant,
lam_f times it). Without path rows the functions are those of the layout without slacks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class StageLayout:
    """Where the stages sit in w and p."""

    nx: int
    nu: int
    x0_index: tuple[int, int]  # [start, stop) of x_0 in p
    d_index: tuple[int, int]  # [start, stop) of the disturbance in p
    ns: int = 0  # slack variables per stage (after the inputs)
    n_path: int = 0  # path rows per stage (after the gap-closing rows), linear in w

    @property
    def nz(self) -> int:
        return self.nx + self.nu + self.ns


def stage_derivative_functions(
    step: ca.Function, layout: StageLayout
) -> tuple[ca.Function, ca.Function]:
    """(jacobian, hessian) of one interval: (x, u, d) -> (F, dF/dz) and
    (x, u, mu, d) -> (grad_z mu.F, hess_z mu.F), z = [x; u]."""
    nd = layout.d_index[1] - layout.d_index[0]
    x, u = ca.SX.sym("x", layout.nx), ca.SX.sym("u", layout.nu)
    d, mu = ca.SX.sym("d", nd), ca.SX.sym("mu", layout.nx)
    z = ca.vertcat(x, u)
    f = step(x, u, d)
    jac = ca.Function("stage_jac", [x, u, d], [f, ca.jacobian(f, z)])
    hess, grad = ca.hessian(ca.dot(mu, f), z)
    return jac, ca.Function("stage_hess", [x, u, mu, d], [grad, hess])


def equal_runs(items: Sequence[ca.Function]) -> list[tuple[int, int]]:
    """[start, stop) of each run of consecutive equal step functions (one map each)."""
    runs: list[tuple[int, int]] = []
    start = 0
    for k in range(1, len(items) + 1):
        if k == len(items) or items[k] is not items[start]:
            runs.append((start, k))
            start = k
    return runs


def mapped_stage_derivatives(
    steps: Sequence[ca.Function],
    layout: StageLayout,
    xs: ca.MX,
    us: ca.MX,
    mus: ca.MX,
    d: ca.MX,
) -> list[tuple[ca.MX, ca.MX, ca.MX, ca.MX]]:
    """Per run of equal step functions (`equal_runs`): (F, dF/dz, grad_z mu.F, hess_z mu.F)
    of its intervals, each a map over the run (the loop in C): the columns of xs, us, mus
    (nx, nu, nx rows; one column per interval), d held over the horizon."""
    out = []
    for start, stop in equal_runs(steps):
        jac_fn, hess_fn = stage_derivative_functions(steps[start], layout)
        m = stop - start
        ds = ca.repmat(d, 1, m)
        f_k, jac_k = jac_fn.map(m)(xs[:, start:stop], us[:, start:stop], ds)
        g_k, hess_k = hess_fn.map(m)(xs[:, start:stop], us[:, start:stop], mus[:, start:stop], ds)
        out.append((f_k, jac_k, g_k, hess_k))
    return out


def stagewise_derivatives(
    nlp: dict[str, ca.SX], steps: Sequence[ca.Function], layout: StageLayout
) -> dict[str, ca.Function]:
    """`nlp_jac_g` and `nlp_hess_l` of the NLP, built stage by stage (see module docstring)."""
    nx, nu, ns, nz, n = layout.nx, layout.nu, layout.ns, layout.nz, len(steps)
    n_path = layout.n_path
    n_w, n_p = int(nlp["x"].numel()), int(nlp["p"].numel())
    n_g = nx * (n + 1) + n * n_path
    assert n_w == n * nz + nx and int(nlp["g"].numel()) == n_g, "not ocp3d's layout"
    w, p = ca.MX.sym("x", n_w), ca.MX.sym("p", n_p)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
    stages = ca.reshape(w[: n * nz], nz, n)  # column k: z_k = [x_k; u_k; s_k]
    xs, us = stages[:nx, :], stages[nx : nx + nu, :]
    x_next = ca.horzcat(xs[:, 1:], w[n * nz :])  # x_1 .. x_N
    d = p[layout.d_index[0] : layout.d_index[1]]
    # rows of g: x_0's, then per stage nx gap-closing rows and n_path path rows
    dynamic_rows = np.concatenate(
        [np.arange(nx), *[nx + k * (nx + n_path) + np.arange(nx) for k in range(n)]]
    )
    path_rows = np.array(
        [nx + k * (nx + n_path) + nx + j for k in range(n) for j in range(n_path)], dtype=int
    )
    lam_dyn = lam_g[dynamic_rows.tolist()] if n_path else lam_g
    # g_{k+1} = x_{k+1} - F_k: the multiplier of F_k is -lam
    mu = -ca.reshape(lam_dyn[nx:], nx, n)

    def padded(block: ca.MX, rows: int) -> ca.MX:
        """A block over [x; u], widened by zero columns for the stage's slacks."""
        return block if ns == 0 else ca.horzcat(block, ca.MX(rows, ns))

    f_parts, jac_blocks, grad_parts, hess_blocks = [], [], [], []
    for f_k, jac_k, g_k, hess_k in mapped_stage_derivatives(steps, layout, xs, us, mu, d):
        f_parts.append(f_k)
        jac_blocks += [padded(b, nx) for b in ca.horzsplit(jac_k, nx + nu)]
        grad_parts += (
            [ca.vertcat(c, ca.MX(ns, 1)) for c in ca.horzsplit(g_k, 1)] if ns else [ca.vec(g_k)]
        )
        hess_blocks += [
            b if ns == 0 else ca.diagcat(b, ca.MX(ns, ns)) for b in ca.horzsplit(hess_k, nx + nu)
        ]

    x0 = p[layout.x0_index[0] : layout.x0_index[1]]
    g_dyn = ca.vertcat(w[:nx] - x0, ca.vec(x_next - ca.horzcat(*f_parts)))
    # the linear part of the gap-closing rows: +I at x_0 (row block 0) and at x_{k+1}
    n_dyn = nx * (n + 1)
    linear = np.zeros((n_dyn, n_w))
    for k in range(n + 1):
        linear[k * nx : (k + 1) * nx, k * nz : k * nz + nx] = np.eye(nx)
    linear_dm = ca.DM(ca.sparsify(ca.DM(linear)))
    dynamics = ca.vertcat(ca.MX(nx, n_w), ca.horzcat(-ca.diagcat(*jac_blocks), ca.MX(n * nx, nx)))
    jac_dyn = dynamics + linear_dm

    xs_sx, ps_sx = nlp["x"], nlp["p"]
    grad_f = ca.Function("cost_gradient", [xs_sx, ps_sx], [ca.gradient(nlp["f"], xs_sx)])
    hess_f = ca.hessian(nlp["f"], xs_sx)[0]
    if ca.depends_on(hess_f, ca.vertcat(xs_sx, ps_sx)):
        raise ValueError("stagewise_derivatives needs a cost with a constant Hessian")
    hess_f_dm = ca.DM(ca.Function("cost_hessian", [], [hess_f])()["o0"])
    grad = (
        lam_f * grad_f(w, p)
        + ca.mtimes(linear_dm.T, lam_dyn)
        + ca.vertcat(*grad_parts, ca.MX(nx, 1))
    )
    if n_path:
        # the path rows: their values from the NLP itself, their Jacobian a constant
        c_sx = nlp["g"][path_rows.tolist()]
        jac_c_sx = ca.jacobian(c_sx, xs_sx)
        if ca.depends_on(jac_c_sx, ca.vertcat(xs_sx, ps_sx)):
            raise ValueError("stagewise_derivatives needs path rows linear in w")
        jac_c = ca.DM(ca.Function("path_jacobian", [], [jac_c_sx])()["o0"])
        c = ca.Function("path_rows", [xs_sx, ps_sx], [c_sx])(w, p)
        order = np.argsort(np.concatenate([dynamic_rows, path_rows]), kind="stable").tolist()
        g = ca.vertcat(g_dyn, c)[order]
        jac = ca.vertcat(jac_dyn, jac_c)[order, :]
        grad += ca.mtimes(jac_c.T, lam_g[path_rows.tolist()])
    else:
        g, jac = g_dyn, jac_dyn
    jac_g = ca.Function("nlp_jac_g", [w, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])
    hess = lam_f * hess_f_dm + ca.diagcat(*hess_blocks, ca.MX(nx, nx))
    hess_l = ca.Function(
        "nlp_hess_l",
        [w, p, lam_f, lam_g],
        [grad, hess],
        ["x", "p", "lam_f", "lam_g"],
        ["grad_gamma_x", "hess_gamma_x_x"],
    )
    return {"nlp_jac_g": jac_g, "nlp_hess_l": hess_l}
