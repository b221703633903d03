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

import casadi as ca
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
