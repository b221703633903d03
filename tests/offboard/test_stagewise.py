"""The stage-wise derivatives of the 3-D OCP (`offboard.controllers.stagewise`) are CasADi's
own: the constraint Jacobian and the Lagrangian Hessian that fatrop would otherwise generate,
with the same sparsity and the same numbers to rounding, at random points (random primal,
parameters and multipliers), for both prediction models, with and without the attitude lag
on a non-uniform grid (several step functions: one map per run of equal intervals) and with the
tuned preset's soft state bounds (slack variables in every stage, path rows after each
gap-closing block)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from offboard.controllers.ocp3d import build_ocp3d
from offboard.controllers.stagewise import stagewise_derivatives
from slung_load_model import ModelKind, Params, default_params, load_params


def _variants() -> list[tuple[str, ModelKind, Params]]:
    p = default_params()
    return [
        ("nmpc3d", ModelKind.SIMPLIFIED, p),
        ("mpc3d", ModelKind.NO_LOAD, p),
        ("nmpc3d, no attitude lag", ModelKind.SIMPLIFIED, p.replace(mpc={"attitude_lag_s": 0.0})),
        ("nmpc3d, fine grid", ModelKind.SIMPLIFIED, p.replace(mpc={"fine_steps": 4})),
        ("nmpc3d, tuned: soft bounds", ModelKind.SIMPLIFIED, load_params("tuned")),
        (
            "mpc3d, one soft bound, fine grid",
            ModelKind.NO_LOAD,
            p.replace(limits={"swing_soft_limit_rad": 0.3}, mpc={"fine_steps": 3}),
        ),
    ]


@pytest.mark.parametrize(("label", "kind", "params"), _variants(), ids=lambda v: str(v))
def test_stagewise_derivatives_are_casadis(label: str, kind: ModelKind, params: Params) -> None:
    ocp = build_ocp3d(kind, params)
    ours = ocp.derivatives()
    options = {"structure_detection": "auto", "equality": ocp.equality, "expand": True}
    reference = ca.nlpsol("reference", "fatrop", ocp.nlp, options)
    rng = np.random.default_rng(7)
    for name in ("nlp_jac_g", "nlp_hess_l"):
        a, b = ours[name], reference.get_function(name)
        assert a.name_in() == b.name_in() and a.name_out() == b.name_out()
        for _ in range(3):
            args = [rng.standard_normal(b.nnz_in(i)) * 0.5 for i in range(b.n_in())]
            got, want = a.call(args), b.call(args)
            for i in range(b.n_out()):
                assert a.sparsity_out(i) == b.sparsity_out(i), (label, name, i)
                g = np.asarray(ca.densify(got[i]), dtype=float)
                w = np.asarray(ca.densify(want[i]), dtype=float)
                # the same operations in another order: rounding of the largest entries
                np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * (1.0 + np.abs(w).max()))


def test_a_cost_whose_hessian_depends_on_w_is_refused() -> None:
    """The stage-wise Hessian takes the cost's Hessian as a constant: a cost for which that is
    false must not silently get a wrong Hessian."""
    ocp = build_ocp3d(ModelKind.NO_LOAD, default_params())
    w = ocp.nlp["x"]
    nlp = {**ocp.nlp, "f": ocp.nlp["f"] + ca.sum1(w**4)}
    with pytest.raises(ValueError, match="constant Hessian"):
        stagewise_derivatives(nlp, ocp.step_functions, ocp.layout)
