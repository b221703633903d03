"""The control loop flying a 3-D controller (`controller_api.Controller3d`).

The scheduling is `loop.ControlLoop`'s (lockstep: every bundle answered once, in order;
real time: phase-locked cycles, held commands between bundles); each cycle differs:

- the state is the estimate's exact 3-D state (`StateEstimate.x3`, model frame x North,
  y West, z up), shifted so that the vehicle is at the mission's start at engagement;
- the controller sees it in the heading frame (`heading_frame.prediction_state`: turned by
  minus the held yaw, positions, velocities, the cable direction and its rate) as its
  prediction state, with the mission's reference turned the same way
  (`Mission.reference3d`: a trajectory over the horizon, a waypoint in force held) and the
  measured roll and pitch;
- the command (roll, theta, thrust, the held yaw) goes out as SET_ATTITUDE_TARGET with the
  full quaternion (`VehicleClient.send_setpoint3`); the safe hold is level, hover thrust, at
  the held yaw.

This is, step for step, what the in-process 3-D loop does (`tools/closed_loop3d.py`; the
functions of `offboard/heading_frame.py` are shared with it), so a lockstep flight and the
in-process simulation give the same metrics.

In real time the delay guard and the delay compensation run as in the plane
(`loop.ControlLoop`), with the 3-D prediction (`state_prediction.StatePredictor3d`: the exact
3-D model in the heading frame, roll and pitch lagged): the guard judges the cable direction's
rate against the prediction, the compensation hands the controller the predicted state.

With `--load-source estimate` the 3-D estimator (`SpatialEkf`, through
`load_sources.estimate.EstimateLoadSource`) gives the state (its swing angles turned back into
the exact state) and the disturbance, turned into the heading frame like the state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mavlink_bridge.vehicle_client import ReceivedBundle
from slung_load_model import FloatArray
from slung_load_model.dynamics3d import hover_input3
from slung_load_model.layout3d import S3, angles_to_exact

from .controller_api import Command, Command3d, Controller3d, ControlOutput3d
from .delay_compensation import DelayCompensator3d
from .flight_record3d import FlightRecord3d
from .heading_frame import exact_in_heading_frame, prediction_state
from .load_sources.estimate import heading_disturbance
from .loop import ControlLoop
from .state_prediction import StatePredictor3d

# the bounded record of a 3-D flight (flight_record3d.py); the old name stays importable
Record3d = FlightRecord3d


def _planar_swing(x3: FloatArray) -> tuple[float, float]:
    """(phi, omega) in the x-z plane of an exact 3-D state (the log's planar projection)."""
    qx, qz = float(x3[S3.QX]), float(x3[S3.QZ])
    qdx, qdz = float(x3[S3.QDX]), float(x3[S3.QDZ])
    return math.atan2(qx, -qz), (qx * qdz - qz * qdx) / max(qx * qx + qz * qz, 1e-12)


class ControlLoop3d(ControlLoop):
    """`ControlLoop` with a 3-D controller (see the module docstring)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.controller3d: Controller3d = self.controller  # type: ignore[assignment]
        yaw = self.mission.yaw_rad
        self.yaw_rad = yaw
        self.hold3 = Command3d(0.0, 0.0, self.params.physics.hover_thrust_n, yaw)
        self.client.hold_yaw_ned_rad = 0.0 - yaw  # the keep-alive holds the heading too
        self._last_sent = self.hold3
        self._held3: Command3d | None = None
        self._offset3 = np.zeros(3)
        self._hover_input = hover_input3(self.params.physics)
        self.record3 = FlightRecord3d(self.mission.window, self.mission.reference3)
        # the guard and the compensation (real time) predict with the 3-D model
        self.compensator3: DelayCompensator3d | None = None
        if self.guard is not None or self.compensator is not None:
            predictor3 = StatePredictor3d(self.params)
            if self.guard is not None:
                self.guard.predictor = predictor3
            if self.compensator is not None:
                self.compensator3 = DelayCompensator3d(self.config.compensation, predictor3)
                self.compensator = self.compensator3

    def _cycle(self, bundle: ReceivedBundle, *, fresh: bool) -> bool:
        cfg = self.config
        est = bundle.estimate
        if self._t0_boot_us is None:
            self._t0_boot_us = est.t_boot_us
            start = np.asarray(self.mission.start_xyz_m, dtype=float)
            self._offset3 = start - est.x3[S3.X : S3.Z + 1]
            self._offset_xz_m = (float(self._offset3[0]), float(self._offset3[2]))
        t_s = (est.t_boot_us - self._t0_boot_us) / 1e6
        self._newest = bundle
        self.t_s = t_s
        x3 = np.array(est.x3, dtype=float)
        x3[S3.X : S3.Z + 1] += self._offset3
        x = np.array(est.x, dtype=float)  # the planar projection, for the checks and the log
        x[0] += self._offset_xz_m[0]
        x[1] += self._offset_xz_m[1]
        disturbance: FloatArray | None = None
        if self.load_estimator is not None:
            x3, disturbance = self._spatial_estimate(t_s, est, x3, fresh)
            x[4], x[5] = _planar_swing(x3)
        problem = self._problem(est, x, bundle, fresh)
        if not problem and not np.all(np.isfinite(x3)):
            problem = "non-finite state"
        out: ControlOutput3d | None = None
        cmd: Command3d
        if problem:
            cmd = self.hold3
            self.record.hold_cycles += 1
        elif self._held3 is not None and (
            not fresh or (cfg.paper_timing and t_s < self._next_solve_t_s)
        ):
            cmd = self._held3  # keep the stream alive / hold between paper-timing solves
        else:
            x_ctrl, attitude = prediction_state(x3, self.yaw_rad), (est.roll_rad, est.theta_rad)
            if (c3 := self.compensator3) is not None:
                rtt = self.guard.round_trip_s if self.guard is not None else None
                x_h, attitude = c3.compensate3(exact_in_heading_frame(x3, self.yaw_rad), attitude,
                                               bundle.received_s, self._now(), rtt)  # fmt: skip
                x_ctrl = prediction_state(x_h, 0.0)  # already in the heading frame
            out = self.controller3d.step(
                t_s,
                x_ctrl,
                self.mission.reference3d(t_s, self._hover_input),
                attitude=attitude,
                disturbance=disturbance,
            )
            cmd = out.command
            self._held3 = cmd
            self._after_solve(out, t_s, self.compensator3)
        self._warn_transition(problem)
        self._last_sent = cmd
        self._send_counting_clamps(cmd, est.stamp_ms)
        sent_s = self._now()
        if self.load_estimator is not None:
            self.load_estimator.flown(
                cmd.roll_rad, cmd.theta_rad, cmd.thrust_n, self._sent_t_s(t_s, bundle, sent_s)
            )
        self._guard3(bundle, t_s, x3, cmd, sent_s, fresh=fresh and not problem)
        latency_s = self.timer.record(bundle.received_s, sent_s, fresh=fresh)
        self._last_cycle_s = sent_s
        if fresh and not problem:
            self.record3.add(t_s, x3, cmd)
            self.record.samples += 1
        if self.diagnostics is not None:
            planar_cmd = Command(theta_rad=cmd.theta_rad, thrust_n=cmd.thrust_n)
            self.diagnostics.write(t_s, est, x, planar_cmd, out, problem, latency_s, fresh,
                                   x3=x3, cmd3=cmd, **self._estimate_field(fresh))  # fmt: skip
        self._progress3(t_s, x3, cmd, out)
        return cfg.duration_s is not None and t_s >= cfg.duration_s - 1e-9

    def _guard3(
        self, bundle: ReceivedBundle, t_s: float, x3: FloatArray, cmd: Command3d, sent_s: float,
        *, fresh: bool,
    ) -> None:  # fmt: skip
        """The delay guard's and the compensation's bookkeeping, as `ControlLoop._cycle`'s."""
        if (c3 := self.compensator3) is not None:
            c3.note_sent(sent_s, cmd)
        if not fresh or self.guard is None:
            return
        acting = None
        if c3 is not None and c3.last_horizon_s > 0.0:
            acting = c3.segments(bundle.received_s, c3.last_link_s, 3.0 * self.config.period_s)
        est = bundle.estimate
        self._degraded = self.guard.on_cycle(
            t_s, bundle.received_s, exact_in_heading_frame(x3, self.yaw_rad),
            (est.roll_rad, est.theta_rad), cmd, self.config.period_s, acting,
        )  # fmt: skip

    def _spatial_estimate(
        self, t_s: float, est: Any, x3: FloatArray, fresh: bool
    ) -> tuple[FloatArray, FloatArray | None]:
        """(exact 3-D state, heading-frame disturbance) from the 3-D estimator (see
        `ControlLoop._planar_estimate`); until it is valid: the measured position and
        velocity, the load hanging."""
        assert self.load_estimator is not None
        if not fresh and self._estimated is not None:
            return self._estimated
        e = self.load_estimator.update(t_s, est, x3[S3.X : S3.Z + 1], x3[S3.VX : S3.VZ + 1])
        self.estimate = e
        if e.valid:
            exact = np.asarray(angles_to_exact(e.x), dtype=float)
            self._estimated = (exact, heading_disturbance(e.disturbance, self.yaw_rad))
        else:
            hanging = np.array(x3, dtype=float)
            hanging[S3.QX : S3.QZ + 1] = (0.0, 0.0, -1.0)
            hanging[S3.QDX : S3.QDZ + 1] = 0.0
            self._estimated = (hanging, None)
        return self._estimated

    def _progress3(
        self, t_s: float, x3: FloatArray, cmd: Command3d, out: ControlOutput3d | None
    ) -> None:
        if t_s - self._last_progress_t_s < self.config.progress_every_s - 1e-9:
            return
        self._last_progress_t_s = t_s
        solve = f"{out.diagnostics.solve_time_s * 1e3:.2f} ms" if out is not None else "held"
        q = x3[S3.QX : S3.QZ + 1]
        swing = math.degrees(math.acos(max(-1.0, min(1.0, -float(q[2])))))
        self.say(
            f"t={t_s:6.2f} s  x={x3[0]:+.3f} y={x3[1]:+.3f} z={x3[2]:+.3f} m  swing={swing:6.2f} "
            f"deg  roll_cmd={math.degrees(cmd.roll_rad):+6.2f} theta_cmd="
            f"{math.degrees(cmd.theta_rad):+6.2f} deg  T={cmd.thrust_n:5.1f} N  solve {solve}"
        )
