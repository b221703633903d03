"""The contract every controller honours (NMPC, load-blind MPC, LQR).

A controller is pure: given time, the estimated state (model frame, see
`slung_load_model.layout`), the reference and, optionally, the measured pitch, it returns a
command (pitch theta [rad], collective thrust T [N]) and diagnostics. It holds no sockets,
clocks or loggers; `step()` never raises (failures are reported in `Diagnostics.status`
with a safe command).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np

from slung_load_model import FloatArray, Params, hover_input, state


@dataclass(frozen=True)
class Reference:
    """Set-point for the whole horizon: a state and an input (hover thrust by default)."""

    state: FloatArray
    input: FloatArray

    @staticmethod
    def hover_at(params: Params, x_m: float = 0.0, z_m: float = 0.0) -> Reference:
        return Reference(state=state(x_m=x_m, z_m=z_m), input=hover_input(params.physics))


@dataclass(frozen=True)
class Command:
    theta_rad: float
    thrust_n: float

    def as_array(self) -> FloatArray:
        return np.array([self.theta_rad, self.thrust_n])


class SolveStatus(StrEnum):
    OK = "ok"  # converged (or, for RTI, the one step taken succeeded)
    NOT_CONVERGED = "not_converged"  # iteration limit / solver gave up: fallback used
    NAN = "nan"  # NaN in the input state or the solution: fallback used
    SOLVER_ERROR = "solver_error"  # exception inside the solver: fallback used


class FallbackKind(StrEnum):
    NONE = "none"
    SHIFTED_PLAN = "shifted_plan"  # the previous plan, shifted by the elapsed time
    LQR = "lqr"  # the hover LQR, saturated
    HOVER = "hover"  # level, hover thrust (no finite state to act on)


@dataclass(frozen=True)
class Diagnostics:
    status: SolveStatus
    solve_time_s: float  # the solver call's wall time (a diagnostic: no command depends on it)
    iterations: int
    fallback: FallbackKind = FallbackKind.NONE
    failures_total: int = 0  # failures counted since construction / reset
    cost: float = float("nan")
    predicted_states: FloatArray | None = None  # (N + 1, 6) or None
    predicted_inputs: FloatArray | None = None  # (N, 2) or None
    message: str = ""


def direct_diagnostics(status: SolveStatus, failures_total: int, message: str) -> Diagnostics:
    """Diagnostics of a controller without a solver (the LQRs): on a failure, the hover
    command was given."""
    return Diagnostics(
        status=status,
        solve_time_s=0.0,
        iterations=0,
        fallback=FallbackKind.NONE if status is SolveStatus.OK else FallbackKind.HOVER,
        failures_total=failures_total,
        message=message,
    )


@dataclass(frozen=True)
class ControlOutput:
    command: Command
    diagnostics: Diagnostics
    extra: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """One control step: `step(t_s, x, ref, theta_rad, disturbance) -> ControlOutput`. See
    module docstring.

    `theta_rad` is the measured pitch (model frame), used by controllers whose prediction
    models the attitude loop; without it they estimate it from their own commands.
    `disturbance` is [Fx, Fz, T_phi] (`slung_load_model.layout.D`) held over the prediction,
    e.g. an estimator's wind and hover-thrust estimates (`offboard.estimation`); None = none.
    Controllers without a disturbance model ignore it.
    """

    name: str

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_rad: float | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput: ...

    def reset(self) -> None:
        """Forget warm starts and counters (a new flight)."""
        ...


# --- the 3-D contract (issue 11) ----------------------------------------------------------
# A 3-D controller works at yaw 0 in the model frame (x North, y West, z up; state `P3` of
# slung_load_model.layout3d). The caller turns states and references into the heading frame
# with slung_load_model.frames.rotate_about_z(v, -yaw) (positions and velocities alike) and
# the command's tilt back; the controller only carries the held yaw through to its command.

TrajectoryFn = Callable[[FloatArray], tuple[FloatArray, FloatArray]]


@dataclass(frozen=True)
class Reference3d:
    """A reference trajectory: `trajectory(times_s)` gives the positions (n, 3) [m] and
    velocities (n, 3) [m/s] at absolute times (n,) [s]; `input` is the reference input
    [roll, theta, T] (hover by default), `yaw_rad` the heading to hold."""

    trajectory: TrajectoryFn
    input: FloatArray
    yaw_rad: float = 0.0

    def at(self, times_s: FloatArray) -> FloatArray:
        """(n, 6): position and velocity at each time."""
        t = np.asarray(times_s, dtype=float).reshape(-1)
        p_m, v_m_s = self.trajectory(t)
        return np.hstack(
            [np.asarray(p_m, dtype=float).reshape(t.size, 3), np.asarray(v_m_s).reshape(t.size, 3)]
        )

    @staticmethod
    def hover_at(
        params: Params, p_m: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0
    ) -> Reference3d:
        """Hold one position (zero velocity) at hover thrust."""
        p = np.asarray(p_m, dtype=float)

        def hold(t: FloatArray) -> tuple[FloatArray, FloatArray]:
            return np.tile(p, (t.size, 1)), np.zeros((t.size, 3))

        return Reference3d(hold, _hover_input3(params), yaw_rad)

    @staticmethod
    def from_samples(
        params: Params,
        times_s: FloatArray,
        p_m: FloatArray,
        v_m_s: FloatArray,
        yaw_rad: float = 0.0,
    ) -> Reference3d:
        """A trajectory sampled at node times (increasing), interpolated linearly between
        them and held beyond the ends."""
        ts = np.asarray(times_s, dtype=float)
        ps, vs = np.asarray(p_m, dtype=float), np.asarray(v_m_s, dtype=float)

        def sampled(t: FloatArray) -> tuple[FloatArray, FloatArray]:
            p = np.column_stack([np.interp(t, ts, ps[:, j]) for j in range(3)])
            v = np.column_stack([np.interp(t, ts, vs[:, j]) for j in range(3)])
            return p, v

        return Reference3d(sampled, _hover_input3(params), yaw_rad)


def _hover_input3(params: Params) -> FloatArray:
    return np.array([0.0, 0.0, params.physics.hover_thrust_n])


@dataclass(frozen=True)
class Command3d:
    roll_rad: float  # + = right side down (tilts the thrust toward -y, East)
    theta_rad: float  # the planar model's pitch (+ = nose down)
    thrust_n: float
    yaw_rad: float = 0.0  # the held heading (from the reference)

    def as_array(self) -> FloatArray:
        """[roll, theta, T] (the yaw is not an input of the prediction models)."""
        return np.array([self.roll_rad, self.theta_rad, self.thrust_n])


@dataclass(frozen=True)
class ControlOutput3d:
    command: Command3d
    diagnostics: Diagnostics  # predicted states (N + 1, 10), inputs (N, 3) for the 3-D OCP
    extra: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Controller3d(Protocol):
    """One 3-D control step: `step(t_s, x (P3, 10), ref, attitude) -> ControlOutput3d`.

    `attitude` is the measured (roll, theta) [rad] in the heading frame, used by controllers
    whose prediction models the attitude loop; without it they estimate it from their own
    commands. `disturbance` is the external force on the vehicle and on the load (6 numbers,
    layout `slung_load_model.layout3d.D3`, heading frame like the state) held over the
    prediction, e.g. an estimator's wind: given the true force, a controller leaves no steady
    offset (offset-free control). None, or a vector that is not 6 finite numbers, means no
    disturbance (an estimator that has lost its way does not take the controller with it).
    `step()` never raises.
    """

    name: str

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference3d,
        attitude: tuple[float, float] | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput3d: ...

    def reset(self) -> None:
        """Forget warm starts and counters (a new flight)."""
        ...
