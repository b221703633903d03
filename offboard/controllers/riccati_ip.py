"""The project's own solver of the multiple-shooting OCP: a primal-dual interior point with a
stage-wise Riccati recursion (`riccati_ip.c`), compiled together with the OCP's derivatives.

Why its own: fatrop solves the same problem in the same number of Newton iterations, but
through CasADi's generic NLP interface, which copies the sparse Jacobian and Hessian into
fatrop's stage blocks at every iteration and evaluates the derivatives as whole-NLP functions;
the OCP here is small (7 states, 2 inputs, 15 stages), so that glue is most of the solve. This
solver takes the stage blocks [A_k B_k] and the Lagrangian Hessian's blocks straight from one
generated function (the interval's derivatives mapped over the horizon, as `stagewise.py`),
factors each stage's small dense system in place, and starts from the shifted plan with its
multipliers (the bound multipliers and the costates), which fatrop's interface does not take.
docs/controllers.md, "The project's own solver", has the algorithm and the measurements.

It solves OCPs whose only inequalities are variable bounds (Table I, the 3-D OCPs without soft
bounds: every constraint row an equality); `supports` says whether an OCP qualifies.
The interface is an nlpsol's: keyword arguments x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0 in;
x, f, g, lam_x, lam_g, lam_p out; `stats()` with success, return_status, iter_count and
t_wall_total, CasADi's sign conventions throughout.
"""

from __future__ import annotations

import ctypes
import time
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import casadi as ca
import numpy as np

from slung_load_model import FloatArray

from .compile_cache import CompileError, cached_library
from .stagewise import StageLayout, mapped_stage_derivatives

SOURCE_NAME = "riccati_ip.c"
EVAL_NAME = "rip_eval"

# the statuses after which a warm-started solve is tried again cold (not an evaluation that
# failed: the same numbers would fail again)
RETRY_STATUSES = frozenset({1, 2, 3, 4})
_INPUTS = frozenset({"x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0"})
# rip_interface's answer: the sizes of dims, opts and out, and the interface's version
INTERFACE = (6, 5, 10, 3)

STATUS_TEXT = {
    0: "Solve_Succeeded",
    1: "Maximum_Iterations_Exceeded",
    2: "Line_Search_Failed",
    3: "Invalid_Number_Detected",
    4: "Regularisation_Failed",
    5: "Evaluation_Failed",
}


class NlpCall(Protocol):
    """A solver called as an nlpsol (the fallback: `solvers.BufferedSolver`)."""

    def __call__(self, **args: Any) -> Mapping[str, Any]: ...

    def stats(self) -> Mapping[str, Any]: ...


class RiccatiOcp(Protocol):
    """What the solver needs of an OCP (the planar `ocp.Ocp` and the 3-D `ocp3d.Ocp3d`)."""

    @property
    def nlp(self) -> dict[str, ca.SX]: ...

    @property
    def step_functions(self) -> tuple[ca.Function, ...]: ...

    @property
    def layout(self) -> StageLayout: ...

    @property
    def equality(self) -> list[bool]: ...


@dataclass(frozen=True)
class RiccatiOptions:
    """tol: IPOPT's scaled optimality error at which a solve has converged. mu_init: the
    initial barrier. bound_push: how far inside its bounds the start is moved (relative, as
    IPOPT's bound_push). max_iter: the iteration limit."""

    tol: float = 1e-6
    mu_init: float = 1e-3
    bound_push: float = 1e-2
    max_iter: int = 100


def supports(ocp: RiccatiOcp) -> bool:
    """Whether the solver can take `ocp`: its equality rows are the gap-closing ones (the
    stage layout), its path rows linear (checked when the evaluation function is built)."""
    layout = ocp.layout
    n = len(ocp.step_functions)
    equality = ocp.equality
    per_stage = [True] * layout.nx + [False] * layout.n_path
    return equality == [True] * layout.nx + per_stage * n


def path_rows(layout: StageLayout, n: int) -> FloatArray:
    """Indices in g of the path rows (after each stage's gap-closing rows)."""
    nx, npath = layout.nx, layout.n_path
    return np.array(
        [nx + k * (nx + npath) + nx + j for k in range(n) for j in range(npath)], dtype=np.intp
    )


