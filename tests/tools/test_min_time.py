"""The physical limit (tools/min_time.py) against bounds computed independently of it.

- A bang-bang double integrator: x'' = u, |u| <= a, from (d, 0) to rest at 0 takes
  2 sqrt(d / a) exactly, and piecewise-constant inputs on an even grid represent the optimal
  switch (at t_f / 2) exactly, so the transcription must find it to IPOPT's tolerance.
- The 75 deg swing: refining the grid changes t_f by < 1 %, and the optimal inputs, flown
  through an independent integrator (scipy's adaptive RK45 on the model's xdot), end in the
  settled set (vehicle at rest, swing energy at most a 5 deg swing's).
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import min_rms_x
import min_time
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavlink_bridge.exit_codes import ExitCode
from slung_load_model import ModelKind, S, build_model, load_params, load_scenario

# IPOPT stops at a relative tolerance of 1e-8; 1e-6 leaves room for its scaling.
SOLVER_REL_TOL = 1e-6


@pytest.mark.parametrize(("distance_m", "accel_m_s2"), [(2.0, 1.0), (0.5, 3.0)])
def test_bang_bang_double_integrator(distance_m: float, accel_m_s2: float) -> None:
    problem = min_time.MinTimeProblem(
        f=lambda x, u: ca.vertcat(x[1], u[0]),
        x0=np.array([distance_m, 0.0]),
        u_min=np.array([-accel_m_s2]),
        u_max=np.array([accel_m_s2]),
        terminal_eq=lambda x: x,
        t_f_guess_s=1.0,
        rk4_substeps=1,
    )
    sol = min_time.best_of_starts(problem, 20, (0.5, 1.0, 4.0))
    assert sol.t_f_s == pytest.approx(2.0 * math.sqrt(distance_m / accel_m_s2),
                                      rel=SOLVER_REL_TOL)  # fmt: skip
    # bang-bang: full thrust toward 0 for the first half, full braking for the second
    assert np.allclose(sol.inputs[:10, 0], -accel_m_s2, atol=1e-5)
    assert np.allclose(sol.inputs[10:, 0], accel_m_s2, atol=1e-5)


def test_state_bound_is_respected_and_costs_time() -> None:
    """With |v| <= v_max the double integrator cruises: t = d / v + v / a (independent)."""
    d, a, v_max = 2.0, 1.0, 0.5
    problem = min_time.MinTimeProblem(
        f=lambda x, u: ca.vertcat(x[1], u[0]),
        x0=np.array([d, 0.0]),
        u_min=np.array([-a]),
        u_max=np.array([a]),
        terminal_eq=lambda x: x,
        x_min=np.array([-np.inf, -v_max]),
        x_max=np.array([np.inf, v_max]),
        rk4_substeps=1,
    )
    coarse, fine = min_time.refine(problem, (40, 160))
    exact = d / v_max + v_max / a
    assert np.max(np.abs(fine.states[:, 1])) <= v_max + 1e-6
    # the switches fall between nodes: the error shrinks with the grid
    assert abs(fine.t_f_s - exact) < abs(coarse.t_f_s - exact) + 1e-9
    assert fine.t_f_s == pytest.approx(exact, rel=0.01)


def _fly_open_loop(sol: min_time.MinTimeSolution) -> np.ndarray:
    """The optimal inputs through scipy's RK45 on the exact model (not the transcription)."""
    model = build_model(ModelKind.EXACT, load_params().physics)
    x = sol.states[0]
    for k in range(sol.nodes):
        u = sol.inputs[k]
        run = solve_ivp(lambda _t, xv, u=u: model.xdot(xv, u), (sol.t_s[k], sol.t_s[k + 1]), x,
                        rtol=1e-10, atol=1e-10)  # fmt: skip
        x = run.y[:, -1]
    return x


def test_damping_limit_converges_and_really_settles() -> None:
    params, scenario = load_params(), load_scenario("damping")
    problem = min_time.slung_load_problem(params, scenario)
    sols = min_time.refine(problem, (30, 60))
    change = abs(sols[1].t_f_s - sols[0].t_f_s) / sols[1].t_f_s
    assert change < 0.01
    end = _fly_open_loop(sols[1])
    g, length = params.physics.gravity_m_s2, params.physics.cable_length_m
    energy = 0.5 * length**2 * end[S.OMEGA] ** 2 + g * length * (1 - math.cos(end[S.PHI]))
    limit = g * length * (1 - math.cos(math.radians(5.0)))
    # RK4 on the grid vs RK45: a small residual, far below the 5 deg swing's energy
    assert energy <= 1.05 * limit
    assert abs(end[S.VX]) < 0.02 and abs(end[S.VZ]) < 0.02

    bounded = min_time.refine(min_time.slung_load_problem(params, scenario, max_x_m=0.5), (30,))
    assert np.max(np.abs(bounded[0].states[:, S.X])) <= 0.5 + 1e-6
    assert bounded[0].t_f_s > sols[0].t_f_s  # a bound never makes the optimum faster


