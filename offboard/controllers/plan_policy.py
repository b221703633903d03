"""What the planar and the 3-D predictive controllers share: the last good plan and how long it
applies, one solver call judged (converged, or which failure), the shifted-plan fallback input,
a failure's diagnostics, and the attitude-lag propagation.

The policy (docs/controllers.md): a step solves the OCP warm-started from the last good plan;
on an exception, a non-finite solution or non-convergence it falls back to that plan's input
for the current time while the plan covers it (else the controller's LQR, else hover) and
counts the failure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from slung_load_model import FloatArray

from ..controller_api import Diagnostics, FallbackKind, SolveStatus

# sqpmethod's status when it stops at max_iter: the expected outcome of one RTI step.
RTI_OK_STATUSES = ("Solve_Succeeded", "Maximum_Iterations_Exceeded")


@dataclass(frozen=True)
class Plan:
    """The last good solution: when it was computed, the primal w and the multipliers."""

    t_s: float
    w: FloatArray
    lam_w: FloatArray
    lam_g: FloatArray


def plan_elapsed_s(plan: Plan | None, t_s: float, horizon_s: float) -> float | None:
    """Time since `plan` was computed, or None when it does not apply (none, a time that is
    not finite, earlier than the plan, or past its horizon)."""
    if plan is None or not math.isfinite(t_s):
        return None
    elapsed = t_s - plan.t_s
    return elapsed if 0.0 <= elapsed < horizon_s - 1e-9 else None


@dataclass(frozen=True)
class Solved:
    """A solve that converged (or, for RTI, took its step): the new plan's numbers."""

    w: FloatArray
    lam_w: FloatArray
    lam_g: FloatArray
    cost: float
    solve_time_s: float
    iterations: int
    status_text: str


@dataclass(frozen=True)
class Failed:
    """A solve that did not give a usable plan."""

    status: SolveStatus
    solve_time_s: float
    iterations: int
    message: str


class NlpCall(Protocol):
    """What `solve_nlp` calls: an nlpsol, or `solvers.BufferedSolver` (keyword arguments in,
    a dict of results out, the last call's statistics)."""

    def __call__(self, **args: Any) -> Mapping[str, Any]: ...

    def stats(self) -> Mapping[str, Any]: ...


def solve_nlp(solver: NlpCall, rti: bool, **args: Any) -> Solved | Failed:
    """Call the nlpsol with `args` (x0, p, lbx, ..., lam_g0) and judge the outcome: an
    exception is SOLVER_ERROR, a non-finite solution or cost NAN, a solver that neither
    succeeded nor (RTI) took its one step NOT_CONVERGED."""
    try:
        sol = solver(**args)
        stats = solver.stats()
    except Exception as exc:
        return Failed(SolveStatus.SOLVER_ERROR, 0.0, 0, f"{type(exc).__name__}: {exc}")
    solve_time = float(stats.get("t_wall_total", 0.0))
    iterations = int(stats.get("iter_count", 0))
    status_text = str(stats.get("return_status", ""))
    w = np.asarray(sol["x"], dtype=float).ravel()
    cost = float(np.asarray(sol["f"], dtype=float).reshape(-1)[0])
    if not (np.all(np.isfinite(w)) and math.isfinite(cost)):
        return Failed(
            SolveStatus.NAN, solve_time, iterations, f"non-finite solution ({status_text})"
        )
    converged = bool(stats.get("success", False)) or (rti and status_text in RTI_OK_STATUSES)
    if not converged:
        return Failed(SolveStatus.NOT_CONVERGED, solve_time, iterations, status_text)
    lam_w = np.asarray(sol["lam_x"], dtype=float).ravel()
    lam_g = np.asarray(sol["lam_g"], dtype=float).ravel()
    return Solved(w, lam_w, lam_g, cost, solve_time, iterations, status_text)


class PlannedOcp(Protocol):
    """What the shifted-plan fallback needs of an OCP (`ocp.Ocp`, `ocp3d.Ocp3d`)."""

    @property
    def u_min(self) -> FloatArray: ...

    @property
    def u_max(self) -> FloatArray: ...

    def interval_at(self, t_s: float) -> int: ...

    def unpack(self, w: FloatArray) -> tuple[FloatArray, FloatArray]: ...


def shifted_plan_input(
    ocp: PlannedOcp, plan: Plan | None, elapsed_s: float | None
) -> FloatArray | None:
    """The plan's input for `elapsed_s` after it was computed, saturated; None when there is
    no plan that applies or its input is not finite."""
    if plan is None or elapsed_s is None:
        return None
    _, inputs = ocp.unpack(plan.w)
    u = np.clip(inputs[ocp.interval_at(elapsed_s)], ocp.u_min, ocp.u_max)
    return u if np.all(np.isfinite(u)) else None


def failure_diagnostics(
    status: SolveStatus,
    solve_time_s: float,
    iterations: int,
    fallback: FallbackKind,
    failures_total: int,
    message: str,
) -> Diagnostics:
    """The diagnostics of a step that used a fallback."""
    return Diagnostics(
        status=status,
        solve_time_s=solve_time_s,
        iterations=iterations,
        fallback=fallback,
        failures_total=failures_total,
        message=message,
    )
