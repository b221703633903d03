"""The project's own OCP solver (`riccati_ip`): the same optima as IPOPT on every OCP it takes
(Table I, the tuned preset's soft bounds; the 3-D OCP in test_controllers3d), from cold and
warm starts; clear failures on bad input; the fallback to fatrop where it does not apply.

Tolerances: both solvers stop at a scaled KKT error of 1e-6 (IPOPT here at 1e-10), so the
costs agree to ~1e-6 relative and the inputs to 100 x 1e-6 / R_min (the reduced problem's
smallest curvature is at least the input weight R_min; as test_solver_speed)."""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from controller_support import TEST_CACHE_DIR

from offboard.controllers import riccati_ip
from offboard.controllers.compile_cache import find_c_compiler
from offboard.controllers.ocp import Ocp, build_ocp
from offboard.controllers.ocp3d import Ocp3d
from offboard.controllers.options import PredictiveOptions
from offboard.controllers.solvers import solver_spec
from offboard.controllers.stagewise import StageLayout
from slung_load_model import ModelKind, Params, hover_input, load_params, state

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="riccati_ip needs a C compiler")

KKT_TOL = 1e-6


def _solver(ocp: Ocp | Ocp3d, **options: float) -> riccati_ip.RiccatiIpSolver:
    compiler = find_c_compiler()
    assert compiler is not None
    library = riccati_ip.build_library(ocp, TEST_CACHE_DIR, compiler)
    return riccati_ip.RiccatiIpSolver(
        library,
        ocp,
        riccati_ip.RiccatiOptions(**options),  # type: ignore[arg-type]
    )


def _ipopt(ocp: Ocp | Ocp3d) -> ca.Function:
    opts = {"ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}, "print_time": False}
    return ca.nlpsol("reference", "ipopt", ocp.nlp, opts)


def _planar_problem(ocp: Ocp, params: Params, x0: np.ndarray) -> dict[str, np.ndarray]:
    u = np.clip(hover_input(params.physics), ocp.u_min, ocp.u_max)
    xo = np.append(x0, 0.0)
    n = ocp.horizon_steps
    guess = ocp.pack(np.tile(xo, (n + 1, 1)), np.tile(u, (n, 1)))
    return {
        "x0": guess,
        "p": Ocp.parameters(xo, np.zeros(6), hover_input(params.physics)),
        "lbx": ocp.lbw,
        "ubx": ocp.ubw,
        "lbg": ocp.lbg,
        "ubg": ocp.ubg,
    }


STARTS = {
    "swing 75 deg": state(phi_rad=math.radians(75.0)),
    "swing -60 deg": state(phi_rad=math.radians(-60.0)),
    "offset and swing": state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(45.0)),
    "5 m step": state(x_m=5.0, phi_rad=math.radians(10.0)),  # the pitch bound active
}


@pytest.mark.parametrize("preset", ["paper", "tuned"])
@pytest.mark.parametrize("start", list(STARTS))
def test_cold_solves_reach_ipopts_optimum(preset: str, start: str) -> None:
    params = load_params(preset)
    ocp = build_ocp(ModelKind.SIMPLIFIED, params)
    assert riccati_ip.supports(ocp)
    args = _planar_problem(ocp, params, STARTS[start])
    reference = _ipopt(ocp)(**args)
    solver = _solver(ocp)
    ours = solver(**args)
    stats = solver.stats()
    assert stats["success"], stats["return_status"]
    f_ref = float(reference["f"])
    assert float(ours["f"][0]) == pytest.approx(f_ref, rel=10 * KKT_TOL)
    atol = 100 * KKT_TOL / min(params.mpc.r_diag)
    _, u_ours = ocp.unpack(ours["x"])
    _, u_ref = ocp.unpack(np.asarray(reference["x"]).ravel())
    np.testing.assert_allclose(u_ours, u_ref, atol=atol)
    # the constraints hold and the multipliers are IPOPT's (CasADi's signs)
    assert np.max(np.abs(ours["g"] - np.asarray(reference["g"]).ravel())) < 10 * KKT_TOL
    np.testing.assert_allclose(ours["lam_g"], np.asarray(reference["lam_g"]).ravel(), atol=0.05)


def test_a_warm_start_from_the_solution_is_a_newton_step() -> None:
    """Started from a solution with its multipliers (what the shifted plan gives each call),
    the solve stops within two iterations at the same optimum."""
    params = load_params("paper")
    ocp = build_ocp(ModelKind.SIMPLIFIED, params)
    args = _planar_problem(ocp, params, STARTS["swing 75 deg"])
    cold = _solver(ocp)(**args)
    warm_solver = _solver(ocp, mu_init=1e-7, bound_push=1e-6)
    warm = warm_solver(
        **{**args, "x0": cold["x"], "lam_x0": cold["lam_x"], "lam_g0": cold["lam_g"]}
    )
    stats = warm_solver.stats()
    assert stats["success"] and stats["warm_start"] and stats["iter_count"] <= 2, stats
    assert float(warm["f"][0]) == pytest.approx(float(cold["f"][0]), rel=10 * KKT_TOL)