def dynamic_rows(layout: StageLayout, n: int) -> FloatArray:
    """Indices in g of x_0's rows and the gap-closing rows, node by node."""
    nx, npath = layout.nx, layout.n_path
    rows = [np.arange(nx)] + [nx + k * (nx + npath) + np.arange(nx) for k in range(n)]
    return np.concatenate(rows).astype(np.intp)


@dataclass(frozen=True)
class Evaluation:
    """What the C solver is built from: the generated function and the constant blocks."""

    function: ca.Function  # (w, p, pi_1..N) -> f, grad f, F_k, dF_k/dz_k, dynamics Hessian, c_k
    hess_cost: FloatArray  # the cost's Hessian blocks: N nz x nz, then nx x nx (column major)
    jac_path: FloatArray  # the path rows' Jacobian blocks: N n_path x nz (column major)


def _constant(blocks: Sequence[ca.SX]) -> FloatArray:
    if not blocks:
        return np.zeros(0)
    stacked = ca.vertcat(*[ca.vec(ca.densify(b)) for b in blocks])
    return np.asarray(ca.Function("constant", [], [stacked])()["o0"], dtype=float).ravel()


def evaluation(
    nlp: dict[str, ca.SX], steps: Sequence[ca.Function], layout: StageLayout
) -> Evaluation:
    """The generated function of `riccati_ip.c`'s header (pi_k = -lam_g of the gap-closing
    rows: the costates) and the constant blocks. Raises ValueError for an NLP outside that
    structure: a cost or path rows that couple stages, a cost that is not quadratic (its
    Hessian must be a constant), path rows that are not linear."""
    nx, nu, ns, n = layout.nx, layout.nu, layout.ns, len(steps)
    nz, npath = layout.nz, layout.n_path
    n_w, n_p = int(nlp["x"].numel()), int(nlp["p"].numel())
    if n_w != n * nz + nx or int(nlp["g"].numel()) != nx * (n + 1) + n * npath:
        raise ValueError("not the stage layout w = [x_0, u_0, s_0, ..., x_N]")
    ws, ps = nlp["x"], nlp["p"]
    both = ca.vertcat(ws, ps)

    def stage_blocks(matrix: ca.SX, rows_per_stage: int, what: str) -> list[ca.SX]:
        """The stage blocks of a matrix with rows_per_stage rows per stage (0: the Hessian's
        diagonal blocks), checked to hold every nonzero."""
        blocks = []
        for k in range(n + (1 if rows_per_stage == 0 else 0)):
            cols = slice(k * nz, min((k + 1) * nz, n_w))
            rows = (
                cols if rows_per_stage == 0 else slice(k * rows_per_stage, (k + 1) * rows_per_stage)
            )
            blocks.append(matrix[rows, cols])
        if sum(int(b.nnz()) for b in blocks) != int(matrix.nnz()):
            raise ValueError(f"{what} couples stages")
        return blocks

    # Constant blocks are computed here once, not generated: as C they are tens of thousands
    # of assignments, which the compiler takes minutes over (the 3-D soft bounds).
    hess_f = ca.hessian(nlp["f"], ws)[0]
    if ca.depends_on(hess_f, both):
        raise ValueError("the Riccati solver takes a quadratic cost (a constant Hessian)")
    cost_blocks = stage_blocks(hess_f, 0, "the cost")
    c_sx = nlp["g"][path_rows(layout, n).tolist()] if npath else ca.SX(0, 1)
    jac_c = ca.jacobian(c_sx, ws)
    if npath and ca.depends_on(jac_c, both):
        raise ValueError("the Riccati solver takes path rows linear in w")
    c_blocks = stage_blocks(jac_c, npath, "a path row") if npath else []
    cost = ca.Function("rip_cost", [ws, ps], [nlp["f"], ca.gradient(nlp["f"], ws), c_sx])

    w, p = ca.MX.sym("w", n_w), ca.MX.sym("p", n_p)
    pi = ca.MX.sym("pi", nx * n)
    stages = ca.reshape(w[: n * nz], nz, n)
    xs, us = stages[:nx, :], stages[nx : nx + nu, :]
    d = p[layout.d_index[0] : layout.d_index[1]]
    pis = ca.reshape(pi, nx, n)
    f_parts, jac_parts, hess_parts = [], [], []
    # the Lagrangian's dynamics term: -lam' F = pi' F
    for f_k, jac_k, _, hess_k in mapped_stage_derivatives(steps, layout, xs, us, pis, d):
        f_parts.append(ca.vec(f_k))
        for jac_b in ca.horzsplit(jac_k, nx + nu):  # widened by the slacks' zero columns
            jac_parts.append(ca.vec(ca.horzcat(jac_b, ca.MX(nx, ns)) if ns else jac_b))
        for hess_b in ca.horzsplit(hess_k, nx + nu):
            hess_parts.append(ca.vec(ca.diagcat(hess_b, ca.MX(ns, ns)) if ns else hess_b))
    f, grad, c = cost(w, p)
    hess_dyn = ca.vertcat(*hess_parts, ca.MX(nx * nx, 1))
    function = ca.Function(
        EVAL_NAME,
        [w, p, pi],
        # dense outputs: the C side reads every entry of each block
        [
            ca.densify(e)
            for e in (f, grad, ca.vertcat(*f_parts), ca.vertcat(*jac_parts), hess_dyn, c)
        ],
        ["w", "p", "pi"],
        ["f", "grad_f", "F", "J", "H_dynamics", "c"],
    )
    return Evaluation(function, _constant(cost_blocks), _constant(c_blocks))


