"""Benchmark the NMPC solver configurations in the same closed-loop episodes.

    python tools/bench_solver.py [--json FILE] [--rate-hz 50] [--calls 200] [--configs a,b]
                                 [--configs3d a,b] [--params FILE|paper|tuned]

Plant: the EXACT model (no inner loop, no disturbance), integrated with RK4 between calls
(4 sub-steps per call), the command held over the call period. Closed loop at --rate-hz
(default 50 Hz: an offboard rate; at the paper's 1/3 s, most calls find the plan already
optimal and the figures say little). Three episodes (75 deg swing, -60 deg swing, 45 deg swing
with a position offset), each started by one cold solve that is not in the figures (whether it
converged is: cold_failures), then --calls warm-started calls. The configurations are
interleaved: each episode's call i is made by every configuration in turn, in a new (seeded
random) order each call, so they share the machine's load call by call and each follows every
other as often (the load average is printed at the start, after each episode and at the
end). Solve time is the wall time of the solver call (`solvers.BufferedSolver`: the nlpsol
through its buffers, timed around it); beside it the CPU time of the whole step() call (this
thread only: on a machine shared with other work the wall time's tail is other processes'
time slices, the CPU time is not).

Each configuration's median is printed beside the fastest converged one's (ratio to the best:
no failures, and not RTI, which stops after one step whatever its residual) and IPOPT's, and
its closed-loop cost beside IPOPT's on the same episodes. Where the time goes: the median per
call of CasADi's own timing statistics of each NLP function (t_wall_nlp_hess_l: the
Lagrangian Hessian, nlp_jac_g: the constraint Jacobian, ...) and the rest of the solve, the
solver's own linear algebra.

The 3-D controllers ("nmpc3d", "mpc3d", with the default solver) run the same way on the 3-D
EXACT model (--configs3d; three episodes: 60 deg at azimuth 45 deg with the load moving
sideways, -60 deg toward azimuth 120 deg, 45 deg with a 1 m offset in x and y), their cost
beside nmpc3d's with IPOPT (uncompiled) on the same episodes; JSON key "configs3d".

Also measured for the default configuration: the first compile (empty cache) and a cached
start in a fresh process (controller construction + first step, interpreter start excluded).

Exit codes: 0 done (whether or not the targets are met: they are printed), 2 a bad command
line (an unknown configuration, --calls below 1, --rate-hz not positive), 3 a parameter file
that cannot be read or is invalid.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np

from mavlink_bridge.exit_codes import ExitCode
from offboard.controller_api import Diagnostics, Reference, Reference3d, SolveStatus
from offboard.controllers import CACHE_ENV_VAR, DEFAULT_SOLVER, make_controller, make_controller3d
from offboard.controllers.ocp3d import input_weights3, weights3
from slung_load_model import (
    FloatArray,
    ModelError,
    ModelKind,
    Params,
    build_model,
    load_params,
    rk4_step,
    state,
)
from slung_load_model.dynamics3d import build_model3d, project_exact_state
from slung_load_model.layout3d import cable_from_swing, exact_to_angles, state3

CONFIGS: dict[str, dict[str, Any]] = {
    "riccati_ip": {"solver": "riccati_ip"},  # the project's own solver (riccati_ip.py)
    "fatrop": {"solver": "fatrop"},  # the default before riccati_ip (solvers.default_mu_init)
    "fatrop_mu1e-3": {"solver": "fatrop", "mu_init": 1e-3},  # the default before issue 13
    "fatrop_mu1e-7": {"solver": "fatrop", "mu_init": 1e-7},
    "fatrop_no_itref": {"solver": "fatrop", "iterative_refinement": False},
    "fatrop_mu1e-4": {"solver": "fatrop", "mu_init": 1e-4},
    "fatrop_mu1e-2": {"solver": "fatrop", "mu_init": 1e-2},
    "fatrop_tol1e-5": {"solver": "fatrop", "tol": 1e-5},
    "fatrop_tol1e-4": {"solver": "fatrop", "tol": 1e-4},
    "fatrop_no_itref_tol1e-5": {"solver": "fatrop", "iterative_refinement": False, "tol": 1e-5},
    "sqp_qrqp": {"solver": "sqp_qrqp"},
    "sqp_qrqp_rti": {"solver": "sqp_qrqp", "rti": True},
    "sqp_qpoases": {"solver": "sqp_qpoases"},
    "ipopt": {"solver": "ipopt"},
}
DEFAULT_CONFIG = DEFAULT_SOLVER  # the package default (no options) is this configuration
EPISODES: dict[str, FloatArray] = {
    "swing_75deg": state(phi_rad=math.radians(75.0)),
    "swing_-60deg": state(phi_rad=math.radians(-60.0)),
    "swing_45deg_offset": state(x_m=1.0, z_m=-0.5, phi_rad=math.radians(45.0)),
}
CONFIGS3D: dict[str, tuple[str, dict[str, Any]]] = {
    "nmpc3d": ("nmpc3d", {}),
    "nmpc3d_riccati_ip": ("nmpc3d", {"solver": "riccati_ip"}),
    "nmpc3d_fatrop": ("nmpc3d", {"solver": "fatrop"}),
    "mpc3d": ("mpc3d", {}),
    "nmpc3d_mu1e-3": ("nmpc3d", {"mu_init": 1e-3}),  # the default before issue 13
    "nmpc3d_no_itref": ("nmpc3d", {"iterative_refinement": False}),
    "nmpc3d_ipopt": ("nmpc3d", {"solver": "ipopt", "compiled": False}),  # the cost reference
}
EPISODES3D: dict[str, FloatArray] = {
    "swing_60deg_az45_sideways": state3(
        q=cable_from_swing(math.radians(60.0), math.radians(45.0)),
        qdot_1_s=(-math.sqrt(0.5) / 1.5, math.sqrt(0.5) / 1.5, 0.0),
    ),
    "swing_-60deg_az120": state3(q=cable_from_swing(math.radians(-60.0), math.radians(120.0))),
    "swing_45deg_offset_xy": state3(
        p_m=(1.0, 1.0, 0.0), q=cable_from_swing(math.radians(45.0), 0.0)
    ),
}
TARGETS3D = {"median_ms": 2.0, "p99_ms": 5.0}  # issue 11
TARGETS = {
    "median_ms": 0.30,  # issue 13: the acados exact-SQP figure on this machine
    "p99_ms": 1.0,
    "failures": 0,
    "cost_rel": 0.01,
    "first_compile_s": 20.0,
    "cached_start_s": 1.0,
}


@dataclass
class ConfigResult:
    median_ms: float
    p99_ms: float
    max_ms: float
    iterations_median: float
    iterations_max: int
    failures: int
    cost: float
    calls: int
    build_s: float
    profile_ms: dict[str, float]  # median per call of each function's time, and the rest
    median_ratio_to_ipopt: float = math.nan
    cost_ratio_to_ipopt: float = math.nan
    median_ratio_to_best: float = math.nan
    # the CPU time of this thread over each whole step() (solver + the controller's Python):
    # unlike the solver's wall time, not stretched by other processes on a shared machine
    step_cpu_median_ms: float = math.nan
    step_cpu_p99_ms: float = math.nan
    # the episodes' cold starts (not in the figures above): how many did not converge
    cold_failures: int = 0

    @staticmethod
    def of(
        times_ms: list[float],
        iterations: list[int],
        failures: int,
        cost: float,
        build_s: float,
        parts: dict[str, list[float]],
    ) -> ConfigResult:
        """The figures of one configuration's solves (times in ms, profile parts in s)."""
        t = np.array(times_ms)
        return ConfigResult(
            median_ms=float(np.median(t)),
            p99_ms=float(np.percentile(t, 99)),
            max_ms=float(t.max()),
            iterations_median=float(np.median(iterations)),
            iterations_max=int(max(iterations)),
            failures=failures,
            cost=cost,
            calls=len(times_ms),
            build_s=build_s,
            profile_ms={k: float(np.median(v)) * 1e3 for k, v in parts.items()},
        )


