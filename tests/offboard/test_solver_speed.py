"""Issue 13's solver speed: how the default solver is configured and called.

- fatrop's initial barrier follows the OCP's inequalities (1e-7 when the only ones are variable
  bounds: Table I, the 3-D OCP; the earlier 1e-3 with soft state bounds: the tuned preset), and
  an explicit `mu_init` still wins;
- the default's (riccati_ip) solutions along a warm-started closed loop are IPOPT's within the
  solver tolerance, and so are the previous default's (fatrop, still selectable);
- the nlpsol called through its buffers (`BufferedSolver`) returns the nlpsol's own numbers,
  bit for bit, with each call's own statistics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from controller_support import compiled_controller, uncompiled_controller

from offboard.controller_api import Reference, Reference3d, SolveStatus
from offboard.controllers import Predictive3dController, make_controller, make_controller3d
from offboard.controllers.ocp import Ocp, build_ocp
from offboard.controllers.ocp3d import build_ocp3d
from offboard.controllers.options import PredictiveOptions
from offboard.controllers.solvers import (
    MU_INIT_INPUT_BOUNDS_ONLY,
    MU_INIT_WITH_PATH_BOUNDS,
    BufferedSolver,
    default_mu_init,
    solver_spec,
)
from slung_load_model import ModelKind, Params, build_model, load_params, rk4_step, state
from slung_load_model.layout3d import exact_to_angles, planar_to_exact


def test_the_barrier_start_follows_the_ocps_inequalities(params: Params) -> None:
    paper = build_ocp(ModelKind.SIMPLIFIED, params)
    tuned = build_ocp(ModelKind.SIMPLIFIED, load_params("tuned"))
    three_d = build_ocp3d(ModelKind.SIMPLIFIED, params)
    assert all(paper.equality) and all(three_d.equality) and not all(tuned.equality)
    assert default_mu_init(paper) == default_mu_init(three_d) == MU_INIT_INPUT_BOUNDS_ONLY
    assert default_mu_init(tuned) == MU_INIT_WITH_PATH_BOUNDS
    # what reaches fatrop, and an explicit option before the default
    fatrop = PredictiveOptions(solver="fatrop")
    default = solver_spec(fatrop, paper).options["fatrop"]
    explicit = solver_spec(PredictiveOptions("fatrop", mu_init=1e-3), paper).options["fatrop"]
    assert default["mu_init"] == 1e-7 and explicit["mu_init"] == 1e-3
    assert solver_spec(fatrop, tuned).options["fatrop"]["mu_init"] == 1e-3
    # a cold start (no plan) starts at 1e-3 whatever the OCP; an explicit mu_init is used for
    # both, and OCPs that start at 1e-3 anyway need no second solver
    cold = solver_spec(fatrop, paper).cold_options
    assert cold is not None and cold["fatrop"]["mu_init"] == 1e-3
    assert solver_spec(PredictiveOptions("fatrop", mu_init=1e-7), paper).cold_options is None
    assert solver_spec(fatrop, tuned).cold_options is None


def test_a_cold_start_far_from_hover_converges(params: Params) -> None:
    """The 3-D damping start (75 deg, from the hover guess) fails with the small barrier (15
    iterations, then 155 on the next call); the cold-start solver solves it, and the calls
    after it, from the plan, take the warm-start solver."""
    ctrl = make_controller3d("nmpc3d", params)
    assert isinstance(ctrl, Predictive3dController)
    ref = Reference3d.hover_at(params)
    x = exact_to_angles(planar_to_exact(state(phi_rad=math.radians(75.0))))
    first = ctrl.step(0.0, x, ref)
    assert first.diagnostics.status is SolveStatus.OK, first.diagnostics.message
    assert ctrl._last_solver is ctrl._built.for_start(warm=False) is not ctrl._built.function
    second = ctrl.step(0.02, x, ref)
    assert second.diagnostics.status is SolveStatus.OK
    assert ctrl._last_solver is ctrl._built.function
    assert second.diagnostics.iterations < first.diagnostics.iterations


@pytest.mark.slow
def test_default_and_previous_default_equal_ipopt_along_a_closed_loop(params: Params) -> None:
    """Fly the default NMPC (riccati_ip) at 50 Hz from three swings (warm-started solves, as in
    flight); at every fifth call the default, the previous default (fatrop, warm-started along
    its own copy of the loop) and IPOPT (cold, tol 1e-10) solve the same state and pitch."""
    new = compiled_controller("nmpc")
    assert new.spec.name == "riccati_ip"
    previous = make_controller("nmpc", params, solver="fatrop")
    ipopt = uncompiled_controller("nmpc", solver="ipopt", tol=1e-10)
    ref = Reference.hover_at(params)
    dt = 0.02
    plant = rk4_step(build_model(ModelKind.EXACT, params.physics).f, dt, 4)
    # the KKT tolerance 1e-6 (both solvers) bounds the solution's error by it over the reduced
    # problem's
    # smallest curvature, at least R_min = 0.1 in u (as test_nmpc_first_input_matches_ipopt)
    atol = 100 * 1e-6 / min(params.mpc.r_diag)
    checked = 0
    for x0 in (
        state(phi_rad=math.radians(75.0)),
        state(phi_rad=math.radians(-60.0)),
        state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(45.0)),
    ):
        new.reset()
        previous.reset()
        x, theta = x0.copy(), 0.0
        for i in range(31):
            a = new.step(i * dt, x, ref, theta_rad=theta)
            b = previous.step(i * dt, x, ref, theta_rad=theta)
            assert a.diagnostics.status is SolveStatus.OK, a.diagnostics.message
            assert b.diagnostics.status is SolveStatus.OK, b.diagnostics.message
            if i % 5 == 0:
                ipopt.reset()
                c = ipopt.step(i * dt, x, ref, theta_rad=theta)
                assert c.diagnostics.status is SolveStatus.OK
                for out in (a, b):
                    np.testing.assert_allclose(
                        out.command.as_array(), c.command.as_array(), atol=atol
                    )
                    assert out.diagnostics.cost == pytest.approx(c.diagnostics.cost, rel=atol)
                checked += 1
            u = a.command.as_array()
            # the pitch follows the command through the modelled lag (the plant here has none)
            theta = u[0] + (theta - u[0]) * math.exp(-dt / params.mpc.attitude_lag_s)
            x = np.asarray(plant(x, u, np.zeros(3)), dtype=float).ravel()
    assert checked == 3 * 7


def test_the_buffered_call_is_the_nlpsols_own(params: Params) -> None:
    ctrl = uncompiled_controller("nmpc")
    ref = Reference.hover_at(params)
    assert ctrl.step(0.0, state(phi_rad=0.8), ref).diagnostics.status is SolveStatus.OK
    ocp, plan = ctrl.ocp, ctrl._plan
    assert plan is not None
    buffered = ctrl._built.function
    assert isinstance(buffered, BufferedSolver)
    args = {
        "x0": plan.w,
        "p": Ocp.parameters(np.append(state(phi_rad=0.7), 0.1), ref.state, ref.input),
        "lbx": ocp.lbw,
        "ubx": ocp.ubw,
        "lbg": ocp.lbg,
        "ubg": ocp.ubg,
        "lam_x0": plan.lam_w,
        "lam_g0": plan.lam_g,
    }
    direct = buffered.function(**args)
    direct_stats = buffered.function.stats()
    for _ in range(2):  # twice: the statistics are each call's own, not a running total
        got = buffered(**args)
        stats = buffered.stats()
        for name in ("x", "f", "g", "lam_x", "lam_g"):
            np.testing.assert_array_equal(got[name], np.asarray(direct[name]).ravel())
        assert stats["iter_count"] == direct_stats["iter_count"] > 0
        assert stats["success"] and stats["return_status"] == direct_stats["return_status"]
        for key in ("n_call_nlp_hess_l", "n_call_nlp_jac_g", "n_call_nlp_g"):
            assert stats[key] == direct_stats[key] > 0, key
        assert stats["t_wall_total"] > stats["t_wall_nlp_hess_l"] > 0.0
    # an argument left out takes the nlpsol's default (here: no bounds on w at all), as a call
    # of the nlpsol without it does
    loose = {k: v for k, v in args.items() if k not in ("lbx", "ubx")}
    np.testing.assert_array_equal(
        buffered(**loose)["x"], np.asarray(buffered.function(**loose)["x"]).ravel()
    )
    with pytest.raises(KeyError, match="lbw"):
        buffered(lbw=ocp.lbw)