def solver_source() -> str:
    return resources.files(__package__).joinpath(SOURCE_NAME).read_text(encoding="utf-8")


@dataclass(frozen=True)
class Library:
    """A compiled solver for one OCP, and the constant blocks its instances are given."""

    path: Path
    compiled_now: bool
    hess_cost: FloatArray
    jac_path: FloatArray


def build_library(ocp: RiccatiOcp, directory: Path, compiler: str) -> Library:
    """The compiled solver for `ocp` (from the cache if there). Raises
    compile_cache.CompileError, OSError, or ValueError for an OCP it cannot take."""
    built = evaluation(ocp.nlp, ocp.step_functions, ocp.layout)
    function = built.function
    source = solver_source()
    material = b"riccati_ip|O2|" + function.serialize().encode() + source.encode()

    def write_sources(build_dir: Path) -> list[Path]:
        code = ca.CodeGenerator("rip_eval_gen", {"with_header": False})
        code.add(function)
        generated = build_dir / "rip_eval_gen.c"
        # -O2 for the generated derivatives (small mapped functions: ~13 % faster than -O1)
        generated.write_text('#pragma GCC optimize("O2")\n' + code.dump())
        solver = build_dir / SOURCE_NAME
        solver.write_text(source)
        return [generated, solver]

    path, compiled_now = cached_library(
        material, write_sources, directory, compiler, prefix="riccati_ip"
    )
    return Library(path, compiled_now, built.hess_cost, built.jac_path)


_DoublePtr = ctypes.POINTER(ctypes.c_double)


