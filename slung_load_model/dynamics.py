"""Equations of motion, written once in CasADi symbolics (docs/model.md §1: corrected paper).

One signature everywhere: ``f(x, u, d) -> xdot`` with x = [x, z, vx, vz, phi, omega]
(see `layout`), u = [theta, T] and d = [Fx, Fz, T_phi]. Three variants:

- ``EXACT``: the coupled Lagrange dynamics of a point-mass vehicle and a point-mass load on a
  rigid cable; what the plant simulator integrates.
- ``SIMPLIFIED``: the paper's intended prediction model with its errors corrected: the pivot
  acceleration drives the pendulum and a quasi-static cable force S = m (g cos phi + l omega^2)
  acts on the body (the paper neglects the load's inertia in S).
- ``NO_LOAD``: the same vehicle with the load lumped into its mass (M + m) and no swing
  coupling, for the load-blind MPC baseline. phi and omega evolve freely (omega' = -alpha omega).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import casadi as ca
import numpy as np

from .layout import ND, NU, NX, FloatArray
from .params import Physics


class ModelKind(StrEnum):
    EXACT = "exact"
    SIMPLIFIED = "simplified"
    NO_LOAD = "no_load"


@dataclass(frozen=True)
class Model:
    """A dynamics variant: `f(x, u, d) -> xdot` and `tension(x, u, d) -> S [N]` (CasADi)."""

    kind: ModelKind
    physics: Physics
    f: ca.Function
    tension: ca.Function

    def xdot(self, x: FloatArray, u: FloatArray, d: FloatArray | None = None) -> FloatArray:
        """Numeric evaluation (convenience; hot loops should call `f` on batches)."""
        dd = np.zeros(ND) if d is None else d
        return np.asarray(self.f(x, u, dd), dtype=float).reshape(NX)

    def tension_n(self, x: FloatArray, u: FloatArray, d: FloatArray | None = None) -> float:
        dd = np.zeros(ND) if d is None else d
        return float(self.tension(x, u, dd))


def _symbols() -> tuple[ca.SX, ca.SX, ca.SX]:
    return ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("d", ND)


def build_model(kind: ModelKind | str, physics: Physics) -> Model:
    kind = ModelKind(kind)
    x, u, d = _symbols()
    xdot, s = _rates(kind, physics, x, u, d, physics.cable_length_m)
    f = ca.Function(f"f_{kind.value}", [x, u, d], [xdot], ["x", "u", "d"], ["xdot"])
    tension = ca.Function(f"tension_{kind.value}", [x, u, d], [s], ["x", "u", "d"], ["S"])
    return Model(kind=kind, physics=physics, f=f, tension=tension)


def build_model_cable_input(kind: ModelKind | str, physics: Physics) -> ca.Function:
    """`f(x, u, dl) -> xdot` with the cable length as an input: dl = [Fx, Fz, T_phi, l].

    The same equations as `build_model` (one copy), for a controller that takes the cable
    length as a parameter of its problem (an online estimate, offboard/controllers/
    adaptation.py); `physics.cable_length_m` is not used."""
    kind = ModelKind(kind)
    x, u, dl = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("dl", ND + 1)
    xdot, _ = _rates(kind, physics, x, u, dl[:ND], dl[ND])
    return ca.Function(f"f_{kind.value}_l", [x, u, dl], [xdot], ["x", "u", "dl"], ["xdot"])


def _rates(
    kind: ModelKind, physics: Physics, x: ca.SX, u: ca.SX, d: ca.SX, l: float | ca.SX
) -> tuple[ca.SX, ca.SX]:
    """(xdot, cable tension S) of `kind` as expressions of x, u, d and the cable length l."""
    g = physics.gravity_m_s2
    M = physics.vehicle_mass_kg
    m = physics.load_mass_kg
    alpha = physics.swing_damping_per_s
    vx, vz, phi, om = x[2], x[3], x[4], x[5]
    th, T = u[0], u[1]
    fx, fz, tphi = d[0], d[1], d[2]
    sp, cp = ca.sin(phi), ca.cos(phi)

    if kind is ModelKind.EXACT:
        s = m * (M * l * om**2 + T * ca.cos(phi + th) - fx * sp + fz * cp) / (M + m)
        om_dot = (
            -(T * ca.sin(phi + th) + fx * cp + fz * sp) / (M * l) + tphi / (m * l**2) - alpha * om
        )
        ax = (T * ca.sin(th) + fx + s * sp) / M
        az = (T * ca.cos(th) - M * g + fz - s * cp) / M
    elif kind is ModelKind.SIMPLIFIED:
        s = m * (g * cp + l * om**2)
        ax = (T * ca.sin(th) + fx + s * sp) / M
        az = (T * ca.cos(th) - M * g + fz - s * cp) / M
        om_dot = -((g + az) * sp + ax * cp) / l - alpha * om + tphi / (m * l**2)
    else:
        mt = M + m
        s = ca.SX(0.0) + m * g  # the lumped model carries the load's weight rigidly
        ax = (T * ca.sin(th) + fx) / mt
        az = (T * ca.cos(th) + fz) / mt - g
        om_dot = -alpha * om

    return ca.vertcat(vx, vz, ax, az, om, om_dot), s


def rk4_step(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """One step of length `dt` of classic RK4 with `substeps` sub-steps, as a CasADi Function
    ``F(x, u, d) -> x_next`` (u and d held constant over the step). The sizes are taken from
    `f`, so an augmented model (e.g. with an attitude-lag state) works as well."""
    x, u, d = (ca.SX.sym(n, f.size1_in(i)) for i, n in enumerate(("x", "u", "d")))
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u, d)
        k2 = f(xk + h / 2 * k1, u, d)
        k3 = f(xk + h / 2 * k2, u, d)
        k4 = f(xk + h * k3, u, d)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F_rk4", [x, u, d], [xk], ["x", "u", "d"], ["x_next"])


@dataclass(frozen=True)
class Linearisation:
    """xdot ~ A (x - x0) + B (u - u0) + E d about (x0, u0, d = 0)."""

    a: FloatArray
    b: FloatArray
    e: FloatArray
    x0: FloatArray
    u0: FloatArray


def linearise(model: Model, x0: FloatArray, u0: FloatArray) -> Linearisation:
    x, u, d = _symbols()
    xdot = model.f(x, u, d)
    jac = ca.Function(
        "linearisation",
        [x, u, d],
        [ca.jacobian(xdot, x), ca.jacobian(xdot, u), ca.jacobian(xdot, d)],
    )
    a, b, e = jac(x0, u0, np.zeros(ND))
    return Linearisation(
        a=np.asarray(a, dtype=float),
        b=np.asarray(b, dtype=float),
        e=np.asarray(e, dtype=float),
        x0=np.asarray(x0, dtype=float),
        u0=np.asarray(u0, dtype=float),
    )


def hover_input(physics: Physics) -> FloatArray:
    """The input that holds the system still with the load hanging: theta = 0, T = (M + m) g."""
    return np.array([0.0, physics.hover_thrust_n])