@dataclass
class _Tally:
    """The solves of one configuration so far (times in ms, profile parts in s)."""

    times_ms: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    failures: int = 0
    parts: dict[str, list[float]] = field(default_factory=dict)

    step_cpu_ms: list[float] = field(default_factory=list)
    cold_failures: int = 0

    def record(self, ctrl: Any, d: Diagnostics, step_cpu_s: float) -> None:
        self.step_cpu_ms.append(step_cpu_s * 1e3)
        self.times_ms.append(d.solve_time_s * 1e3)
        self.iterations.append(d.iterations)
        _record_profile(ctrl, d.solve_time_s, self.parts)
        self.failures += d.status is not SolveStatus.OK

    def result(self, cost: float, build_s: float) -> ConfigResult:
        r = ConfigResult.of(
            self.times_ms, self.iterations, self.failures, cost, build_s, self.parts
        )
        r.step_cpu_median_ms = float(np.median(self.step_cpu_ms))
        r.step_cpu_p99_ms = float(np.percentile(self.step_cpu_ms, 99))
        r.cold_failures = self.cold_failures
        return r


def stage_cost(params: Params, x: FloatArray, u: FloatArray, ref: Reference) -> float:
    q, r = np.array(params.mpc.q_diag), np.array(params.mpc.r_diag)
    ex, eu = x - ref.state, u - ref.input
    return 0.5 * float(ex @ (q * ex) + eu @ (r * eu))