class RiccatiIpSolver:
    """The compiled solver as an nlpsol-like callable (see the module docstring). Buffers are
    allocated once; each call copies its arguments in and the results out."""

    def __init__(
        self,
        library: Library,
        ocp: RiccatiOcp,
        options: RiccatiOptions,
        retry: RiccatiOptions | None = None,
        fallback: NlpCall | None = None,
        fallback_name: str = "ipopt",
    ) -> None:
        """`retry`: the options of a second, cold attempt (no multipliers, from the same
        primal start) when a warm-started solve does not converge. `fallback`: another
        solver of the same NLP (an nlpsol-like callable) for a call that neither attempt
        converged; its result and statistics are the call's (`stats()["fallback"]`)."""
        layout = ocp.layout
        self.options, self.retry, self.fallback = options, retry, fallback
        self.fallback_name = fallback_name
        self._lib = ctypes.CDLL(str(library.path))
        sizes = (ctypes.c_int * 4)()
        self._lib.rip_interface(sizes)
        if tuple(sizes) != INTERFACE:  # a library built from another version's source
            raise CompileError(
                f"{library.path} is not this version's Riccati solver ({tuple(sizes)})"
            )
        self._lib.rip_create.restype = ctypes.c_void_p
        self._lib.rip_create.argtypes = [ctypes.POINTER(ctypes.c_int), _DoublePtr, _DoublePtr]
        self._lib.rip_free.restype = None
        self._lib.rip_free.argtypes = [ctypes.c_void_p]
        fn = self._lib.rip_solve
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p] + [_DoublePtr] * 13
        self._fn = fn
        n = len(ocp.step_functions)
        n_w, n_p = int(ocp.nlp["x"].numel()), int(ocp.nlp["p"].numel())
        self.n_w, self.n_p = n_w, n_p
        self.n_g = layout.nx * (n + 1) + layout.n_path * n
        self._dyn_rows = dynamic_rows(layout, n)
        self._path_rows = path_rows(layout, n)
        n_dyn, n_c = len(self._dyn_rows), len(self._path_rows)
        dims = (ctypes.c_int * 6)(
            layout.nx, layout.nu + layout.ns, n, n_p, layout.x0_index[0], layout.n_path
        )
        # the solver's memory, made once and freed with this object
        hess_cost = np.ascontiguousarray(library.hess_cost, dtype=float)
        jac_path = np.append(library.jac_path, 0.0)  # never empty
        self._handle = self._lib.rip_create(
            dims, hess_cost.ctypes.data_as(_DoublePtr), jac_path.ctypes.data_as(_DoublePtr)
        )
        if not self._handle:
            raise MemoryError("the Riccati solver could not allocate its memory")
        weakref.finalize(self, self._lib.rip_free, self._handle)
        self._opts = self._option_array(options)
        self._warm_opts = self._opts.copy()
        self._retry_opts = None if retry is None else self._option_array(retry)
        self._w_start = np.zeros(n_w)
        self._p, self._lbw, self._ubw = np.zeros(n_p), np.zeros(n_w), np.zeros(n_w)
        self._lbc, self._ubc = np.zeros(n_c), np.zeros(n_c)
        self._w, self._lam_x = np.zeros(n_w), np.zeros(n_w)
        self._lam_dyn, self._lam_c = np.zeros(n_dyn), np.zeros(n_c)
        self._g_dyn, self._c = np.zeros(n_dyn), np.zeros(n_c)
        self._out = np.zeros(10)
        arrays = (
            self._opts,
            self._p,
            self._lbw,
            self._ubw,
            self._lbc,
            self._ubc,
            self._w,
            self._lam_dyn,
            self._lam_c,
            self._lam_x,
            self._g_dyn,
            self._c,
            self._out,
        )
        self._ptrs = [a.ctypes.data_as(_DoublePtr) for a in arrays]
        self._stats: dict[str, Any] = {}
        self._checked_bounds: tuple[object, object] = (None, None)

    @staticmethod
    def _option_array(o: RiccatiOptions) -> FloatArray:
        return np.array([o.tol, o.mu_init, o.bound_push, float(o.max_iter), 0.0])

    def _rows(self, value: Any) -> FloatArray:
        """A constraint-sized vector (or a scalar for every row)."""
        v = np.asarray(value, dtype=float)
        return np.broadcast_to(v.reshape(-1) if v.ndim else v, (self.n_g,))

    def _constraint_bounds(self, lbg: Any, ubg: Any) -> None:
        """Check lbg/ubg (the gap-closing rows are equalities) and take the path rows'. The
        controllers pass the OCP's own arrays every call: those are checked once."""
        if lbg is self._checked_bounds[0] and ubg is self._checked_bounds[1]:
            return
        lo, hi = self._rows(lbg), self._rows(ubg)
        if np.any(lo[self._dyn_rows] != 0.0) or np.any(hi[self._dyn_rows] != 0.0):
            raise ValueError("lbg/ubg: the gap-closing rows are equalities (0)")
        self._lbc[:], self._ubc[:] = lo[self._path_rows], hi[self._path_rows]
        # only arrays that cannot change under us are remembered (a copy is checked each call)
        fixed = all(isinstance(b, np.ndarray) and not b.flags.writeable for b in (lbg, ubg))
        self._checked_bounds = (lbg, ubg) if fixed else (None, None)

    def __call__(self, **args: Any) -> dict[str, FloatArray]:
        if not args.keys() <= _INPUTS:
            unknown = ", ".join(sorted(set(args) - _INPUTS))
            raise KeyError(f"not an input of the Riccati solver: {unknown}")
        self._constraint_bounds(args.get("lbg", 0.0), args.get("ubg", 0.0))
        self._p[:] = args["p"]
        self._w[:] = args.get("x0", 0.0)
        self._lbw[:] = args.get("lbx", -np.inf)
        self._ubw[:] = args.get("ubx", np.inf)
        self._lam_x[:] = args.get("lam_x0", 0.0)
        lam_g = args.get("lam_g0", 0.0)
        if self._path_rows.size:
            lam = self._rows(lam_g)
            self._lam_dyn[:], self._lam_c[:] = lam[self._dyn_rows], lam[self._path_rows]
        else:  # the rows are the dynamic ones, in order
            self._lam_dyn[:] = lam_g
        # the multipliers warm-start the solve when there are any (a plan to start from)
        warm = bool(self._lam_dyn.any() or self._lam_c.any() or self._lam_x.any())
        self._opts[:] = self._warm_opts
        self._opts[4] = 1.0 if warm else 0.0
        retried = False
        t0 = time.perf_counter()
        if warm and self._retry_opts is not None:
            self._w_start[:] = self._w
        status = self._fn(self._handle, *self._ptrs)
        iterations = int(self._out[1])
        if status in RETRY_STATUSES and warm and self._retry_opts is not None:
            # a plan far from this problem's solution (a jump in the state or reference)
            # can jam the small barrier: start again as a cold start from the same guess
            retried = True
            self._w[:] = self._w_start
            self._opts[:] = self._retry_opts
            status = self._fn(self._handle, *self._ptrs)
            iterations += int(self._out[1])
        if status in RETRY_STATUSES and self.fallback is not None:
            rescued = self.fallback(**args)
            wall_s = time.perf_counter() - t0
            rescue = dict(self.fallback.stats())
            self._stats = {
                **rescue,
                "return_status": f"{rescue.get('return_status', '')} ({self.fallback_name}, "
                "after riccati_ip: "
                f"{STATUS_TEXT.get(status, status)})",
                "t_wall_total": wall_s,
                "iter_count": iterations + int(rescue.get("iter_count", 0)),
                "fallback": self.fallback_name,
                "riccati_ip_status": STATUS_TEXT.get(status, f"status {status}"),
                "retried_cold": retried,
                "warm_start": warm,
            }
            return {k: np.asarray(v, dtype=float).ravel() for k, v in rescued.items()}
        wall_s = time.perf_counter() - t0
        out = self._out.tolist()
        self._stats = {
            "success": status == 0,
            "return_status": STATUS_TEXT.get(status, f"status {status}"),
            "iter_count": iterations,
            "t_wall_total": wall_s,
            "retried_cold": retried,
            "fallback": None,
            "mu_final": out[3],
            "regularisation": out[4],
            "backtracks": int(out[5]),
            "warm_start": warm,
            # the derivatives' evaluations (bench_solver's "where the time goes")
            "t_wall_nlp_eval": out[6],
            "n_call_nlp_eval": int(out[7]),
            "gauss_newton_iterations": int(out[8]),
            "second_order_corrections": int(out[9]),
        }
        if self._path_rows.size:
            g, lam_g_out = np.empty(self.n_g), np.empty(self.n_g)
            g[self._dyn_rows], g[self._path_rows] = self._g_dyn, self._c
            lam_g_out[self._dyn_rows], lam_g_out[self._path_rows] = self._lam_dyn, self._lam_c
        else:
            g, lam_g_out = self._g_dyn.copy(), self._lam_dyn.copy()
        return {
            "x": self._w.copy(),
            "f": np.array([out[0]]),
            "g": g,
            "lam_x": self._lam_x.copy(),
            "lam_g": lam_g_out,
            "lam_p": np.zeros(self.n_p),
        }

    def stats(self) -> dict[str, Any]:
        """The statistics of the last call."""
        return dict(self._stats)