def test_cli(capsys: pytest.CaptureFixture[str]) -> None:
    assert min_time.main(["--nodes", "20,40"]) == ExitCode.OK
    out = capsys.readouterr().out
    assert "N =   40" in out and "minimum time:" in out
    assert min_time.main(["--scenario", "hover"]) == ExitCode.OK
    assert "minimum time: 0.000 s" in capsys.readouterr().out
    assert min_time.main(["--nodes", "x"]) == ExitCode.USAGE
    assert "--nodes" in capsys.readouterr().err
    assert min_time.main(["--scenario", "nope"]) == ExitCode.CONFIG
    assert "unknown scenario" in capsys.readouterr().err
    assert min_time.main(["--max-x-m", "-1"]) == ExitCode.USAGE
    # beside a controller: the hover LQR from 75 deg loops the load (docs/paper-reproduction.md)
    assert min_time.main(["--nodes", "20", "--controller", "lqr"]) == ExitCode.OK
    assert "lqr: settle never" in capsys.readouterr().out


# --- the step's limit: the least RMS x error (tools/min_rms_x.py, `--objective rms-x`) -------

# IPOPT stops at 1e-10 on J (the mean squared error): the RMS is exact to ~1e-8 relative; the
# interior-point iterate sits a little inside the input bounds, 1e-6 leaves room for that.
RMS_REL_TOL = 1e-6


def test_rms_first_order_known_answer() -> None:
    """x' = u, |u| <= a, x(0) = -d: |x(t)| >= max(0, d - a t) for every admissible input, and
    full speed to the reference meets that pointwise, so it is the optimum: J = d^3 / (3 a T).
    The switch (t = d / a = 2 s) is a node and the error is linear there, so RK4's quadrature
    (Simpson on a quadratic integrand) and the transcription represent it exactly."""
    d, a, horizon = 2.0, 1.0, 5.0
    problem = min_rms_x.TrackingProblem(
        f=lambda x, u: u[0], x0=np.array([-d]), u_min=np.array([-a]), u_max=np.array([a]),
        error=lambda x: x[0], horizon_s=horizon, u_guess=np.array([0.0]), rk4_substeps=1,
    )  # fmt: skip
    sol = min_rms_x.refine(problem, (10,))[0]
    assert sol.rms == pytest.approx(math.sqrt(d**3 / (3 * a * horizon)), rel=RMS_REL_TOL)
    assert np.allclose(sol.inputs[:4, 0], a, atol=1e-5)  # full speed for d / a = 4 intervals
    assert np.allclose(sol.states[4:, 0], 0.0, atol=1e-5)  # then on the reference


def _double_integrator_cost(u: np.ndarray, d: float, h: float) -> float:
    """Exact integral of x^2 for x'' = u_k piecewise constant from (-d, 0) (polynomials)."""
    x, v, total = -d, 0.0, 0.0
    for uk in u:
        poly = np.polynomial.Polynomial([x, v, uk / 2])
        total += float((poly**2).integ()(h))
        x, v = x + v * h + uk * h**2 / 2, v + uk * h
    return total


def test_rms_double_integrator_matches_independent_scipy() -> None:
    """x'' = u, |u| <= a: the cost is a convex quadratic in the inputs (linear dynamics), so
    the coarse-grid optimum is unique; scipy's SLSQP on the exact polynomial integral of the
    same piecewise-constant inputs must find the same one. RK4's quadrature error on the
    quartic integrand is h^5 / 2880 * 6 a^2 per sub-step: ~1e-9 here, below the tolerance."""
    from scipy.optimize import minimize

    d, a, horizon, nodes = 2.0, 1.5, 4.0, 8
    h = horizon / nodes
    problem = min_rms_x.TrackingProblem(
        f=lambda x, u: ca.vertcat(x[1], u[0]), x0=np.array([-d, 0.0]), u_min=np.array([-a]),
        u_max=np.array([a]), error=lambda x: x[0], horizon_s=horizon, u_guess=np.array([0.0]),
        rk4_substeps=8,
    )  # fmt: skip
    sol = min_rms_x.refine(problem, (nodes,))[0]
    ref = minimize(lambda u: _double_integrator_cost(u, d, h), np.zeros(nodes),
                   method="SLSQP", bounds=[(-a, a)] * nodes,
                   options={"ftol": 1e-14, "maxiter": 500})  # fmt: skip
    assert ref.success
    assert sol.rms == pytest.approx(math.sqrt(ref.fun / horizon), rel=1e-5)
    assert np.allclose(sol.inputs[:, 0], ref.x, atol=1e-3)


