"""The step's physical limit: the least RMS position error any controller can reach.

`python tools/min_time.py --scenario step --objective rms-x [--max-swing-deg 20] [--pitch-lag]`
(docs/campaigns.md, "The physical limit").

The problem, over the scenario's metric window [t_0, t_1] (the step: 1-6 s):

    min  J = 1 / (t_1 - t_0) * integral_{t_0}^{t_1} (x - x_ref)^2 dt    (RMS x = sqrt(J))
    s.t. the EXACT planar model (what the plant integrates), no disturbance,
         x(t_0) = the scenario's state at the window start relative to the reference then
         (a scenario whose window starts later than 0 s must start at rest with the load
         hanging: it hovers there until the event),
         |theta_cmd| <= the pitch limit, T within (1 -/+ margin) M g (the controllers' bounds),
         pitch ideal (theta = theta_cmd) or, with `lag_s` > 0, first order:
         theta' = (theta_cmd - theta) / lag_s, theta(t_0) = 0,
         optionally |phi| <= the swing bound at every node.

Nothing is asked of the state at t_1: the metric ignores what comes after its window.
Transcription: direct multiple shooting on N uniform intervals, piecewise-constant inputs,
RK4 with sub-steps, the integral as an extra quadrature state integrated by the same RK4;
IPOPT. Each finer grid is warm-started from the one before. The swing bound holds at the
nodes; `resimulate` flies the optimal inputs through scipy's adaptive integrator to measure
the swing between them (it shrinks as the grid is refined).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from offboard.controllers import input_bounds
from slung_load_model import (
    FloatArray,
    ModelKind,
    Params,
    S,
    Scenario,
    build_model,
    hover_input,
)
from slung_load_model.layout import ND, NX

IPOPT_TOL = 1e-10  # on J ~ 0.5 m^2: RMS x exact to far below the 1 % refinement test
SUBSTEP_PER_LAG = 0.5  # with a pitch lag, RK4 sub-steps no longer than half the lag


@dataclass(frozen=True)
class TrackingProblem:
    """min 1 / T * integral_0^T error(x)^2 dt over x' = f(x, u), x(0) = x0,
    u_min <= u <= u_max, path_le(x_k) <= 0 at the nodes k = 1..N (if given)."""

    f: Callable[[Any, Any], Any]  # (x, u) -> xdot on CasADi MX or DM
    x0: FloatArray
    u_min: FloatArray
    u_max: FloatArray
    error: Callable[[Any], Any]  # x -> the scalar tracking error
    horizon_s: float
    u_guess: FloatArray
    path_le: Callable[[Any], Any] | None = None
    rk4_substeps: int = 2


@dataclass(frozen=True)
class TrackingSolution:
    """One solved grid: the least RMS error and the optimal trajectory on it."""

    nodes: int
    rms: float
    t_s: FloatArray  # (N + 1,) from the window start
    states: FloatArray  # (N + 1, nx)
    inputs: FloatArray  # (N, nu), input k held over [t_k, t_k+1)
    iterations: int
    solve_s: float


def _rk4(problem: TrackingProblem, x: Any, q: Any, u: Any, h: float) -> tuple[Any, Any]:
    """One RK4 step of (x, q) with q' = error(x)^2."""

    def rhs(xv: Any) -> tuple[Any, Any]:
        return problem.f(xv, u), problem.error(xv) ** 2

    k1, c1 = rhs(x)
    k2, c2 = rhs(x + h / 2 * k1)
    k3, c3 = rhs(x + h / 2 * k2)
    k4, c4 = rhs(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), q + h / 6 * (c1 + 2 * c2 + 2 * c3 + c4)


def solve_tracking(
    problem: TrackingProblem, nodes: int, guess: TrackingSolution | None = None
) -> TrackingSolution:
    """Multiple shooting on `nodes` intervals; raises RuntimeError if IPOPT does not converge."""
    nx, nu = len(problem.x0), len(problem.u_min)
    opti = ca.Opti()
    xs = opti.variable(nx, nodes + 1)
    us = opti.variable(nu, nodes)
    h = problem.horizon_s / nodes / problem.rk4_substeps
    cost: Any = 0.0
    opti.subject_to(xs[:, 0] == problem.x0)
    for k in range(nodes):
        xk, qk = xs[:, k], ca.MX(0.0)
        for _ in range(problem.rk4_substeps):
            xk, qk = _rk4(problem, xk, qk, us[:, k], h)
        cost = cost + qk
        opti.subject_to(xs[:, k + 1] == xk)
        if problem.path_le is not None:
            opti.subject_to(problem.path_le(xs[:, k + 1]) <= 0)
    opti.minimize(cost / problem.horizon_s)
    opti.subject_to(opti.bounded(problem.u_min, us, problem.u_max))

    if guess is None:  # hold the guess input (hover): a dynamically consistent start
        opti.set_initial(xs, np.tile(problem.x0, (nodes + 1, 1)).T)
        opti.set_initial(us, np.tile(problem.u_guess, (nodes, 1)).T)
    else:  # the previous grid, resampled onto this one
        t_new = np.linspace(0.0, problem.horizon_s, nodes + 1)
        x_init = np.array([np.interp(t_new, guess.t_s, guess.states[:, i]) for i in range(nx)])
        k_old = np.minimum((t_new[:-1] / problem.horizon_s * guess.nodes).astype(int),
                           guess.nodes - 1)  # fmt: skip
        opti.set_initial(xs, x_init)
        opti.set_initial(us, guess.inputs[k_old].T)
    sol, solve_s = solve_with_ipopt(opti, nodes)
    return TrackingSolution(
        nodes=nodes,
        rms=math.sqrt(max(0.0, float(sol.value(cost / problem.horizon_s)))),
        t_s=np.linspace(0.0, problem.horizon_s, nodes + 1),
        states=np.asarray(sol.value(xs), dtype=float).reshape(nx, nodes + 1).T,
        inputs=np.asarray(sol.value(us), dtype=float).reshape(nu, nodes).T,
        iterations=int(opti.stats()["iter_count"]),
        solve_s=solve_s,
    )