@dataclass
class _Loop:
    """One configuration's closed loop in an interleaved run."""

    name: str
    ctrl: Any
    build_s: float
    tally: _Tally = field(default_factory=_Tally)
    cost: float = 0.0
    x: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class Plant:
    """How a run flies: the plant's step over one call period, what the controller is told of
    the plant's state, and the running cost of one period."""

    step: Callable[[FloatArray, FloatArray], FloatArray]
    observe: Callable[[FloatArray], FloatArray]
    stage_cost: Callable[[FloatArray, FloatArray], float]


def run_interleaved(
    builders: dict[str, Callable[[], Any]],
    episodes: dict[str, FloatArray],
    plant: Plant,
    ref: Any,
    rate_hz: float,
    calls: int,
    log: Any,
) -> dict[str, ConfigResult]:
    """Fly every configuration through the same episodes, one call of each in turn: the
    configurations share the machine's load call by call (on a shared machine, runs one after
    the other would compare different moments' load, not solvers)."""
    dt = 1.0 / rate_hz
    loops = []
    for name, build in builders.items():
        t0 = time.perf_counter()
        ctrl = build()
        loops.append(_Loop(name, ctrl, time.perf_counter() - t0))
    order = np.random.default_rng(0)
    for episode, x0 in episodes.items():
        for loop in loops:
            loop.ctrl.reset()
            loop.x = x0.copy()
            cold = loop.ctrl.step(-dt, plant.observe(loop.x), ref)  # not in the figures
            loop.tally.cold_failures += cold.diagnostics.status is not SolveStatus.OK
        for i in range(calls):
            # in a new order each call (seeded): the configuration after a slow one (IPOPT
            # evicts the caches) pays for it, so each follows every other as often
            for j in order.permutation(len(loops)):
                loop = loops[j]
                xo = plant.observe(loop.x)
                cpu0 = time.thread_time()
                out = loop.ctrl.step(i * dt, xo, ref)
                loop.tally.record(loop.ctrl, out.diagnostics, time.thread_time() - cpu0)
                u = out.command.as_array()
                loop.cost += plant.stage_cost(xo, u) * dt
                loop.x = plant.step(loop.x, u)
        print(f"  {episode} done (load average {_load():.1f})", file=log, flush=True)
    return {loop.name: loop.tally.result(loop.cost, loop.build_s) for loop in loops}


def planar_plant(params: Params, rate_hz: float) -> Plant:
    """The EXACT planar model, RK4 with 4 sub-steps per call; the state is observed as is."""
    f = rk4_step(build_model(ModelKind.EXACT, params.physics).f, 1.0 / rate_hz, 4)
    ref = Reference.hover_at(params)

    def step(x: FloatArray, u: FloatArray) -> FloatArray:
        return np.asarray(f(x, u, np.zeros(3)), dtype=float).ravel()

    return Plant(step, lambda x: x, lambda x, u: stage_cost(params, x, u, ref))


