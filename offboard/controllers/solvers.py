"""Solver configurations by name, and construction of the CasADi solver (compiled or not).

- ``sqp_qrqp``: CasADi sqpmethod, exact Hessian with eigenvalue clipping (Gauss-Newton
  converges slowly at large swings), sparse active-set QP qrqp.
- ``sqp_qpoases``: the paper's method: SQP with the active-set QP solver qpOASES.
- ``fatrop``: structure-exploiting interior point (stage-wise Riccati).
- ``ipopt``: interior point, the reference.
``rti=True`` caps an SQP solver at one iteration per call (real-time iteration).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import casadi as ca
import numpy as np

from slung_load_model import FloatArray

from . import riccati_ip
from .compile_cache import CompileError, cache_dir, cached_library, find_c_compiler
from .options import PredictiveOptions
from .stagewise import StageLayout

_QUIET_QP: dict[str, dict[str, Any]] = {
    "qrqp": {
        "print_iter": False,
        "print_header": False,
        "print_info": False,
        "error_on_fail": False,
    },
    "qpoases": {"printLevel": "none", "error_on_fail": False},
}
_uncompiled_warning_given = False


class SolverProblem(Protocol):
    """What the solvers need of an OCP (the planar `ocp.Ocp` and the 3-D `ocp3d.Ocp3d`)."""

    @property
    def nlp(self) -> dict[str, ca.SX]: ...

    @property
    def equality(self) -> list[bool]: ...

    @property
    def step_functions(self) -> tuple[ca.Function, ...]: ...

    @property
    def layout(self) -> StageLayout: ...


class SolverCall(Protocol):
    """A built solver: an nlpsol-like callable with the statistics of its last call
    (`BufferedSolver`, `riccati_ip.RiccatiIpSolver`)."""

    def __call__(self, **args: Any) -> dict[str, FloatArray]: ...

    def stats(self) -> dict[str, Any]: ...


# fatrop's initial barrier parameter (docs/controllers.md, "Issue 13: the barrier start and the
# buffered call"). With the input bounds the only inequalities (Table I, the 3-D OCP) a barrier
# below the tolerance makes each warm-started solve a Newton method from the shifted plan: 3
# iterations instead of 4 at the same closed-loop cost. A cold start (no plan) keeps 1e-3
# (`SolverSpec.cold_options`). With soft state bounds (the tuned preset) the slack rows are
# active along the plan and a barrier that small costs iterations (up to 421 on one call of the
# bench against 179), so those OCPs keep the earlier 1e-3 throughout.
MU_INIT_INPUT_BOUNDS_ONLY = 1e-7
MU_INIT_WITH_PATH_BOUNDS = 1e-3
# The project's own solver (riccati_ip.py) from a plan: started with the plan's multipliers,
# at a barrier below the tolerance, moved only slightly inside the input bounds.
RICCATI_MU_INIT_WARM = 1e-7
RICCATI_BOUND_PUSH_WARM = 1e-6
# A warm start that has not converged in this many iterations is jammed (they take 2-5): it is
# tried again as a cold start (riccati_ip.RiccatiIpSolver's retry).
RICCATI_MAX_ITER_WARM = 30
# The iterations of riccati_ip's rescue (IPOPT) for a call it did not converge.
RESCUE_MAX_ITER = 200


def default_mu_init(ocp: SolverProblem) -> float:
    """fatrop's initial barrier for `ocp`: small when its only inequalities are variable bounds
    (every constraint row an equality), the earlier 1e-3 when it has inequality rows."""
    return MU_INIT_INPUT_BOUNDS_ONLY if all(ocp.equality) else MU_INIT_WITH_PATH_BOUNDS


@dataclass(frozen=True)
class SolverSpec:
    name: str
    plugin: str
    options: dict[str, Any]
    rti: bool
    # the options of the solver for a cold start (no plan to start from), None: `options`
    cold_options: dict[str, Any] | None = None


def solver_spec(opts: PredictiveOptions, ocp: SolverProblem) -> SolverSpec:
    common: dict[str, Any] = {"print_time": False, "record_time": True, "error_on_fail": False}
    if opts.solver in ("sqp_qrqp", "sqp_qpoases"):
        qp = "qrqp" if opts.solver == "sqp_qrqp" else "qpoases"
        max_iter = 1 if opts.rti else 100
        tol = 1e-6 if opts.tol is None else opts.tol
        o: dict[str, Any] = {
            **common,
            "qpsol": qp,
            "qpsol_options": _QUIET_QP[qp],
            "hessian_approximation": "exact",
            "convexify_strategy": "eigen-clip",
            "max_iter": max_iter if opts.max_iter is None else opts.max_iter,
            "tol_pr": tol,
            "tol_du": tol,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
        }
        return SolverSpec(opts.solver, "sqpmethod", o, opts.rti)
    if opts.solver == "riccati_ip":
        if not riccati_ip.supports(ocp) or not opts.compiled or find_c_compiler() is None:
            # it is C compiled with the OCP, for OCPs whose inequalities are variable bounds:
            # the others (soft state bounds, or no compiler) are solved by fatrop
            return solver_spec(replace(opts, solver="fatrop"), ocp)
        tol = 1e-6 if opts.tol is None else opts.tol
        max_iter = 100 if opts.max_iter is None else opts.max_iter
        warm_opts = riccati_ip.RiccatiOptions(
            tol,
            RICCATI_MU_INIT_WARM if opts.mu_init is None else opts.mu_init,
            RICCATI_BOUND_PUSH_WARM,
            RICCATI_MAX_ITER_WARM if opts.max_iter is None else opts.max_iter,
        )
        cold_opts = riccati_ip.RiccatiOptions(
            tol, 1e-3 if opts.mu_init is None else opts.mu_init, 1e-2, max_iter
        )
        return SolverSpec("riccati_ip", "riccati_ip", asdict(warm_opts), False, asdict(cold_opts))
    if opts.solver == "fatrop":
        # Start from the shifted plan, not from a re-centred point (fatrop uses the primal
        # warm start only).
        fatrop: dict[str, Any] = {
            "print_level": 0,
            "mu_init": default_mu_init(ocp) if opts.mu_init is None else opts.mu_init,
            "tol": 1e-6 if opts.tol is None else opts.tol,
        }
        if not opts.iterative_refinement:
            fatrop["linsol_it_ref"] = False
        if opts.max_iter is not None:
            fatrop["max_iter"] = opts.max_iter
        o = {
            **common,
            "structure_detection": "auto",
            "equality": ocp.equality,
            "fatrop": fatrop,
            "debug": False,
        }
        cold = None
        if opts.mu_init is None and fatrop["mu_init"] < MU_INIT_WITH_PATH_BOUNDS:
            # far from the solution (a cold start from hover) so small a barrier fails (the
            # 3-D damping start: 15 iterations and a failure, against 1e-3's converged solve)
            cold = {**o, "fatrop": {**fatrop, "mu_init": MU_INIT_WITH_PATH_BOUNDS}}
        return SolverSpec("fatrop", "fatrop", o, False, cold)
    ipopt: dict[str, Any] = {
        "print_level": 0,
        "sb": "yes",
        "tol": 1e-8 if opts.tol is None else opts.tol,
        "max_iter": 500 if opts.max_iter is None else opts.max_iter,
        "warm_start_init_point": "yes",
    }
    return SolverSpec("ipopt", "ipopt", {**common, "ipopt": ipopt}, False)


class BufferedSolver:
    """An nlpsol called through preallocated numpy buffers (CasADi's `FunctionBuffer`), as a
    function of keyword arguments with `stats()`, like the nlpsol itself.

    Converting the eight arguments and six results between numpy and CasADi's matrices cost
    ~0.2 ms per call of the planar NMPC (a solve is ~0.4 ms); through the buffers the arrays
    are copied in and out as they are. The buffer's statistics add up over its calls and do
    not time the whole call, so `stats()` gives each call's own: the per-function times and
    counts as differences, and `t_wall_total` the wall time of the solver call measured around
    it (a diagnostic: no command depends on it).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._buffer, self._trigger = function.buffer()
        names_in = function.name_in()
        self._defaults = {n: float(function.default_in(i)) for i, n in enumerate(names_in)}
        self._ins = {
            n: np.full(function.nnz_in(i), self._defaults[n]) for i, n in enumerate(names_in)
        }
        self._outs = {n: np.zeros(function.nnz_out(i)) for i, n in enumerate(function.name_out())}
        for i, a in enumerate(self._ins.values()):
            self._buffer.set_arg(i, a.data)  # type: ignore[call-arg]  # the size is optional
        for i, a in enumerate(self._outs.values()):
            self._buffer.set_res(i, a.data)  # type: ignore[call-arg]
        self._totals: dict[str, float] = {}
        self._cumulative: tuple[str, ...] | None = None
        self._stats: dict[str, Any] = {}

    def __call__(self, **args: Any) -> dict[str, FloatArray]:
        unknown = set(args) - set(self._ins)
        if unknown:
            raise KeyError(f"not an input of {self.function.name()}: {', '.join(sorted(unknown))}")
        for name, buf in self._ins.items():
            if name in args:
                buf[:] = np.asarray(args[name], dtype=float).reshape(-1)
            else:
                buf[:] = self._defaults[name]
        t0 = time.perf_counter()
        self._trigger()
        wall_s = time.perf_counter() - t0
        stats = dict(self._buffer.stats())
        if self._cumulative is None:  # the timers and counters, known after the first call
            self._cumulative = tuple(
                k
                for k, v in stats.items()
                if k.startswith(("t_wall_", "t_proc_", "n_call_")) and isinstance(v, float | int)
            )
        for key in self._cumulative:
            value = stats.get(key)
            if isinstance(value, float | int):
                stats[key] = value - self._totals.get(key, 0)
                self._totals[key] = value
        stats["t_wall_total"] = wall_s
        self._stats = stats
        return {name: buf.copy() for name, buf in self._outs.items()}

    def stats(self) -> dict[str, Any]:
        """The statistics of the last call (see the class docstring)."""
        return dict(self._stats)


@dataclass(frozen=True)
class BuiltSolver:
    function: SolverCall  # the solver of a warm start (a plan to start from)
    library: Path | None  # the compiled NLP functions, None on the uncompiled path
    compiled_now: bool
    cold: SolverCall | None = None  # the solver of a cold start, None: `function`

    def for_start(self, warm: bool) -> SolverCall:
        """The solver for a warm start (from a plan) or a cold one."""
        return self.function if warm or self.cold is None else self.cold


def _warn_uncompiled(reason: str) -> None:
    global _uncompiled_warning_given
    if not _uncompiled_warning_given:
        _uncompiled_warning_given = True
        warnings.warn(
            f"{reason}: the MPC solvers run uncompiled (CasADi's SX virtual machine, several "
            "times slower). Install a C compiler (or set CC) to get compiled solvers.",
            RuntimeWarning,
            stacklevel=4,
        )


def _uncompiled_solver(ocp: SolverProblem, spec: SolverSpec, extra: dict[str, Any]) -> BuiltSolver:
    """The solvers on CasADi's SX virtual machine; `extra`: options beside the spec's."""

    def one(options: dict[str, Any]) -> BufferedSolver:
        return BufferedSolver(ca.nlpsol("mpc", spec.plugin, ocp.nlp, {**options, **extra}))

    cold = None if spec.cold_options is None else one(spec.cold_options)
    return BuiltSolver(one(spec.options), None, False, cold)


def build_solver(
    ocp: SolverProblem,
    spec: SolverSpec,
    opts: PredictiveOptions,
    derivatives: Mapping[str, ca.Function] | None = None,
) -> BuiltSolver:
    """The nlpsol for `ocp`: NLP functions from the compiled cache if possible.

    `derivatives`: NLP functions to use instead of CasADi's own, by the name the plugin looks
    them up under (e.g. `stagewise.stagewise_derivatives`' `nlp_jac_g` and `nlp_hess_l`, which
    have fatrop's signatures); they are compiled into the library like the others.
    """
    if spec.plugin == "riccati_ip":
        return _riccati_solver(ocp, spec, opts, derivatives)
    extra = dict(derivatives or {})
    vm_options = {"expand": True, **({"cache": extra} if extra else {})}
    uncompiled = {**spec.options, **vm_options}
    if not opts.compiled:
        return _uncompiled_solver(ocp, spec, vm_options)
    compiler = find_c_compiler()
    if compiler is None:
        _warn_uncompiled("no C compiler found")
        return _uncompiled_solver(ocp, spec, vm_options)

    # Only the NLP and the plugin shape the generated functions (not e.g. the QP solver), so
    # sqp_qrqp, sqp_qpoases and RTI share one library.
    problem = ca.Function("nlp", [ocp.nlp["x"], ocp.nlp["p"]], [ocp.nlp["f"], ocp.nlp["g"]])
    material = problem.serialize().encode() + spec.plugin.encode()
    for name in sorted(extra):
        material += name.encode() + extra[name].serialize().encode()

    def write_sources(build_dir: Path) -> list[Path]:
        # The functions nlpsol looks up by name when loading a library: its oracle ("nlp")
        # and the derivatives the plugin asks for (they differ between plugins). One C file
        # per function, so they compile in parallel.
        solver = ca.nlpsol("mpc", spec.plugin, ocp.nlp, uncompiled)
        functions = [solver.oracle()] + [solver.get_function(n) for n in solver.get_function()]
        paths = []
        for f in functions:
            code = ca.CodeGenerator(f"{spec.plugin}_{f.name()}", {"with_header": False})
            code.add(f)
            path = build_dir / f"{f.name()}.c"
            path.write_text(code.dump())
            paths.append(path)
        return paths

    try:
        library, compiled_now = cached_library(
            material, write_sources, cache_dir(opts.cache_dir), compiler, prefix=spec.plugin
        )
    except (CompileError, OSError) as exc:
        _warn_uncompiled(f"compiling the solver failed ({exc})")
        return _uncompiled_solver(ocp, spec, vm_options)

    def one(options: dict[str, Any]) -> BufferedSolver:
        return BufferedSolver(ca.nlpsol("mpc", spec.plugin, str(library), options))

    cold = None if spec.cold_options is None else one(spec.cold_options)
    return BuiltSolver(one(spec.options), library, compiled_now, cold)


def _riccati_solver(
    ocp: SolverProblem,
    spec: SolverSpec,
    opts: PredictiveOptions,
    derivatives: Mapping[str, ca.Function] | None = None,
) -> BuiltSolver:
    """The project's own solver, compiled with the OCP (solver_spec chose it only when a C
    compiler exists), with IPOPT (uncompiled) as its rescue: a call that it does not
    converge, warm and then cold, is solved by IPOPT from the same start
    (`riccati_ip.RiccatiIpSolver`'s fallback; docs/controllers.md). If compiling fails,
    fatrop as the default would be, uncompiled. `derivatives`: as `build_solver`'s, for
    fatrop."""
    compiler = find_c_compiler()
    fatrop_opts = replace(opts, solver="fatrop", compiled=False)
    try:
        if compiler is None:
            raise CompileError("no C compiler found")
        library = riccati_ip.build_library(ocp, cache_dir(opts.cache_dir), compiler)
    except (CompileError, OSError) as exc:
        _warn_uncompiled(f"compiling the solver failed ({exc})")
        return build_solver(ocp, solver_spec(fatrop_opts, ocp), fatrop_opts, derivatives)

    # The rescue: IPOPT on CasADi's virtual machine (no compilation; 2-12 ms a solve, its
    # iterations capped). Not fatrop: its calls are the hardest ones, and on those fatrop's
    # restoration phase can fail to return (a diverging 3-D flight over a 200 ms link hung
    # with it), where IPOPT's iterations are bounded.
    rescue_opts = replace(
        opts,
        solver="ipopt",
        compiled=False,
        max_iter=RESCUE_MAX_ITER if opts.max_iter is None else opts.max_iter,
    )
    rescue = build_solver(ocp, solver_spec(rescue_opts, ocp), rescue_opts).function
    warm = riccati_ip.RiccatiOptions(**spec.options)
    cold = None if spec.cold_options is None else riccati_ip.RiccatiOptions(**spec.cold_options)
    return BuiltSolver(
        riccati_ip.RiccatiIpSolver(
            library, ocp, warm, retry=cold, fallback=rescue, fallback_name="ipopt"
        ),
        library.path,
        library.compiled_now,
        None
        if cold is None
        else riccati_ip.RiccatiIpSolver(library, ocp, cold, fallback=rescue, fallback_name="ipopt"),
    )