def solve_with_ipopt(opti: Any, nodes: int, tol: float = IPOPT_TOL) -> tuple[Any, float]:
    """Solve a CasADi Opti problem with IPOPT (quiet): (solution, wall seconds);
    RuntimeError naming the grid and IPOPT's status when it does not converge. Shared with
    the minimum-time problem (tools/min_time.py, its own tolerance)."""
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"print_level": 0, "tol": tol, "max_iter": 3000, "sb": "yes"},
    )
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
    except RuntimeError as exc:
        status = opti.stats().get("return_status", "?")
        raise RuntimeError(f"IPOPT did not converge on {nodes} nodes ({status})") from exc
    return sol, time.perf_counter() - t0


def simulated_guess(problem: TrackingProblem, inputs: FloatArray) -> TrackingSolution:
    """A dynamically consistent first guess: `inputs` (N, nu) flown through the same RK4."""
    nodes = len(inputs)
    h = problem.horizon_s / nodes / problem.rk4_substeps
    x = ca.DM(problem.x0)
    q = ca.DM(0.0)
    xs = [np.asarray(problem.x0, dtype=float)]
    for k in range(nodes):
        for _ in range(problem.rk4_substeps):
            x, q = _rk4(problem, x, q, ca.DM(inputs[k]), h)
        xs.append(np.asarray(x, dtype=float).reshape(-1))
    return TrackingSolution(
        nodes, math.sqrt(float(q) / problem.horizon_s), np.linspace(0.0, problem.horizon_s,
        nodes + 1), np.array(xs), np.asarray(inputs, dtype=float), 0, 0.0,
    )  # fmt: skip


def start_inputs(problem: TrackingProblem, nodes: int, random_starts: int = 0,
                 seed: int = 0) -> list[FloatArray]:  # fmt: skip
    """The first guesses of `best_of_starts`: hover, pitch bang-bang toward the reference (full
    pitch for a, the opposite for a, then level) for a = 0.3, 0.6, 0.9 and 1.2 s, and
    `random_starts` input sequences drawn uniformly within the bounds (generator `seed`)."""
    t_mid = (np.arange(nodes) + 0.5) * problem.horizon_s / nodes
    toward = -math.copysign(1.0, float(problem.error(problem.x0)))
    out = [np.tile(problem.u_guess, (nodes, 1))]
    for a_s in (0.3, 0.6, 0.9, 1.2):
        u = np.tile(problem.u_guess, (nodes, 1))
        pitch = np.where(t_mid < a_s, 1.0, np.where(t_mid < 2 * a_s, -1.0, 0.0))
        u[:, 0] = toward * pitch * problem.u_max[0]
        out.append(u)
    rng = np.random.default_rng(seed)
    for _ in range(random_starts):
        out.append(rng.uniform(problem.u_min, problem.u_max, size=(nodes, len(problem.u_min))))
    return out


def best_of_starts(
    problem: TrackingProblem, nodes: int, random_starts: int = 0, seed: int = 0
) -> tuple[TrackingSolution, list[float]]:
    """The problem is not convex: solve from every `start_inputs` guess, keep the least RMS.
    Returns the best and the RMS each converged start reached (the spread of local optima)."""
    best: TrackingSolution | None = None
    reached, errors = [], []
    for u in start_inputs(problem, nodes, random_starts, seed):
        try:
            sol = solve_tracking(problem, nodes, simulated_guess(problem, u))
        except RuntimeError as exc:
            errors.append(str(exc))
            continue
        reached.append(sol.rms)
        if best is None or sol.rms < best.rms:
            best = sol
    if best is None:
        raise RuntimeError("; ".join(dict.fromkeys(errors)))  # each distinct failure once
    return best, reached


def refine(problem: TrackingProblem, nodes: Sequence[int]) -> list[TrackingSolution]:
    """The coarsest grid from several starts (`best_of_starts`), each finer grid warm-started
    from the one before."""
    out: list[TrackingSolution] = []
    for n in nodes:
        out.append(solve_tracking(problem, n, out[-1]) if out else best_of_starts(problem, n)[0])
    return out