def test_bad_input_fails_clearly_and_keeps_the_process() -> None:
    params = load_params("paper")
    ocp = build_ocp(ModelKind.SIMPLIFIED, params)
    args = _planar_problem(ocp, params, STARTS["swing 75 deg"])
    solver = _solver(ocp)
    p = args["p"].copy()
    p[4] = math.nan  # a non-finite swing angle
    out = solver(**{**args, "p": p})
    stats = solver.stats()
    assert not stats["success"] and stats["return_status"] == "Evaluation_Failed"
    assert math.isnan(float(out["f"][0]))
    limited = _solver(ocp, max_iter=1)
    limited(**args)
    assert limited.stats()["return_status"] == "Maximum_Iterations_Exceeded"
    with pytest.raises(KeyError, match="not an input"):
        solver(**{**args, "lam_p0": np.zeros(3)})
    with pytest.raises(ValueError, match="equalities"):
        solver(**{**args, "lbg": np.full(ocp.n_g, -1.0)})
    # and the next good call solves as before
    solver(**args)
    assert solver.stats()["success"]


def test_an_nlp_outside_the_stage_structure_is_refused() -> None:
    x = ca.SX.sym("x", 3 * 2 + 2)  # N = 3 stages of nx = 2, no input
    p = ca.SX.sym("p", 2)
    layout = StageLayout(2, 0, (0, 2), (2, 2))
    step = ca.Function(
        "F", [ca.SX.sym("x", 2), ca.SX.sym("u", 0), ca.SX.sym("d", 0)], [ca.SX.zeros(2)]
    )
    g = ca.vertcat(x[:2] - p, x[2:4], x[4:6], x[6:8])
    coupled = {"x": x, "p": p, "f": x[0] * x[7], "g": g}  # the cost couples x_0 and x_3
    with pytest.raises(ValueError, match="couples stages"):
        riccati_ip.evaluation(coupled, [step] * 3, layout)
    curved = {**coupled, "f": ca.sin(x[2])}  # its Hessian depends on w
    with pytest.raises(ValueError, match="quadratic cost"):
        riccati_ip.evaluation(curved, [step] * 3, layout)


def test_where_it_does_not_apply_the_default_is_fatrop(params: Params) -> None:
    paper = build_ocp(ModelKind.SIMPLIFIED, params)
    assert solver_spec(PredictiveOptions(), paper).name == "riccati_ip"
    # uncompiled (or without a C compiler) the solver does not exist: fatrop instead
    assert solver_spec(PredictiveOptions(compiled=False), paper).name == "fatrop"


def test_the_c_source_ships_with_the_package() -> None:
    source = riccati_ip.solver_source()
    assert "int rip_solve(" in source
    assert Path(riccati_ip.__file__).with_name(riccati_ip.SOURCE_NAME).is_file()


def _jumped_warm_start() -> tuple[
    Ocp, riccati_ip.Library, dict[str, np.ndarray], dict[str, np.ndarray]
]:
    """Table I's OCP, its library, a 5 m step problem, and that problem warm-started from the
    plan of another (a 75 deg swing): a start far from its solution."""
    params = load_params("paper")
    ocp = build_ocp(ModelKind.SIMPLIFIED, params)
    plan = _solver(ocp)(**_planar_problem(ocp, params, STARTS["swing 75 deg"]))
    jumped = _planar_problem(ocp, params, STARTS["5 m step"])
    warm = {**jumped, "x0": plan["x"], "lam_x0": plan["lam_x"], "lam_g0": plan["lam_g"]}
    compiler = find_c_compiler()
    assert compiler is not None
    return ocp, riccati_ip.build_library(ocp, TEST_CACHE_DIR, compiler), jumped, warm


def test_a_warm_start_that_does_not_converge_is_tried_again_cold() -> None:
    """A warm start far from the new problem's solution (a jump in the state) can jam the
    small barrier; the solver then starts again cold from the same guess, in the same call."""
    ocp, library, jumped, warm = _jumped_warm_start()
    jammed = riccati_ip.RiccatiOptions(mu_init=1e-7, bound_push=1e-6, max_iter=1)
    solver = riccati_ip.RiccatiIpSolver(library, ocp, jammed, retry=riccati_ip.RiccatiOptions())
    out = solver(**warm)
    stats = solver.stats()
    assert stats["success"] and stats["retried_cold"] and stats["iter_count"] > 1, stats
    reference = _ipopt(ocp)(**jumped)
    assert float(out["f"][0]) == pytest.approx(float(reference["f"]), rel=10 * KKT_TOL)
    # without a retry the same call reports the iteration limit
    alone = riccati_ip.RiccatiIpSolver(library, ocp, jammed)
    alone(**warm)
    assert alone.stats()["return_status"] == "Maximum_Iterations_Exceeded"
    assert not alone.stats()["retried_cold"]


def test_a_call_that_neither_attempt_converges_is_rescued_by_the_fallback() -> None:
    """What riccati_ip does not converge (warm, then cold) is solved by the fallback solver
    (IPOPT in the controllers) from the same start, and the statistics say so."""
    ocp, library, jumped, warm = _jumped_warm_start()
    one_step = riccati_ip.RiccatiOptions(max_iter=1)
    rescue = _ipopt(ocp)
    solver = riccati_ip.RiccatiIpSolver(
        library, ocp, one_step, retry=one_step, fallback=rescue, fallback_name="ipopt"
    )
    out = solver(**warm)
    stats = solver.stats()
    assert stats["success"] and stats["fallback"] == "ipopt" and stats["retried_cold"], stats
    assert "after riccati_ip: Maximum_Iterations_Exceeded" in stats["return_status"]
    reference = _ipopt(ocp)(**jumped)
    assert float(out["f"][0]) == pytest.approx(float(reference["f"]), rel=10 * KKT_TOL)