def plant3d(params: Params, rate_hz: float) -> Plant:
    """The 3-D EXACT model, RK4 with 20 sub-steps per call, observed as the prediction state;
    cost: the 3-D OCP's stage cost (`ocp3d.weights3`) about hover at the origin."""
    f = rk4_step(build_model3d(ModelKind.EXACT, params.physics).f, 1.0 / rate_hz, 20)
    q, r = weights3(params.mpc.q_diag), input_weights3(params.mpc.r_diag)
    u_ref = Reference3d.hover_at(params).input

    def step(x: FloatArray, u: FloatArray) -> FloatArray:
        return project_exact_state(np.asarray(f(x, u, np.zeros(6)), dtype=float).ravel())

    def cost(xp: FloatArray, u: FloatArray) -> float:
        eu = u - u_ref
        return 0.5 * float(xp @ (q * xp) + eu @ (r * eu))

    return Plant(step, exact_to_angles, cost)


def _load() -> float:
    """The 1-minute load average (nan where the system does not say)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return math.nan


def _record_profile(ctrl: Any, total_s: float, parts: dict[str, list[float]]) -> None:
    """CasADi's per-function wall times of the last solve (t_wall_nlp_*), and the rest."""
    solver = getattr(ctrl, "_last_solver", None)  # the warm- or the cold-start solver
    if solver is None:
        return
    stats = solver.stats()
    used = 0.0
    for key, value in stats.items():
        if key.startswith("t_wall_nlp_") and isinstance(value, float):
            parts.setdefault(key.removeprefix("t_wall_"), []).append(value)
            used += value
    parts.setdefault("solver_rest", []).append(max(0.0, total_s - used))


_CACHED_START = """
import time, sys
t0 = time.perf_counter()
from offboard.controllers import make_controller
from offboard.controller_api import Reference
from slung_load_model import default_params, state
t1 = time.perf_counter()
p = default_params()
c = make_controller("nmpc", p)
c.step(0.0, state(phi_rad=0.5), Reference.hover_at(p))
t2 = time.perf_counter()
print(t2 - t1, t1 - t0, c.compiled_library is not None)
"""