def step_limit_problem(
    params: Params,
    scenario: Scenario,
    *,
    max_swing_deg: float | None = None,
    max_z_m: float | None = None,
    lag_s: float = 0.0,
) -> TrackingProblem:
    """The scenario's least-RMS-x problem (see the module docstring). The state is the planar
    model's, plus the actual pitch [rad] when `lag_s` > 0 (the input is then the command)."""
    window = scenario.metric_window
    x0 = np.array(scenario.initial_state, dtype=float)
    if window.start_s > 0.0 and np.any(np.abs(x0[[S.VX, S.VZ, S.PHI, S.OMEGA]]) > 0.0):
        raise ValueError(
            f"scenario {scenario.name!r}: its window starts at {window.start_s:g} s, so the "
            "rms-x limit needs it to start at rest with the load hanging"
        )
    x_ref, z_ref = scenario.reference_at(window.start_s)
    # the reference must hold over the window (the error is x - x_ref with one x_ref)
    probes = np.linspace(window.start_s, window.end_s, 101)
    if any(scenario.reference_at(float(t)) != (x_ref, z_ref) for t in probes):
        raise ValueError(f"scenario {scenario.name!r}: the reference moves inside the window")
    x0[S.X] -= x_ref
    x0[S.Z] -= z_ref
    model = build_model(ModelKind.EXACT, params.physics)
    zero_d = ca.DM.zeros(ND)
    u_min, u_max = (np.asarray(b, dtype=float) for b in input_bounds(params))
    horizon_s = window.end_s - window.start_s
    substeps = 2
    if lag_s > 0.0:
        substeps = max(2, math.ceil(horizon_s / 25 / (SUBSTEP_PER_LAG * lag_s)))

        def f(x: Any, u: Any) -> Any:
            theta = x[NX]
            xdot = model.f(x[:NX], ca.vertcat(theta, u[1]), zero_d)
            return ca.vertcat(xdot, (u[0] - theta) / lag_s)

        x0 = np.append(x0, 0.0)
    else:

        def f(x: Any, u: Any) -> Any:
            return model.f(x, u, zero_d)

    rows: list[Callable[[Any], Any]] = []
    if max_swing_deg is not None:
        if abs(x0[S.PHI]) > math.radians(max_swing_deg):
            raise ValueError(
                f"scenario {scenario.name!r}: the swing starts at "
                f"{math.degrees(abs(x0[S.PHI])):.1f} deg, outside the {max_swing_deg:g} deg bound"
            )
        bound_rad = math.radians(max_swing_deg)
        rows.append(lambda x: ca.vertcat(x[S.PHI] - bound_rad, -x[S.PHI] - bound_rad))
    if max_z_m is not None:
        rows.append(lambda x: ca.vertcat(x[S.Z] - max_z_m, -x[S.Z] - max_z_m))

    def path_le(x: Any) -> Any:
        return ca.vertcat(*(row(x) for row in rows))

    return TrackingProblem(
        f=f,
        x0=x0,
        u_min=u_min,
        u_max=u_max,
        error=lambda x: x[S.X],
        horizon_s=horizon_s,
        u_guess=np.asarray(hover_input(params.physics), dtype=float),
        path_le=path_le if rows else None,
        rk4_substeps=substeps,
    )


@dataclass(frozen=True)
class Resimulated:
    """The optimal inputs flown through scipy's adaptive integrator (not the transcription)."""

    rms: float  # RMS of the error, from the integral (quadrature state)
    max_abs_phi_deg: float  # over dense samples, between the nodes too
    final_state: FloatArray


def resimulate(
    problem: TrackingProblem, sol: TrackingSolution, samples_per_interval: int = 20
) -> Resimulated:
    """Fly `sol.inputs` from x0 with RK45 (rtol 1e-10) interval by interval."""
    nx = len(problem.x0)
    f = ca.Function("f", [x := ca.MX.sym("x", nx), u := ca.MX.sym("u", len(problem.u_min))],
                    [ca.vertcat(problem.f(x, u), problem.error(x) ** 2)])  # fmt: skip
    y = np.append(problem.x0, 0.0)
    max_phi = abs(float(y[S.PHI]))
    for k in range(sol.nodes):
        uk = sol.inputs[k]

        def rhs(_t: float, yv: FloatArray, uk: FloatArray = uk) -> FloatArray:
            return np.asarray(f(yv[:nx], uk), dtype=float).reshape(-1)

        t_eval = np.linspace(sol.t_s[k], sol.t_s[k + 1], samples_per_interval + 1)
        run = solve_ivp(rhs, (sol.t_s[k], sol.t_s[k + 1]), y, t_eval=t_eval,
                        rtol=1e-10, atol=1e-10)  # fmt: skip
        max_phi = max(max_phi, float(np.max(np.abs(run.y[S.PHI]))))
        y = run.y[:, -1]
    return Resimulated(
        rms=math.sqrt(max(0.0, float(y[nx]) / problem.horizon_s)),
        max_abs_phi_deg=math.degrees(max_phi),
        final_state=np.asarray(y[:nx], dtype=float),
    )
