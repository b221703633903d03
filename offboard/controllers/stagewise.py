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

Layout (ocp3d's): w = [x_0, u_0, x_1, u_1, ..., x_N] (stage size nz = nx + nu);
g = [x_0 - p_x0, x_1 - F_0(x_0, u_0, d), ..., x_N - F_{N-1}(x_{N-1}, u_{N-1}, d)], the
disturbance d read from p and held over the horizon; the cost f is any function of (w, p) whose
Hessian does not depend on w (a quadratic cost: its Hessian is a constant, lam_f times it).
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

    @property
    def nz(self) -> int:
        return self.nx + self.nu


def _stage_functions(step: ca.Function, layout: StageLayout) -> tuple[ca.Function, ca.Function]:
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


def _runs(items: Sequence[ca.Function]) -> list[tuple[int, int]]:
    """[start, stop) of each run of consecutive equal step functions (one map each)."""
    runs: list[tuple[int, int]] = []
    start = 0
    for k in range(1, len(items) + 1):
        if k == len(items) or items[k] is not items[start]:
            runs.append((start, k))
            start = k
    return runs


def stagewise_derivatives(
    nlp: dict[str, ca.SX], steps: Sequence[ca.Function], layout: StageLayout
) -> dict[str, ca.Function]:
    """`nlp_jac_g` and `nlp_hess_l` of the NLP, built stage by stage (see module docstring)."""
    nx, nz, n = layout.nx, layout.nz, len(steps)
    n_w, n_p = int(nlp["x"].numel()), int(nlp["p"].numel())
    n_g = nx * (n + 1)
    assert n_w == n * nz + nx and int(nlp["g"].numel()) == n_g, "not ocp3d's layout"
    w, p = ca.MX.sym("x", n_w), ca.MX.sym("p", n_p)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
    stages = ca.reshape(w[: n * nz], nz, n)  # column k: z_k = [x_k; u_k]
    xs, us = stages[:nx, :], stages[nx:, :]
    x_next = ca.horzcat(xs[:, 1:], w[n * nz :])  # x_1 .. x_N
    d = p[layout.d_index[0] : layout.d_index[1]]
    mu = -ca.reshape(lam_g[nx:], nx, n)  # g_{k+1} = x_{k+1} - F_k: the multiplier of F_k is -lam

    f_parts, jac_blocks, grad_parts, hess_blocks = [], [], [], []
    for start, stop in _runs(steps):
        jac_fn, hess_fn = _stage_functions(steps[start], layout)
        m = stop - start
        ds = ca.repmat(d, 1, m)
        f_k, jac_k = jac_fn.map(m)(xs[:, start:stop], us[:, start:stop], ds)
        g_k, hess_k = hess_fn.map(m)(xs[:, start:stop], us[:, start:stop], mu[:, start:stop], ds)
        f_parts.append(f_k)
        jac_blocks += ca.horzsplit(jac_k, nz)
        grad_parts.append(ca.vec(g_k))
        hess_blocks += ca.horzsplit(hess_k, nz)

    x0 = p[layout.x0_index[0] : layout.x0_index[1]]
    g = ca.vertcat(w[:nx] - x0, ca.vec(x_next - ca.horzcat(*f_parts)))
    # the linear part of g: +I at x_0 (row block 0) and at x_{k+1} (row block k + 1)
    linear = np.zeros((n_g, n_w))
    for k in range(n + 1):
        linear[k * nx : (k + 1) * nx, k * nz : k * nz + nx] = np.eye(nx)
    linear_dm = ca.DM(ca.sparsify(ca.DM(linear)))
    dynamics = ca.vertcat(ca.MX(nx, n_w), ca.horzcat(-ca.diagcat(*jac_blocks), ca.MX(n * nx, nx)))
    jac_g = ca.Function(
        "nlp_jac_g", [w, p], [g, dynamics + linear_dm], ["x", "p"], ["g", "jac_g_x"]
    )

    xs_sx, ps_sx = nlp["x"], nlp["p"]
    grad_f = ca.Function("cost_gradient", [xs_sx, ps_sx], [ca.gradient(nlp["f"], xs_sx)])
    hess_f = ca.hessian(nlp["f"], xs_sx)[0]
    if ca.depends_on(hess_f, ca.vertcat(xs_sx, ps_sx)):
        raise ValueError("stagewise_derivatives needs a cost with a constant Hessian")
    hess_f_dm = ca.DM(ca.Function("cost_hessian", [], [hess_f])()["o0"])
    grad = (
        lam_f * grad_f(w, p) + ca.mtimes(linear_dm.T, lam_g) + ca.vertcat(*grad_parts, ca.MX(nx, 1))
    )
    hess = lam_f * hess_f_dm + ca.diagcat(*hess_blocks, ca.MX(nx, nx))
    hess_l = ca.Function(
        "nlp_hess_l",
        [w, p, lam_f, lam_g],
        [grad, hess],
        ["x", "p", "lam_f", "lam_g"],
        ["grad_gamma_x", "hess_gamma_x_x"],
    )
    return {"nlp_jac_g": jac_g, "nlp_hess_l": hess_l}