def test_step_limit_converges_and_the_swing_bound_holds_between_nodes() -> None:
    params, scenario = load_params(), load_scenario("step")
    problem = min_rms_x.step_limit_problem(params, scenario, max_swing_deg=20.0)
    coarse, fine = min_rms_x.refine(problem, (25, 50))
    assert abs(fine.rms - coarse.rms) / fine.rms < 0.01
    assert np.max(np.abs(np.degrees(fine.states[:, S.PHI]))) <= 20.0 + 1e-6
    # re-flown with scipy's RK45 (not the transcription): the same RMS, and between the nodes
    # the swing can only exceed the bound by the curvature of phi over half an interval,
    # h^2 / 8 max|phi''| (phi'' from the omega differences on the grid)
    flown = min_rms_x.resimulate(problem, fine)
    assert flown.rms == pytest.approx(fine.rms, rel=1e-3)
    h = problem.horizon_s / fine.nodes
    phi_dd = np.max(np.abs(np.diff(fine.states[:, S.OMEGA]))) / h
    assert flown.max_abs_phi_deg <= 20.0 + math.degrees(h**2 / 8 * phi_dd)
    assert (
        flown.max_abs_phi_deg - 20.0 < min_rms_x.resimulate(problem, coarse).max_abs_phi_deg - 20.0
    )
    # a bound never helps: the unbounded optimum is lower, and swings further
    free = min_rms_x.solve_tracking(min_rms_x.step_limit_problem(params, scenario), 25)
    assert free.rms < coarse.rms
    assert np.max(np.abs(np.degrees(free.states[:, S.PHI]))) > 20.0


def test_step_limit_with_the_pitch_lag_is_slower() -> None:
    """Ideal pitch can fly any lagged pitch trajectory (it stays within the bounds), so the
    lag can only raise the limit; the lag state starts level and follows its command."""
    params, scenario = load_params(), load_scenario("step")
    tau = params.mpc.attitude_lag_s
    lagged = min_rms_x.step_limit_problem(params, scenario, max_swing_deg=20.0, lag_s=tau)
    ideal = min_rms_x.step_limit_problem(params, scenario, max_swing_deg=20.0)
    assert len(lagged.x0) == len(ideal.x0) + 1 and lagged.x0[-1] == 0.0
    # one start each (from hover): every start reaches the same optimum (the tool prints it)
    sol_lag = min_rms_x.solve_tracking(lagged, 20)
    sol_ideal = min_rms_x.solve_tracking(ideal, 20)
    assert sol_lag.rms > sol_ideal.rms
    flown = min_rms_x.resimulate(lagged, sol_lag)
    assert flown.rms == pytest.approx(sol_lag.rms, rel=1e-3)


def test_rms_x_cli(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    argv = ["--scenario", "step", "--objective", "rms-x", "--max-swing-deg", "20"]
    assert min_time.main([*argv, "--nodes", "10,20"]) == ExitCode.OK
    out = capsys.readouterr().out
    assert "N =   20" in out and "least RMS x:" in out and "|phi| <= 20 deg" in out
    assert min_time.main(["--max-swing-deg", "20"]) == ExitCode.USAGE  # needs rms-x
    assert "--objective rms-x" in capsys.readouterr().err
    assert min_time.main([*argv[:4], "--max-swing-deg", "-5"]) == ExitCode.USAGE
    assert min_time.main([*argv[:4], "--max-z-m", "0"]) == ExitCode.USAGE
    assert min_time.main([*argv, "--max-x-m", "0.5"]) == ExitCode.USAGE
    assert min_time.main([*argv, "--random-starts", "-1"]) == ExitCode.USAGE
    assert min_time.main(["--random-starts", "2"]) == ExitCode.USAGE  # needs rms-x
    capsys.readouterr()
    # a swing that starts outside the bound cannot be held inside it: said before solving
    assert min_time.main(["--objective", "rms-x", "--max-swing-deg", "20"]) == ExitCode.CONFIG
    assert "outside the 20 deg bound" in capsys.readouterr().err
    moving = tmp_path / "moving.toml"
    moving.write_text(
        'name = "moving"\ndescription = "a reference that moves inside the window"\n'
        "duration_s = 10.0\n[initial_state]\nphi_deg = 0.0\n"
        "[[reference]]\nt_s = 0.0\nx_m = 0.0\nz_m = 0.0\n"
        "[[reference]]\nt_s = 3.0\nx_m = 1.0\nz_m = 0.0\n"
        "[metrics]\nstart_s = 1.0\nend_s = 6.0\n"
    )
    assert min_time.main(["--scenario", str(moving), "--objective", "rms-x"]) == ExitCode.CONFIG
    assert "moves inside the window" in capsys.readouterr().err


def test_random_starts_are_seeded_and_within_the_bounds() -> None:
    problem = min_rms_x.step_limit_problem(load_params(), load_scenario("step"))
    starts = min_rms_x.start_inputs(problem, 10, random_starts=3, seed=7)
    again = min_rms_x.start_inputs(problem, 10, random_starts=3, seed=7)
    assert len(starts) == 5 + 3
    assert all(np.array_equal(a, b) for a, b in zip(starts, again, strict=True))
    assert not np.array_equal(starts[-1], min_rms_x.start_inputs(problem, 10, 3, seed=8)[-1])
    for u in starts:
        assert u.shape == (10, 2)
        assert np.all(u >= problem.u_min) and np.all(u <= problem.u_max)