def compile_check(params: Params, log: Any) -> dict[str, float | bool]:
    """First compile of the default configuration into an empty cache, then a cached start
    from that cache in a fresh process."""
    with tempfile.TemporaryDirectory(prefix="bench-cache-") as tmp:
        env = {**os.environ, CACHE_ENV_VAR: tmp}
        print("  first compile (empty cache) ...", file=log, flush=True)
        t0 = time.perf_counter()
        ctrl = make_controller("nmpc", params, cache_dir=tmp)
        ctrl.step(0.0, state(phi_rad=0.5), Reference.hover_at(params))
        first = time.perf_counter() - t0
        print(
            f"  first compile {first:.2f} s; cached start in a new process ...",
            file=log,
            flush=True,
        )
        run = subprocess.run(
            [sys.executable, "-c", _CACHED_START],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        cached_s, import_s, compiled = run.stdout.split()
    return {
        "first_compile_s": first,
        "cached_start_s": float(cached_s),
        "import_s": float(import_s),
        "cached_start_compiled": compiled == "True",
    }


def _fmt_row(name: str, r: ConfigResult) -> str:
    return (
        f"{name:14s} {r.median_ms:8.3f} {r.p99_ms:8.3f} {r.max_ms:8.3f} "
        f"{r.iterations_median:5.1f} {r.iterations_max:4d} {r.failures:5d} {r.cost:10.4f} "
        f"{r.median_ratio_to_best:6.2f} {r.median_ratio_to_ipopt:7.3f} "
        f"{r.cost_ratio_to_ipopt:8.5f}"
    )


def _fmt_profile(name: str, r: ConfigResult) -> str:
    parts = sorted(r.profile_ms.items(), key=lambda kv: -kv[1])
    return f"{name:14s} " + ", ".join(f"{k} {v:.3f}" for k, v in parts if v >= 0.0005)


def _ratios(results: dict[str, ConfigResult], reference: ConfigResult, one_step: set[str]) -> None:
    """Each configuration's median against the fastest converged one's (no failures, and not a
    real-time iteration: `one_step`, which stops after one SQP step whatever its KKT residual)
    and IPOPT's, and its closed-loop cost against IPOPT's."""
    converged = [r for n, r in results.items() if r.failures == 0 and n not in one_step] or list(
        results.values()
    )
    best = min(r.median_ms for r in converged)
    for r in results.values():
        r.median_ratio_to_ipopt = r.median_ms / reference.median_ms
        r.cost_ratio_to_ipopt = r.cost / reference.cost
        r.median_ratio_to_best = r.median_ms / best


def _print_cpu(results: dict[str, ConfigResult]) -> None:
    print(
        "\nCPU time of a whole step (this thread: solver + controller; other processes'"
        " load does not stretch it):"
    )
    for name, r in results.items():
        cpu = f"median {r.step_cpu_median_ms:.3f} ms, p99 {r.step_cpu_p99_ms:.3f} ms"
        print(f"{name:14s} {cpu}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON to FILE")
    ap.add_argument("--rate-hz", type=float, default=50.0, help="closed-loop rate (default 50)")
    ap.add_argument(
        "--calls",
        type=int,
        default=200,
        help="warm-started calls per episode (default 200; 3 episodes)",
    )
    ap.add_argument(
        "--configs",
        default=",".join(CONFIGS),
        help=f"comma-separated subset of {', '.join(CONFIGS)}",
    )
    ap.add_argument(
        "--configs3d",
        default="nmpc3d,mpc3d",
        help=f"comma-separated subset of {', '.join(CONFIGS3D)} ('' for none; "
        "nmpc3d_ipopt is added as the cost reference)",
    )
    ap.add_argument(
        "--params",
        default=None,
        help="parameter file or preset (paper = Table I, the default; tuned)",
    )
    ap.add_argument(
        "--no-compile-check",
        action="store_true",
        help="skip the first-compile / cached-start measurement",
    )
    args = ap.parse_args(argv)
    if args.calls < 1:
        ap.error(f"--calls must be at least 1, got {args.calls}")
    if not (math.isfinite(args.rate_hz) and args.rate_hz > 0):
        ap.error(f"--rate-hz must be a positive number, got {args.rate_hz:g}")
    names = [n.strip() for n in args.configs.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown config(s) {', '.join(unknown)}; choose from {', '.join(CONFIGS)}")
    names3d = [n.strip() for n in args.configs3d.split(",") if n.strip()]
    unknown3d = [n for n in names3d if n not in CONFIGS3D]
    if unknown3d:
        ap.error(
            f"unknown 3-D config(s) {', '.join(unknown3d)}; choose from {', '.join(CONFIGS3D)}"
        )
    if names3d and "nmpc3d_ipopt" not in names3d:
        names3d.append("nmpc3d_ipopt")
    if "ipopt" not in names:
        names.append("ipopt")  # ratios need the reference
    if args.calls * len(EPISODES) < 300:
        print(f"note: {args.calls * len(EPISODES)} calls per config (< 300)", flush=True)

    try:
        params = load_params(args.params)
    except ModelError as exc:
        print(f"bench_solver.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    log = sys.stdout
    print(
        f"closed loop at {args.rate_hz:g} Hz, {args.calls} calls x {len(EPISODES)} episodes "
        f"per config; plant = EXACT model, RK4",
        flush=True,
    )
    load_start = _load()
    print(f"load average at the start: {load_start:.2f}", flush=True)
    builders: dict[str, Callable[[], Any]] = {
        name: partial(make_controller, "nmpc", params, **CONFIGS[name]) for name in names
    }
    for name in names:
        print(f"[{name}] options {CONFIGS[name]}", file=log, flush=True)
    ref_planar = Reference.hover_at(params)
    plant = planar_plant(params, args.rate_hz)
    results = run_interleaved(builders, EPISODES, plant, ref_planar, args.rate_hz, args.calls, log)
    _ratios(results, results["ipopt"], {n for n in names if CONFIGS[n].get("rti")})
    print(
        "\nconfig        median_ms   p99_ms   max_ms it_med it_mx fails       cost "
        "t/best t/ipopt cost/ipopt"
    )
    for name, r in results.items():
        print(_fmt_row(name, r))
    print("\nwhere the time goes (median ms per call; solver_rest = the solver's own work):")
    for name, r in results.items():
        print(_fmt_profile(name, r))
    _print_cpu(results)

    results3d: dict[str, ConfigResult] = {}
    if names3d:
        builders3d: dict[str, Callable[[], Any]] = {
            name: partial(make_controller3d, CONFIGS3D[name][0], params, **CONFIGS3D[name][1])
            for name in names3d
        }
        for name in names3d:
            print(f"[{name}] 3-D, options {CONFIGS3D[name]}", file=log, flush=True)
        results3d = run_interleaved(
            builders3d,
            EPISODES3D,
            plant3d(params, args.rate_hz),
            Reference3d.hover_at(params),
            args.rate_hz,
            args.calls,
            log,
        )
        _ratios(results3d, results3d["nmpc3d_ipopt"], set())
        print("\n3-D config    median_ms   p99_ms   max_ms it_med it_mx fails       cost "
              "t/best t/ipopt cost/ipopt")  # fmt: skip
        for name, r in results3d.items():
            print(_fmt_row(name, r))
        print("\nwhere the time goes, 3-D (median ms per call; solver_rest as above):")
        for name, r in results3d.items():
            print(_fmt_profile(name, r))
        _print_cpu(results3d)
    load_end = _load()
    print(f"\nload average: {load_start:.2f} at the start, {load_end:.2f} at the end")

    compile_info: dict[str, float | bool] = {}
    if not args.no_compile_check and args.params is None:
        compile_info = compile_check(params, log)
        print(
            f"\nfirst compile {compile_info['first_compile_s']:.2f} s, cached start "
            f"{compile_info['cached_start_s']:.3f} s (+ {compile_info['import_s']:.3f} s "
            "of imports)"
        )

    checks: dict[str, bool] = {}
    if DEFAULT_CONFIG in results:
        d = results[DEFAULT_CONFIG]
        checks[f"median <= {TARGETS['median_ms']} ms"] = d.median_ms <= TARGETS["median_ms"]
        checks[f"p99 <= {TARGETS['p99_ms']} ms"] = d.p99_ms <= TARGETS["p99_ms"]
        checks["zero failures (cold starts too)"] = d.failures == d.cold_failures == 0
        checks["cost within 1 % of IPOPT"] = abs(d.cost_ratio_to_ipopt - 1) <= TARGETS["cost_rel"]
    if compile_info:
        checks["first compile <= 20 s"] = compile_info["first_compile_s"] <= 20.0
        checks["cached start <= 1 s"] = compile_info["cached_start_s"] <= 1.0
    if "nmpc3d" in results3d and "nmpc3d_ipopt" in results3d:
        d3 = results3d["nmpc3d"]
        checks[f"nmpc3d median <= {TARGETS3D['median_ms']} ms"] = (
            d3.median_ms <= TARGETS3D["median_ms"]
        )
        checks[f"nmpc3d p99 <= {TARGETS3D['p99_ms']} ms"] = d3.p99_ms <= TARGETS3D["p99_ms"]
        checks["nmpc3d zero failures (cold starts too)"] = d3.failures == d3.cold_failures == 0
        checks["nmpc3d cost within 1 % of IPOPT"] = (
            abs(d3.cost_ratio_to_ipopt - 1) <= TARGETS["cost_rel"]
        )
    print(f"\ntargets for the default configuration ({DEFAULT_CONFIG}):")
    for label, ok in checks.items():
        print(f"  {'MET' if ok else 'NOT MET':8s} {label}")

    if args.json:
        doc = {
            "default": DEFAULT_CONFIG,
            "rate_hz": args.rate_hz,
            "calls_per_episode": args.calls,
            "episodes": list(EPISODES),
            "configs": {n: {**asdict(r), "options": CONFIGS[n]} for n, r in results.items()},
            "configs3d": {
                n: {**asdict(r), "controller": CONFIGS3D[n][0], "options": CONFIGS3D[n][1]}
                for n, r in results3d.items()
            },
            "episodes3d": list(EPISODES3D),
            "load_average": {"start": load_start, "end": load_end},
            "compile": compile_info,
            "targets_met": checks,
        }
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
        print(f"wrote {args.json}")
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
