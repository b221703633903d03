"""The heading frame of the 3-D controllers: the model frame turned by the held yaw.

A `Controller3d` works at yaw 0 (`offboard.controller_api`). Flying a heading psi (model yaw,
from North toward West), the caller turns every horizontal vector of the state and of the
reference by -psi about z (`slung_load_model.frames.rotate_about_z`) before the controller
sees it; the command's roll and pitch are then tilts in the heading frame, and the plant's
attitude loop, told to hold yaw psi, turns them back (its attitude is R_z(psi) R_y(theta)
R_x(roll)). The point-mass model does not depend on yaw, so this is exact. The in-process
loop (`tools/closed_loop3d.py`) and the offboard process use these same functions, so they
compute the same numbers.

What a controller tracks (`scenario_reference`): a scenario's `[trajectory]` over the whole
horizon (the OCP takes a time-varying reference); a waypoint scenario's waypoint in force at
the step's time, held over the horizon as the planar controllers hold it (no preview of the
next waypoint), so that a planar scenario flown in 3-D is the planar flight.
"""

from __future__ import annotations

import numpy as np

from slung_load_model import FloatArray, Scenario
from slung_load_model.frames import rotate_about_z
from slung_load_model.layout3d import NX3, exact_to_angles

from .controller_api import Reference3d, TrajectoryFn


def exact_in_heading_frame(x_s3: FloatArray, yaw_rad: float) -> FloatArray:
    """An exact 3-D state (`S3`, model frame) in the heading frame: position, velocity, cable
    direction and its rate each turned by -yaw about z."""
    x = np.asarray(x_s3, dtype=float).reshape(NX3)
    if yaw_rad == 0.0:
        return x.copy()
    return np.concatenate(
        [rotate_about_z(x[i : i + 3].tolist(), -yaw_rad) for i in range(0, NX3, 3)]
    )


def prediction_state(x_s3: FloatArray, yaw_rad: float) -> FloatArray:
    """What a 3-D controller is given: the heading-frame state as its `P3` prediction state."""
    return exact_to_angles(exact_in_heading_frame(x_s3, yaw_rad))


def _turn_rows(v: FloatArray, angle_rad: float) -> FloatArray:
    return np.array([rotate_about_z(row, angle_rad) for row in v], dtype=float).reshape(-1, 3)


def trajectory_in_heading_frame(trajectory: TrajectoryFn, yaw_rad: float) -> TrajectoryFn:
    """A model-frame trajectory (e.g. `Scenario.reference3`) seen from the heading frame."""
    if yaw_rad == 0.0:
        return trajectory

    def turned(times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        p, v = trajectory(times_s)
        return _turn_rows(p, -yaw_rad), _turn_rows(v, -yaw_rad)

    return turned


def heading_reference(
    trajectory: TrajectoryFn, input_ref: FloatArray, yaw_rad: float
) -> Reference3d:
    """The `Reference3d` a 3-D controller is given for a model-frame trajectory held at yaw
    `yaw_rad` (model frame): the trajectory in the heading frame, the yaw carried through."""
    return Reference3d(trajectory_in_heading_frame(trajectory, yaw_rad), input_ref, yaw_rad)


def scenario_reference(
    scenario: Scenario, t_s: float, input_ref: FloatArray, yaw_rad: float
) -> Reference3d:
    """The reference a 3-D controller is given at scenario time `t_s` (see the module
    docstring): the trajectory, or the waypoint in force then, in the heading frame."""
    if scenario.trajectory is not None:
        return heading_reference(scenario.trajectory, input_ref, yaw_rad)
    p_now, _ = scenario.reference3(np.array([t_s]))
    held = p_now[0]

    def hold(times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        n = np.asarray(times_s).size
        return np.tile(held, (n, 1)), np.zeros((n, 3))

    return heading_reference(hold, input_ref, yaw_rad)
