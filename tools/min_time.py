"""The physical limit: the minimum time to a settled swing, as an optimal control problem.

    python tools/min_time.py --scenario damping                 # 75 deg swing, x free
    python tools/min_time.py --scenario damping --max-x-m 0.5   # with |x - x_ref| <= 0.5 m
    python tools/min_time.py --scenario step --objective rms-x --max-swing-deg 20 [--pitch-lag]

`--objective rms-x` solves the step's limit instead, the least RMS of x - x_ref over the
metric window (tools/min_rms_x.py); the rest of this docstring is the minimum-time problem.

The problem (docs/paper-reproduction.md, "The physical limit"):

- dynamics: the EXACT coupled model (`slung_load_model`, what the plant integrates), no
  disturbance, **ideal pitch** (theta is an input: no attitude loop, no lag);
- inputs bounded as the controllers bound them (`offboard.controllers.input_bounds`:
  |theta| <= the pitch limit, T within (1 -/+ margin) M g);
- start: the scenario's state at its event (the window start) relative to the reference then;
- end, at a free final time t_f (the objective): **settled as the metrics define it** (|phi|
  under 5 deg and staying there): the vehicle at rest (vx = vz = 0) and the load's swing
  energy about a still pivot at most that of a 5 deg swing, 0.5 l^2 omega^2 + g l (1 - cos
  phi) <= g l (1 - cos 5 deg), so holding the vehicle still from t_f on keeps |phi| <= 5 deg;
  `--terminal rest` asks for phi = omega = 0 instead;
- optional path bound |x - x_ref| <= `--max-x-m` at every node.

Transcription: direct multiple shooting, N intervals of t_f / N, RK4 (`--rk4-substeps` per
interval), piecewise-constant inputs, solved with IPOPT; each grid in `--nodes` is warm-started
from the previous one (the first from the best of several coasting guesses: the problem is not
convex) and the table shows the change of t_f between refinements (the answer is
given on the finest grid, with the relative change from the one before).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from mavlink_bridge.exit_codes import ExitCode
from offboard.controllers import CONTROLLER_NAMES, input_bounds
from slung_load_model import (
    FloatArray,
    ModelError,
    ModelKind,
    Params,
    S,
    Scenario,
    build_model,
    load_params,
    load_scenario,
    scenario_names,
)
from slung_load_model.layout import ND, NX
from slung_load_model.metrics import SETTLE_THRESHOLD_DEG

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .min_rms_x import solve_with_ipopt
else:  # run as a script: tools/ is on sys.path
    from min_rms_x import solve_with_ipopt

DEFAULT_NODES = (25, 50, 100, 200)
TERMINALS = ("settled", "rest")
OBJECTIVES = ("time", "rms-x")
# Terminal residuals of the constraints are at IPOPT's tolerance; t_f is then exact to ~1e-8.
IPOPT_TOL = 1e-8
START_GUESSES_S = (1.5, 2.0, 3.0)  # t_f of the coasting first guesses (best_of_starts)


@dataclass(frozen=True)
class MinTimeSolution:
    """One solved grid: the minimum time and the optimal trajectory on it."""

    nodes: int
    t_f_s: float
    t_s: FloatArray  # (N + 1,)
    states: FloatArray  # (N + 1, nx)
    inputs: FloatArray  # (N, nu), input k held over [t_k, t_k+1)
    iterations: int
    solve_s: float


@dataclass(frozen=True)
class MinTimeProblem:
    """A minimum-time problem x' = f(x, u), x(0) = x0, u_min <= u <= u_max,
    terminal(x(t_f)) <= 0 elementwise (and = 0 for `terminal_eq`), optional state bounds."""

    f: Callable[[Any, Any], Any]  # (x, u) -> xdot on CasADi MX or DM
    x0: FloatArray
    u_min: FloatArray
    u_max: FloatArray
    terminal_eq: Callable[[ca.MX], ca.MX]
    terminal_le: Callable[[ca.MX], ca.MX] | None = None
    x_min: FloatArray | None = None
    x_max: FloatArray | None = None
    t_f_guess_s: float = 2.0
    t_f_max_s: float = 60.0
    rk4_substeps: int = 2


def solve_min_time(
    problem: MinTimeProblem, nodes: int, guess: MinTimeSolution | None = None
) -> MinTimeSolution:
    """Multiple shooting on `nodes` intervals; raises RuntimeError if IPOPT does not converge."""
    nx, nu = len(problem.x0), len(problem.u_min)
    opti = ca.Opti()
    xs = opti.variable(nx, nodes + 1)
    us = opti.variable(nu, nodes)
    t_f = opti.variable()
    h = t_f / nodes / problem.rk4_substeps
    opti.minimize(t_f)
    opti.subject_to(xs[:, 0] == problem.x0)
    for k in range(nodes):
        xk, uk = xs[:, k], us[:, k]
        for _ in range(problem.rk4_substeps):
            k1 = problem.f(xk, uk)
            k2 = problem.f(xk + h / 2 * k1, uk)
            k3 = problem.f(xk + h / 2 * k2, uk)
            k4 = problem.f(xk + h * k3, uk)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(xs[:, k + 1] == xk)
    opti.subject_to(opti.bounded(problem.u_min, us, problem.u_max))
    opti.subject_to(opti.bounded(1e-3, t_f, problem.t_f_max_s))
    for bound, sign in ((problem.x_min, -1.0), (problem.x_max, 1.0)):
        if bound is not None:
            for i, b in enumerate(bound):
                if math.isfinite(b):
                    opti.subject_to(sign * xs[i, 1:] <= sign * b)
    opti.subject_to(problem.terminal_eq(xs[:, nodes]) == 0)
    if problem.terminal_le is not None:
        opti.subject_to(problem.terminal_le(xs[:, nodes]) <= 0)

    if guess is None:
        guess = coasting_guess(problem, nodes, problem.t_f_guess_s)
    if guess.nodes == nodes:
        opti.set_initial(xs, guess.states.T)
        opti.set_initial(us, guess.inputs.T)
        opti.set_initial(t_f, guess.t_f_s)
    else:  # the previous grid, resampled onto this one
        tau_new = np.linspace(0.0, 1.0, nodes + 1)
        tau_old = np.linspace(0.0, 1.0, guess.nodes + 1)
        x_init = np.array([np.interp(tau_new, tau_old, guess.states[:, i]) for i in range(nx)])
        k_old = np.minimum((tau_new[:-1] * guess.nodes).astype(int), guess.nodes - 1)
        opti.set_initial(xs, x_init)
        opti.set_initial(us, guess.inputs[k_old].T)
        opti.set_initial(t_f, guess.t_f_s)
    sol, solve_s = solve_with_ipopt(opti, nodes, IPOPT_TOL)
    tf = float(sol.value(t_f))
    return MinTimeSolution(
        nodes=nodes,
        t_f_s=tf,
        t_s=np.linspace(0.0, tf, nodes + 1),
        states=np.asarray(sol.value(xs), dtype=float).reshape(nx, nodes + 1).T,
        inputs=np.asarray(sol.value(us), dtype=float).reshape(nu, nodes).T,
        iterations=int(opti.stats()["iter_count"]),
        solve_s=solve_s,
    )


def coasting_guess(problem: MinTimeProblem, nodes: int, t_f_s: float) -> MinTimeSolution:
    """A dynamically consistent first guess: the inputs held at the middle of their bounds
    over [0, t_f_s] (the shooting gaps start at zero; a straight line from x0 to rest does
    not converge from a 75 deg swing)."""
    u = 0.5 * (problem.u_min + problem.u_max)
    h = t_f_s / nodes / problem.rk4_substeps
    x = np.array(problem.x0, dtype=float)
    xs = [x]

    def f(xv: FloatArray) -> FloatArray:
        return np.asarray(problem.f(ca.DM(xv), ca.DM(u)), dtype=np.float64).reshape(-1)

    for _ in range(nodes):
        for _ in range(problem.rk4_substeps):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x)
    return MinTimeSolution(
        nodes, t_f_s, np.linspace(0.0, t_f_s, nodes + 1), np.array(xs), np.tile(u, (nodes, 1)),
        0, 0.0,
    )  # fmt: skip


def best_of_starts(
    problem: MinTimeProblem, nodes: int, t_f_guesses_s: Sequence[float] = START_GUESSES_S
) -> MinTimeSolution:
    """The problem is not convex (the swing can be stopped in more than one way): solve from
    several coasting guesses and keep the shortest converged time."""
    best: MinTimeSolution | None = None
    errors = []
    for tf in t_f_guesses_s:
        try:
            sol = solve_min_time(problem, nodes, coasting_guess(problem, nodes, tf))
        except RuntimeError as exc:
            errors.append(str(exc))
            continue
        if best is None or sol.t_f_s < best.t_f_s:
            best = sol
    if best is None:
        raise RuntimeError("; ".join(errors))
    return best


def slung_load_problem(
    params: Params,
    scenario: Scenario,
    *,
    max_x_m: float | None = None,
    terminal: str = "settled",
    threshold_deg: float = SETTLE_THRESHOLD_DEG,
) -> MinTimeProblem:
    """The scenario's limit problem (see the module docstring), in coordinates relative to the
    reference in force at the event (the metric window's start)."""
    if terminal not in TERMINALS:
        raise ValueError(f"terminal must be one of {TERMINALS}, got {terminal!r}")
    phys = params.physics
    model = build_model(ModelKind.EXACT, phys)
    event_s = scenario.metric_window.start_s
    x_ref, z_ref = scenario.reference_at(event_s)
    x0 = np.array(scenario.initial_state, dtype=float)
    x0[S.X] -= x_ref
    x0[S.Z] -= z_ref
    u_min, u_max = input_bounds(params)
    zero_d = ca.DM.zeros(ND)
    g, length = phys.gravity_m_s2, phys.cable_length_m
    energy_max = g * length * (1.0 - math.cos(math.radians(threshold_deg)))

    def f(x: ca.MX, u: ca.MX) -> ca.MX:
        return model.f(x, u, zero_d)

    def at_rest(x: ca.MX) -> ca.MX:
        if terminal == "rest":
            return ca.vertcat(x[S.VX], x[S.VZ], x[S.PHI], x[S.OMEGA])
        return ca.vertcat(x[S.VX], x[S.VZ])

    def swing_energy(x: ca.MX) -> ca.MX:
        e = 0.5 * length**2 * x[S.OMEGA] ** 2 + g * length * (1.0 - ca.cos(x[S.PHI]))
        # and on the hanging side: a swing over the top has the energy but is not settled
        return ca.vertcat(e - energy_max, ca.fabs(x[S.PHI]) - math.pi / 2)

    x_lo = np.full(NX, -np.inf)
    x_hi = np.full(NX, np.inf)
    if max_x_m is not None:
        x_lo[S.X], x_hi[S.X] = -max_x_m, max_x_m
    return MinTimeProblem(
        f=f,
        x0=x0,
        u_min=np.asarray(u_min, dtype=float),
        u_max=np.asarray(u_max, dtype=float),
        terminal_eq=at_rest,
        terminal_le=swing_energy if terminal == "settled" else None,
        x_min=x_lo if max_x_m is not None else None,
        x_max=x_hi if max_x_m is not None else None,
        t_f_guess_s=2.0,
    )


def refine(problem: MinTimeProblem, nodes: Sequence[int]) -> list[MinTimeSolution]:
    """Solve on each grid in turn, each warm-started from the one before."""
    out: list[MinTimeSolution] = []
    for n in nodes:
        out.append(solve_min_time(problem, n, out[-1]) if out else best_of_starts(problem, n))
    return out


def minimum_time_s(
    params: Params, scenario: Scenario, max_x_m: float | None = None, nodes: int = 100
) -> float:
    """The limit on one grid (`nodes` intervals, warm-started from a coarse grid): what the
    paper report prints. 100 nodes are within 1 % of the finest grid (docs)."""
    problem = slung_load_problem(params, scenario, max_x_m=max_x_m)
    return refine(problem, (max(10, nodes // 4), nodes))[-1].t_f_s


def already_settled(
    params: Params, scenario: Scenario, threshold_deg: float = SETTLE_THRESHOLD_DEG
) -> bool:
    """True if the swing starts inside the settled set (the limit is then 0 s: hold still)."""
    x0, g, length = (
        scenario.initial_state,
        params.physics.gravity_m_s2,
        params.physics.cable_length_m,
    )
    e = 0.5 * length**2 * x0[S.OMEGA] ** 2 + g * length * (1.0 - math.cos(x0[S.PHI]))
    return bool(e <= g * length * (1.0 - math.cos(math.radians(threshold_deg))))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="The physical limit of a scenario under the controllers' input bounds on "
        "the exact model, solved with CasADi + IPOPT by multiple shooting on successively "
        "finer grids. '--objective time' (default): the minimum time, with ideal pitch, to a "
        "settled swing (vehicle at rest, swing energy at most a 5 deg swing's); prints t_f "
        "per grid and the change between refinements. '--objective rms-x': the least RMS of "
        "x - x_ref over the metric window (the step: 1-6 s), optionally with |phi| <= "
        "--max-swing-deg, |z - z_ref| <= --max-z-m and the params' first-order pitch lag "
        "(--pitch-lag); prints the RMS per grid, the change between refinements and the max "
        "swing at the nodes and between them (the optimal inputs re-flown with scipy). "
        "Exit codes: 0 ok, 2 usage, 3 configuration, 1 solver failure.",
    )
    p.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default="time",
        help="'time': the minimum time to settle (default); 'rms-x': the least RMS x error "
        "over the metric window",
    )
    p.add_argument(
        "--scenario",
        default="damping",
        help=f"scenario name ({', '.join(scenario_names())}) or a .toml file (default damping)",
    )
    p.add_argument("--params", help="parameter file (default: the packaged Table I values)")
    p.add_argument(
        "--max-x-m",
        type=float,
        help="bound |x - x_ref| <= this at every node [m] (default: x free)",
    )
    p.add_argument(
        "--nodes",
        default=",".join(str(n) for n in DEFAULT_NODES),
        help="comma-separated grid sizes, coarse to fine (default %(default)s)",
    )
    p.add_argument(
        "--terminal",
        choices=TERMINALS,
        default="settled",
        help="'settled': vehicle at rest, swing energy <= a 5 deg swing's (the metrics' "
        "definition, default); 'rest': also phi = omega = 0",
    )
    p.add_argument(
        "--controller",
        choices=CONTROLLER_NAMES,
        help="also fly this controller on the scenario (in process, 50 Hz) and print its "
        "settle time beside the limit, as a ratio",
    )
    p.add_argument(
        "--threshold-deg",
        type=float,
        default=SETTLE_THRESHOLD_DEG,
        help="settle threshold [deg] (default 5, as the metrics)",
    )
    p.add_argument(
        "--max-swing-deg",
        type=float,
        help="rms-x only: bound |phi| <= this at every node [deg] (default: swing free)",
    )
    p.add_argument(
        "--max-z-m",
        type=float,
        help="rms-x only: bound |z - z_ref| <= this at every node [m] (default: z free)",
    )
    p.add_argument(
        "--random-starts",
        type=int,
        default=0,
        help="rms-x only: also start the coarsest grid from this many input sequences drawn "
        "uniformly within the bounds (seeded, 0 by default), to look for other local optima",
    )
    p.add_argument(
        "--pitch-lag",
        action="store_true",
        help="rms-x only: the pitch follows its command with the params' first-order "
        "[mpc] attitude_lag_s (default: ideal pitch)",
    )
    return p


def _nodes(text: str) -> list[int]:
    try:
        nodes = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        nodes = []
    if not nodes or any(n < 2 for n in nodes):
        raise ValueError(f"--nodes {text!r}: expected comma-separated integers >= 2")
    return nodes


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        nodes = _nodes(args.nodes)
    except ValueError as exc:
        print(f"min_time.py: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    if (args.max_x_m is not None and not args.max_x_m > 0) or not 0 < args.threshold_deg < 90:
        print("min_time.py: --max-x-m must be > 0 and --threshold-deg in (0, 90)", file=sys.stderr)
        return ExitCode.USAGE
    rms_only = (
        args.max_swing_deg is not None or args.max_z_m is not None or args.pitch_lag
        or args.random_starts != 0
    )  # fmt: skip
    if args.objective == "rms-x" and args.max_x_m is not None:
        print("min_time.py: --max-x-m is for --objective time (rms-x minimises |x|)",
              file=sys.stderr)  # fmt: skip
        return ExitCode.USAGE
    if args.objective == "time" and rms_only:
        print("min_time.py: --max-swing-deg, --max-z-m and --pitch-lag need --objective rms-x",
              file=sys.stderr)  # fmt: skip
        return ExitCode.USAGE
    if (
        (args.max_swing_deg is not None and not 0 < args.max_swing_deg < 180)
        or (args.max_z_m is not None and not args.max_z_m > 0)
        or args.random_starts < 0
    ):
        print("min_time.py: --max-swing-deg must be in (0, 180), --max-z-m > 0 and "
              "--random-starts >= 0", file=sys.stderr)  # fmt: skip
        return ExitCode.USAGE
    try:
        params = load_params(args.params)
        scenario = load_scenario(args.scenario)
    except ModelError as exc:
        print(f"min_time.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    if args.objective == "rms-x":
        return _rms_x_main(args, params, scenario, nodes)
    u_min, u_max = input_bounds(params)
    x0 = scenario.initial_state
    bound = "x free" if args.max_x_m is None else f"|x - x_ref| <= {args.max_x_m:g} m"
    print(
        f"min_time: {scenario.name}, phi0 = {math.degrees(x0[S.PHI]):.1f} deg, {bound}, "
        f"|theta| <= {math.degrees(u_max[0]):.1f} deg, T in [{u_min[1]:.2f}, {u_max[1]:.2f}] N, "
        f"ideal pitch, terminal '{args.terminal}' ({args.threshold_deg:g} deg)"
    )
    if already_settled(params, scenario, args.threshold_deg):
        print("min_time: the swing starts settled: the limit is 0 s\nminimum time: 0.000 s")
        return ExitCode.OK
    problem = slung_load_problem(
        params, scenario, max_x_m=args.max_x_m, terminal=args.terminal,
        threshold_deg=args.threshold_deg,
    )  # fmt: skip
    sols: list[MinTimeSolution] = []
    try:
        for n in nodes:
            sol = solve_min_time(problem, n, sols[-1]) if sols else best_of_starts(problem, n)
            change = (
                f"{100.0 * (sol.t_f_s - sols[-1].t_f_s) / sols[-1].t_f_s:+.3f} %" if sols else "-"
            )
            sols.append(sol)
            max_x = float(np.max(np.abs(sol.states[:, S.X])))
            print(
                f"  N = {n:4d}: t_f = {sol.t_f_s:.4f} s (change {change}), max |x| "
                f"{max_x:.3f} m, {sol.iterations} iterations, {sol.solve_s:.2f} s"
            )
    except RuntimeError as exc:
        print(f"min_time.py: {exc}", file=sys.stderr)
        return ExitCode.FAILED
    best = sols[-1]
    rel = abs(best.t_f_s - sols[-2].t_f_s) / best.t_f_s if len(sols) > 1 else math.nan
    print(
        f"minimum time: {best.t_f_s:.3f} s on {best.nodes} nodes "
        f"(last refinement changed it by {100.0 * rel:.3f} %)"
    )
    if args.controller:
        _compare(params, scenario, args.controller, best.t_f_s)
    return ExitCode.OK


def _rel(new: float, old: float) -> float:
    """(new - old) / old, 0 when both are 0 (a scenario that starts on its reference)."""
    if old == 0.0:
        return 0.0 if new == 0.0 else math.inf
    return (new - old) / old


def _rms_x_main(
    args: argparse.Namespace, params: Params, scenario: Scenario, nodes: list[int]
) -> int:
    if TYPE_CHECKING or __package__:
        from . import min_rms_x
    else:
        import min_rms_x
    lag_s = params.mpc.attitude_lag_s if args.pitch_lag else 0.0
    try:
        problem = min_rms_x.step_limit_problem(
            params, scenario, max_swing_deg=args.max_swing_deg, max_z_m=args.max_z_m,
            lag_s=lag_s,
        )  # fmt: skip
    except ValueError as exc:
        print(f"min_time.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    u_min, u_max = input_bounds(params)
    window = scenario.metric_window
    swing = "swing free" if args.max_swing_deg is None else f"|phi| <= {args.max_swing_deg:g} deg"
    height = "z free" if args.max_z_m is None else f"|z - z_ref| <= {args.max_z_m:g} m"
    pitch = f"pitch lag {lag_s:g} s" if lag_s > 0 else "ideal pitch"
    print(
        f"min_time: {scenario.name}, least RMS x over {window.start_s:g}-{window.end_s:g} s, "
        f"{swing}, {height}, |theta| <= {math.degrees(u_max[0]):.1f} deg, "
        f"T in [{u_min[1]:.2f}, {u_max[1]:.2f}] N, {pitch}"
    )
    sols: list[min_rms_x.TrackingSolution] = []
    try:
        for n in nodes:
            if sols:
                sol = min_rms_x.solve_tracking(problem, n, sols[-1])
                change = f"{100.0 * _rel(sol.rms, sols[-1].rms):+.3f} %"
            else:
                sol, reached = min_rms_x.best_of_starts(problem, n, args.random_starts)
                change = "-"
                print(f"  {len(reached)} starts converged on N = {n}: RMS x "
                      f"{min(reached):.4f}-{max(reached):.4f} m (best kept)")  # fmt: skip
            sols.append(sol)
            re = min_rms_x.resimulate(problem, sol)
            nodes_phi = math.degrees(float(np.max(np.abs(sol.states[:, S.PHI]))))
            print(
                f"  N = {n:4d}: RMS x = {sol.rms:.4f} m (change {change}), max |phi| "
                f"{nodes_phi:.2f} deg at the nodes, {re.max_abs_phi_deg:.2f} deg between; "
                f"re-flown RMS x {re.rms:.4f} m, max |z| "
                f"{float(np.max(np.abs(sol.states[:, S.Z]))):.3f} m, "
                f"{sol.iterations} iterations, {sol.solve_s:.2f} s"
            )
    except RuntimeError as exc:
        print(f"min_time.py: {exc}", file=sys.stderr)
        return ExitCode.FAILED
    best = sols[-1]
    rel = abs(_rel(sols[-2].rms, best.rms)) if len(sols) > 1 else math.nan
    re = min_rms_x.resimulate(problem, best)
    print(
        f"least RMS x: {best.rms:.3f} m over {window.start_s:g}-{window.end_s:g} s, max swing "
        f"{re.max_abs_phi_deg:.2f} deg (between nodes), on {best.nodes} nodes "
        f"(last refinement changed it by {100.0 * rel:.3f} %)"
    )
    if args.controller:
        if TYPE_CHECKING or __package__:
            from .closed_loop import run_closed_loop
        else:
            from closed_loop import run_closed_loop
        m = run_closed_loop(params, scenario, args.controller).summary().metrics
        rms = math.nan if m.rms_x_m is None else m.rms_x_m
        print(
            f"{args.controller}: RMS x {rms:.3f} m over {m.window_start_s:g}-"
            f"{m.window_end_s:g} s, max swing {m.max_abs_phi_deg:.1f} deg; "
            f"RMS x / limit = {rms / best.rms:.2f}"
        )
    return ExitCode.OK


def _compare(params: Params, scenario: Scenario, controller: str, limit_s: float) -> None:
    if TYPE_CHECKING or __package__:
        from .closed_loop import run_closed_loop
    else:
        from closed_loop import run_closed_loop
    m = run_closed_loop(params, scenario, controller).summary().metrics
    settle = m.settle_5deg_s
    ratio = "n/a (never settled)" if settle is None else f"{settle / limit_s:.2f}"
    shown = "never" if settle is None else f"{settle:.2f} s"
    print(f"{controller}: settle {shown}, max |x| {m.max_abs_x_m:.2f} m; settle / limit = {ratio}")


if __name__ == "__main__":
    raise SystemExit(main())
