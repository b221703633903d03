"""One extended-Kalman-filter cycle as a single CasADi Function (docs/estimation.md).

    step(x, P, dt, u_flown, u_now, z, mask, q, r) -> (x_next, P_next, innovation)

- Prediction: one RK4 step of the estimator's continuous model `f(x, u)` over `dt` with the
  input flown over the interval (`u_flown`); the transition Jacobian F = d x_next / d x is
  CasADi's; P = F P F' + diag(q) dt (q: process-noise spectral densities, per state).
- Correction: the measurement model `h(x, u_now)` and its Jacobian H at the predicted state,
  fused one scalar at a time (Joseph form), which needs a diagonal R (`r`: variances) and
  lets a measurement be switched off: `mask[i] = 0` leaves state and covariance untouched by
  z[i] (the caller zeroes a missing z[i]; a NaN must never reach the Function).

One call per cycle keeps the Python overhead at one CasADi evaluation (the estimator's time
budget is 0.2 ms; docs/estimation.md has the measured figure).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from slung_load_model import FloatArray

from ..controllers.compile_cache import CompileError, cache_dir, cached_library, find_c_compiler


@dataclass(frozen=True)
class EkfFunctions:
    step: ca.Function  # compiled where a C compiler works (`compiled_step`)
    measure: ca.Function  # h(x, u_now) -> z predicted (for diagnostics and initialisation)
    nx: int
    nz: int


def build_ekf(f: ca.Function, h: ca.Function, name: str, *, compiled: bool = True) -> EkfFunctions:
    """The EKF cycle of the model `f(x, u) -> xdot` and measurements `h(x, u) -> z`;
    `compiled`: the step as C from the on-disk cache (`compiled_step`)."""
    nx, nu = int(f.size1_in(0)), int(f.size1_in(1))
    nz = int(h.size1_out(0))
    x = ca.SX.sym("x", nx)
    p = ca.SX.sym("P", nx, nx)
    dt = ca.SX.sym("dt")
    u_flown = ca.SX.sym("u_flown", nu)
    u_now = ca.SX.sym("u_now", nu)
    z = ca.SX.sym("z", nz)
    mask = ca.SX.sym("mask", nz)
    q = ca.SX.sym("q", nx)
    r = ca.SX.sym("r", nz)

    k1 = f(x, u_flown)
    k2 = f(x + dt / 2 * k1, u_flown)
    k3 = f(x + dt / 2 * k2, u_flown)
    k4 = f(x + dt * k3, u_flown)
    x_pred = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    jac_f = ca.jacobian(x_pred, x)
    p_pred = jac_f @ p @ jac_f.T + ca.diag(q) * dt

    xs = ca.SX.sym("xs", nx)
    jac_h_fn = ca.Function("jac_h", [xs, u_now], [h(xs, u_now), ca.jacobian(h(xs, u_now), xs)])
    z_pred, jac_h = jac_h_fn(x_pred, u_now)
    xk, pk = x_pred, p_pred
    innovation = z - z_pred
    eye = ca.SX.eye(nx)
    for i in range(nz):
        hi = jac_h[i, :]
        # the linearised innovation of z_i at the current (partly corrected) state
        nu_i = innovation[i] - hi @ (xk - x_pred)
        s_i = hi @ pk @ hi.T + r[i]
        gain = mask[i] * (pk @ hi.T) / s_i
        xk = xk + gain * nu_i
        a = eye - gain @ hi
        pk = a @ pk @ a.T + gain @ gain.T * r[i]
    pk = 0.5 * (pk + pk.T)
    step = ca.Function(
        f"{name}_ekf_step",
        [x, p, dt, u_flown, u_now, z, mask, q, r],
        [xk, pk, innovation],
        ["x", "P", "dt", "u_flown", "u_now", "z", "mask", "q", "r"],
        ["x_next", "P_next", "innovation"],
    )
    measure = ca.Function(f"{name}_measure", [x, u_now], [h(x, u_now)])
    if compiled:
        step = compiled_step(step)
    return EkfFunctions(step=step, measure=measure, nx=nx, nz=nz)


def compiled_step(fn: ca.Function, *, cache: Path | None = None) -> ca.Function:
    """`fn` compiled to C through the controllers' on-disk cache (`compile_cache`), or `fn`
    itself when no C compiler works (about 10x slower: the SX virtual machine)."""
    compiler = find_c_compiler()
    if compiler is None:
        return fn
    name = fn.name()

    def write_sources(build_dir: Path) -> list[Path]:
        code = ca.CodeGenerator(f"{name}_gen", {"with_header": False})
        code.add(fn)
        path = build_dir / f"{name}.c"
        path.write_text(code.dump())
        return [path]

    try:
        library, _ = cached_library(
            fn.serialize().encode(), write_sources, cache_dir(cache), compiler, prefix=name
        )
        return ca.external(name, str(library))
    except (CompileError, OSError, RuntimeError):
        return fn


class BufferedStep:
    """Calls a CasADi Function through preallocated numpy buffers (CasADi's FunctionBuffer):
    about 10 us per EKF cycle against about 100 us for converting the arguments each call.

    The arguments are written straight into the buffers (a matrix through a column-major view
    of its buffer), the results copied out once: the Python around the compiled cycle is a
    few microseconds."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._buffer, self._trigger = fn.buffer()
        self._ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._ins):
            self._buffer.set_arg(i, a.data)  # type: ignore[call-arg]  # the stub's size is optional
        for i, a in enumerate(self._outs):
            self._buffer.set_res(i, a.data)  # type: ignore[call-arg]
        # what each argument is written through: a matrix's column-major view of its buffer
        self._in_views = [
            a.reshape((fn.size1_in(i), fn.size2_in(i)), order="F") if fn.size2_in(i) > 1 else a
            for i, a in enumerate(self._ins)
        ]
        self._out_views = [
            o.reshape((fn.size1_out(i), fn.size2_out(i)), order="F") if fn.size2_out(i) > 1 else o
            for i, o in enumerate(self._outs)
        ]

    def __call__(self, *args: object) -> tuple[FloatArray, FloatArray, FloatArray]:
        for a, v in zip(self._in_views, args, strict=True):
            a[...] = v  # type: ignore[call-overload]  # scalars and vectors broadcast
        self._trigger()
        x, p, innovation = (o.copy() for o in self._out_views)
        return x, p, innovation
