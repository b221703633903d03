"""`--controller autopilot`: the autopilot's own position controller flies the reference.

The load-blind baseline the NMPC is measured against: the same mission reference, sent as
SET_POSITION_TARGET_LOCAL_NED (position and zero velocity, the held heading) at the loop
rate, flown by ArduCopter in GUIDED or PX4 in OFFBOARD position control. The offboard only
observes: the state (with the load from the chosen load source) is recorded exactly as the
control loop records it, so the summary's figures compare like with like.

A 3-D mission (`Mission.is_3d`) is flown the same way in three axes: the reference is the
scenario's 3-D one (`Mission.reference3`, model frame x North, y West, z up) sent with its
East component at the scenario's heading, and the exact 3-D state (`StateEstimate.x3`) is
recorded as the 3-D loop records it (`flight_record3d.FlightRecord3d`, bounded), mission-anchored.

With an excitation (the `swing` mission) the vehicle first flies the scripted pitch doublets
by attitude (ArduCopter GUIDED_NOGPS, PX4 OFFBOARD), then the position controller takes over
at `takeover_s` (ArduCopter: switched back to GUIDED).

Real time only (a lockstep plant waits for attitude setpoints).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from mavlink_bridge import codec
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from mavlink_bridge.vehicle_client import EngagementError, ReceivedBundle, VehicleClient
from slung_load_model import Params
from slung_load_model.frames import model3_to_ned, model_to_ned, yaw_model_to_ned
from slung_load_model.layout3d import S3, swing_magnitude_rad

from .controller_api import Command3d
from .excitation import PitchDoublets, TiltDoublets3d
from .flight_record import FlightRecord
from .flight_record3d import FlightRecord3d
from .loop import LoopResult, StopReason
from .mission import Mission, shift_to_mission_frame
from .mission_figures import SwingAtTakeover
from .timing import LoopTimer
from .watch import OffboardWatch

TELEMETRY_LOST_AFTER_S = 5.0
PROGRESS_EVERY_S = 2.0


class PositionBaselineLoop:
    """See module docstring. `run()` from a hover; returns what `ControlLoop.run` returns."""

    def __init__(
        self,
        client: VehicleClient,
        params: Params,
        mission: Mission,
        *,
        rate_hz: float,
        duration_s: float | None,
        excitation: PitchDoublets | TiltDoublets3d | None = None,
        takeover_s: float = 0.0,
        say: Callable[[str], None] = print,
        wall_clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.client = client
        self.params = params
        self.mission = mission
        self.period_s = 1.0 / rate_hz
        self.duration_s = duration_s
        self.excitation = excitation
        self.takeover_s = takeover_s if excitation is not None else 0.0
        self.say = say
        self._now = wall_clock_s
        self.record = FlightRecord(window=mission.window)
        self.record3: FlightRecord3d | None = (
            FlightRecord3d(mission.window, mission.reference3) if mission.is_3d else None
        )
        self._offset3 = np.zeros(3)
        self.timer = LoopTimer(period_s=self.period_s)
        self.t_s = 0.0
        self._t0_us: int | None = None
        self._offset_xz_m = (0.0, 0.0)
        self._position_phase = False
        self._watch: OffboardWatch | None = None
        self._next_progress_t_s = 0.0
        period = excitation.period_s if excitation is not None else 1.0
        self.swing = SwingAtTakeover(self.takeover_s, period)
        if mission.is_3d:  # the position targets (and any hold) at the scenario's heading
            client.hold_yaw_ned_rad = yaw_model_to_ned(mission.yaw_rad)

    @property
    def _position_mode(self) -> FlightMode:
        return (
            FlightMode.GUIDED if self.client.autopilot is Flavour.ARDUPILOT else FlightMode.OFFBOARD
        )

    def engage(self) -> None:
        """Take the vehicle for the baseline: attitude first with an excitation, else the
        position controller straight away."""
        client, hover_n = self.client, self.params.physics.hover_thrust_n
        if self.excitation is not None or client.autopilot is Flavour.PX4:
            client.engage(hold_thrust_n=hover_n)
        else:
            if client.flight_mode(client.heartbeat) is not FlightMode.GUIDED:
                self._switch(FlightMode.GUIDED)
            client.engagement = None
        if client.autopilot is Flavour.PX4 and client.engagement is not None:
            # PX4 stays in OFFBOARD throughout: judged as the control loop judges it (only
            # heartbeats after the acknowledged switch; PX4 may publish the old mode once)
            self._watch = OffboardWatch(client, client.engagement, wall_clock_s=self._now)
        if self.excitation is None:
            self._start_position_phase()

    def _switch(self, mode: FlightMode) -> None:
        row = wire_mode(self.client.autopilot, mode)
        ack = self.client.command(codec.CMD_DO_SET_MODE, (1.0, *row.command_params), retries=8)
        if not ack.accepted:
            raise EngagementError(
                self.client.explain(
                    f"{row.name} refused for the position baseline ({ack.result_name})"
                )
            )
        self.client.offboard_requested = True

    def _start_position_phase(self) -> None:
        self.client.stop_keepalive()
        if self.client.autopilot is Flavour.ARDUPILOT and self.excitation is not None:
            self._switch(FlightMode.GUIDED)
        self._position_phase = True
        self.say(
            f"position baseline: the autopilot's position controller "
            f"({wire_mode(self.client.autopilot, self._position_mode).name}) flies the reference"
        )

    def run(self) -> LoopResult:
        reason = self._run()
        return LoopResult(reason, self.record, self.timer, self.t_s, "")

    def _run(self) -> StopReason:
        client = self.client
        last_rx = self._now()
        newest: ReceivedBundle | None = None
        unused = False  # the newest bundle has not been acted on yet
        next_cycle = self._now()
        while True:
            client.pump(0.002)
            bundles = client.take_bundles()
            now = self._now()
            if bundles:
                newest, last_rx, unused = bundles[-1], now, True
            if now - last_rx > TELEMETRY_LOST_AFTER_S:
                self.say("no telemetry for 5 s: stopping the baseline")
                return StopReason.TELEMETRY_LOST
            if newest is None or now < next_cycle:
                continue
            next_cycle = max(next_cycle + self.period_s, now + 0.5 * self.period_s)
            fresh, unused = unused, False
            if self._cycle(newest, fresh=fresh):
                return StopReason.DURATION
            if self._left(newest):
                return StopReason.VEHICLE_LEFT

    def _left(self, bundle: ReceivedBundle) -> bool:
        if self._watch is not None:
            if lost := self._watch.check():
                self.say(lost)
                return True
            return False
        hb = self.client.heartbeat
        if hb is None or not self._position_phase:
            return False
        mode = self.client.flight_mode(hb)
        if hb.armed and mode in (self._position_mode, FlightMode.OFFBOARD):
            return False
        self.say(f"the vehicle left the baseline's mode (now {self.client.describe(hb)})")
        return True

    def _cycle(self, bundle: ReceivedBundle, *, fresh: bool) -> bool:
        est = bundle.estimate
        if self._t0_us is None:
            self._t0_us = est.t_boot_us
            sx, sz = self.mission.start_xz_m
            self._offset_xz_m = (sx - float(est.x[0]), sz - float(est.x[1]))
            start3 = np.asarray(self.mission.start_xyz_m, dtype=float)
            self._offset3 = start3 - np.asarray(est.x3[S3.X : S3.Z + 1], dtype=float)
        t = (est.t_boot_us - self._t0_us) / 1e6
        self.t_s = t
        if self.record3 is not None:
            return self._cycle3(bundle, t, fresh=fresh)
        x = shift_to_mission_frame(est.x, self._offset_xz_m)
        self.swing.observe(t, float(x[4]))
        if not self._position_phase and t >= self.takeover_s:
            self._start_position_phase()
        x_ref, z_ref = self.mission.reference_xz_m(t)
        if self._position_phase:
            ned = model_to_ned(x_ref - self._offset_xz_m[0], z_ref - self._offset_xz_m[1])
            self.client.send_position_target(
                (ned.north_m, 0.0, ned.down_m), (0.0, 0.0, 0.0), est.stamp_ms
            )
            theta_cmd, thrust = est.theta_rad, self.params.physics.hover_thrust_n
        else:
            if not isinstance(self.excitation, PitchDoublets):
                raise TypeError("a planar baseline's excitation is PitchDoublets")
            cmd = self.excitation.command_at(t, self.params.physics.hover_thrust_n)
            self.client.send_setpoint(cmd.theta_rad, cmd.thrust_n, est.stamp_ms)
            theta_cmd, thrust = cmd.theta_rad, cmd.thrust_n
        sent = self._now()
        self.timer.record(bundle.received_s, sent, fresh=fresh)
        if fresh and est.load_valid and all(math.isfinite(v) for v in x):
            self.record.add(t, x, theta_cmd, thrust, x_ref)
        elif fresh:
            self.record.hold_cycles += 1
        if t >= self._next_progress_t_s:
            self._next_progress_t_s = t + PROGRESS_EVERY_S
            self.say(
                f"t={t:6.2f} s  x={x[0]:+.3f} m  z={x[1]:+.3f} m  "
                f"phi={math.degrees(x[4]):+7.2f} deg  (autopilot position control)"
            )
        return self.duration_s is not None and t >= self.duration_s - 1e-9

    def _cycle3(self, bundle: ReceivedBundle, t: float, *, fresh: bool) -> bool:
        """A 3-D mission's cycle: the 3-D reference as a position target (North, East, Down),
        the exact 3-D state recorded."""
        assert self.record3 is not None
        est = bundle.estimate
        x3 = np.array(est.x3, dtype=float)
        x3[S3.X : S3.Z + 1] += self._offset3
        swing_rad = swing_magnitude_rad(x3[S3.QX : S3.QZ + 1])
        self.swing.observe(t, swing_rad)
        if not self._position_phase and t >= self.takeover_s:
            self._start_position_phase()
        hover_n = self.params.physics.hover_thrust_n
        if self._position_phase:
            p_ref, _ = self.mission.reference3(np.array([t]))
            target = p_ref[0] - self._offset3  # the autopilot's local frame
            ned = model3_to_ned(float(target[0]), float(target[1]), float(target[2]))
            self.client.send_position_target(
                (ned.north_m, ned.east_m, ned.down_m), (0.0, 0.0, 0.0), est.stamp_ms
            )
            cmd = Command3d(est.roll_rad, est.theta_rad, hover_n)
        else:
            if not isinstance(self.excitation, TiltDoublets3d):
                raise TypeError("a 3-D baseline's excitation is TiltDoublets3d")
            cmd = self.excitation.command3_at(t, hover_n)  # body angles at the held heading
            self.client.send_setpoint3(
                cmd.roll_rad, cmd.theta_rad, self.client.hold_yaw_ned_rad, cmd.thrust_n,
                est.stamp_ms,
            )  # fmt: skip
        self.timer.record(bundle.received_s, self._now(), fresh=fresh)
        if fresh and est.load_valid and bool(np.all(np.isfinite(x3))):
            self.record3.add(t, x3, cmd)
            self.record.samples += 1
        elif fresh:
            self.record.hold_cycles += 1
        if t >= self._next_progress_t_s:
            self._next_progress_t_s = t + PROGRESS_EVERY_S
            swing = math.degrees(swing_rad)
            self.say(
                f"t={t:6.2f} s  x={x3[0]:+.3f} y={x3[1]:+.3f} z={x3[2]:+.3f} m  "
                f"swing={swing:6.2f} deg  (autopilot position control)"
            )
        return self.duration_s is not None and t >= self.duration_s - 1e-9
