"""The fixed-rate control loop on live telemetry.

Each cycle takes the newest telemetry bundle, checks it (stale or lost load sensor -> the safe
hold command: level, hover thrust, with a warning), runs the controller (or, with paper
timing, re-sends the held command between solves every `solve_period_s`), and sends the
setpoint stamped with the bundle's autopilot time.

Clocks: the scenario time is autopilot time, t = bundle time - time of the first bundle after
engagement, so control and staleness logic work unchanged when the simulator runs faster
than real time.

- Lockstep: every bundle is answered, in order, as soon as it arrives (the plant waits); the
  client's keep-alive is off, so only the controller answers. A bundle with a part missing
  (a lost datagram) is not answered: the plant re-sends it. A bundle already answered (the
  plant's re-send after a lost answer, or a duplicate) gets the same setpoint again without a
  new solve, and an older one nothing, so a lossy link gives the clean link's flight.
- Real time: cycles run at `rate_hz` phase-locked to telemetry: a new bundle starts a cycle
  once 0.75 period has passed since the previous one began (from its start: measured from its
  send, a solve longer than a quarter period would leave every later bundle waiting as long);
  without a new bundle a cycle runs at 1.5 periods and re-sends the held command (or hold once
  the telemetry is 0.5 s old), so the autopilot's setpoint stream never stops. Bundles
  superseded by a newer one are counted. The client's keep-alive stays on and fills any gap
  (before the first bundle, say). A bundle no newer than one already taken (a duplicate, or
  one overtaken on the link) is dropped and counted.

Real time only (lockstep has no delay to guard or compensate: the plant waits):
- the delay guard (`link_guard.LinkGuard`: excess telemetry delay, TIMESYNC round trip,
  the model's one-cycle prediction error) stops the loop with LINK_DEGRADED when the link is
  too slow or the vehicle does not follow the model; the caller hands back to hold;
- the known-delay compensation (`delay_compensation.DelayCompensator`, off by default)
  hands the controller the state predicted over the latency instead of the measured one.

With `--load-source estimate` (`load_estimator`, `load_sources.estimate.EstimateLoadSource`)
each fresh bundle goes through the estimator first: the controller flies on the estimate's
state with its wind and hover-thrust shortfall as the prediction's disturbance (offset-free),
and no load message is waited for (a missing one is no reason to hold).

Control holds while the heartbeats received after the accepted switch show the vehicle
armed in the offboard mode (`watch.OffboardWatch`); when it is lost, the stop message names
the autopilot's own recent reasons.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, cast

import numpy as np

from mavlink_bridge.codec import StateEstimate
from mavlink_bridge.rate_limit import RateLimitedSay
from mavlink_bridge.vehicle_client import ReceivedBundle, VehicleClient
from slung_load_model import FloatArray, Params
from slung_load_model.frames import yaw_model_to_ned

from .controller_api import (
    Command,
    Command3d,
    Controller,
    Controller3d,
    ControlOutput,
    ControlOutput3d,
    SolveStatus,
)
from .delay_compensation import CompensationMode, DelayCompensator
from .diagnostics import DiagnosticsLog
from .errors import OffboardError
from .estimation import Estimate
from .flight_record import FlightRecord
from .link_guard import GuardConfig, LinkGuard
from .load_sources.estimate import EstimateLoadSource
from .mission import Mission, shift_to_mission_frame
from .state_prediction import StatePredictor
from .timing import LoopTimer
from .watch import OffboardWatch

AnyCommand = Command | Command3d


class StopReason(StrEnum):
    DURATION = "duration"
    INTERRUPTED = "interrupted"
    VEHICLE_LEFT = "vehicle_left_offboard"
    TELEMETRY_LOST = "telemetry_lost"
    LINK_DEGRADED = "link_degraded"  # the delay guard: too slow, or not following the model


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = 50.0
    lockstep: bool = False
    paper_timing: bool = False
    solve_period_s: float = 1.0 / 3.0
    duration_s: float | None = None
    stale_after_s: float = 0.5
    telemetry_lost_after_s: float = 5.0  # wall seconds without any bundle: give up
    progress_every_s: float = 5.0  # scenario seconds between progress lines
    # None: no guard, no TIMESYNC, no model (the loop alone, as its unit tests drive it);
    # the offboard process passes its options' (enabled by default).
    guard: GuardConfig | None = None
    compensation: CompensationMode = field(default_factory=CompensationMode)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def resolve_every(self) -> int:
        """Cycles between solves with paper timing."""
        return max(1, round(self.solve_period_s * self.rate_hz))


@dataclass
class LockstepRepairs:
    """What the lockstep loop did about a lossy link (all zero on a clean one)."""

    incomplete: int = 0  # bundles with a part missing: not answered (the plant re-sends)
    answered_again: int = 0  # bundles already answered: the same setpoint again, no solve
    stale: int = 0  # bundles older than the last answered one: ignored

    @property
    def total(self) -> int:
        return self.incomplete + self.answered_again + self.stale


@dataclass
class LoopResult:
    reason: StopReason
    record: FlightRecord
    timer: LoopTimer
    duration_s: float
    message: str = ""  # why it stopped, with the autopilot's own reasons (lost control)


class ControlLoop:
    def __init__(
        self,
        client: VehicleClient,
        controller: Controller | Controller3d,
        params: Params,
        mission: Mission,
        config: LoopConfig,
        *,
        diagnostics: DiagnosticsLog | None = None,
        say: Callable[[str], None] = print,
        wall_clock_s: Callable[[], float] = time.monotonic,
        load_estimator: EstimateLoadSource | None = None,
    ) -> None:
        self.client = client
        self.load_estimator = load_estimator
        self.estimate: Estimate | None = None  # the newest bundle's (load_estimator only)
        self._estimated: tuple[FloatArray, FloatArray | None] | None = None
        self.controller = controller
        self.params = params
        self.mission = mission
        self.config = config
        self.diagnostics = diagnostics
        self.say = say
        self._now = wall_clock_s
        self._say_limited = RateLimitedSay(say, clock_s=wall_clock_s)  # per-cycle warnings
        self.hold = Command(theta_rad=0.0, thrust_n=params.physics.hover_thrust_n)
        self.record = FlightRecord(window=mission.window)
        self.timer = LoopTimer(period_s=config.period_s)
        self._t0_boot_us: int | None = None
        self._offset_xz_m = (0.0, 0.0)
        self._held: Command | None = None
        self._next_solve_t_s = 0.0
        self._hold_reason = ""
        self._last_cycle_s = -math.inf
        self._last_start_s = -math.inf  # when the newest cycle began (real time)
        self._last_rx_s = self._now()
        self._newest: ReceivedBundle | None = None
        self._last_progress_t_s = -math.inf
        self.t_s = 0.0
        self.stop_message = ""
        self.lockstep_repairs = LockstepRepairs()
        self._answered: tuple[int, AnyCommand] | None = None  # lockstep: (time, answer)
        self._last_sent: AnyCommand = self.hold
        realtime = not config.lockstep
        wanted = config.guard is not None or not config.compensation.off
        predictor = StatePredictor(params) if realtime and wanted else None
        # In real time the guard always measures (the compensation needs its round trip);
        # it stops the flight only when enabled.
        self.guard = (
            LinkGuard(
                config.guard or GuardConfig(enabled=False),
                predictor,
                compensated=not config.compensation.off,
            )
            if predictor is not None
            else None
        )
        self.compensator = (
            DelayCompensator(config.compensation, predictor)
            if predictor is not None and not config.compensation.off
            else None
        )
        self._next_timesync_s = -math.inf
        self._round_trips_seen_s = -math.inf
        self._degraded = ""
        self.out_of_order_bundles = 0  # real time: duplicates and overtaken bundles dropped

    # -- the loop ----------------------------------------------------------------------------
    def run(self, should_stop: Callable[[], bool] = lambda: False) -> LoopResult:
        """Fly from the engagement (`client.engage()` must have returned) to a stop."""
        reason = self._run(should_stop)
        if (r := self.lockstep_repairs).total:
            self.say(
                f"lockstep repairs: {r.incomplete} incomplete bundles waited for, "
                f"{r.answered_again} re-sent bundles answered again, {r.stale} stale ignored"
            )
        if self.guard is not None or self.compensator is not None:
            self.say(self.describe_link())
        return LoopResult(reason, self.record, self.timer, self.t_s, self.stop_message)

    def describe_link(self) -> str:
        """One line: what the guard measured and what the compensation did."""
        parts = []
        if self.guard is not None:
            g = self.guard.stats()
            rtt = "n/a" if g.round_trip_s is None else f"{g.round_trip_s * 1e3:.1f} ms"
            top = "" if g.max_round_trip_s is None else f" (max {g.max_round_trip_s * 1e3:.1f} ms)"
            parts.append(
                f"link guard: excess telemetry delay max {g.max_excess_delay_s * 1e3:.1f} ms, "
                f"round trip {rtt}{top}, load rate prediction error max "
                f"{g.max_prediction_error_rad_s:.3f} rad/s"
                + (f"; TRIPPED: {g.tripped}" if g.tripped else "")
            )
        if self.out_of_order_bundles:
            parts.append(f"{self.out_of_order_bundles} duplicate or out-of-order bundles dropped")
        if (c := self.compensator) is not None:
            parts.append(
                f"delay compensation {c.mode.describe()}: {c.compensated} cycles, horizon "
                f"last {c.last_horizon_s * 1e3:.1f} ms, max {c.max_horizon_s * 1e3:.1f} ms"
            )
        return "; ".join(parts)

    def _stop(self, reason: StopReason, message: str) -> StopReason:
        self.stop_message = message
        self.say(message)
        return reason

    def _run(self, should_stop: Callable[[], bool]) -> StopReason:
        cfg = self.config
        if self.client.engagement is None:
            raise OffboardError("ControlLoop.run() before the vehicle was engaged")
        watch = OffboardWatch(self.client, self.client.engagement, wall_clock_s=self._now)
        pending: ReceivedBundle | None = None
        self._last_rx_s = self._now()
        while True:
            if should_stop():
                return StopReason.INTERRUPTED
            if cfg.lockstep:
                self.client.pump(0.01)
            else:
                wait = self._last_start_s + 0.75 * cfg.period_s - self._now()
                self.client.pump(min(max(wait, 0.0), 0.005) if pending else 0.002)
                self._timesync()
            new = self.client.take_bundles()
            now = self._now()
            if new:
                self._last_rx_s = now
            if lost := watch.check():
                message = self.client.explain(lost, "Stopping; the autopilot's mode stands")
                return self._stop(StopReason.VEHICLE_LEFT, message)
            if cfg.lockstep:
                for b in new:
                    if self._lockstep_answer(b):
                        return StopReason.DURATION
            else:
                new = self._in_order(new, pending)
                if new:
                    if pending is not None:
                        self.timer.skipped_bundles += 1
                    self.timer.skipped_bundles += len(new) - 1
                    pending = new[-1]
                if pending is not None and now >= self._last_start_s + 0.75 * cfg.period_s:
                    b, pending = pending, None
                    self._last_start_s = now  # from the start: a solve does not push it on
                    if self._cycle(b, fresh=True):
                        return StopReason.DURATION
                    if self._degraded:
                        return self._stop(
                            StopReason.LINK_DEGRADED,
                            f"{self._degraded}: stopping, handing the vehicle back to hold",
                        )
                elif self._newest is not None and now >= self._last_cycle_s + 1.5 * cfg.period_s:
                    self._last_start_s = now
                    if self._cycle(self._newest, fresh=False):
                        return StopReason.DURATION
            if now - self._last_rx_s > cfg.telemetry_lost_after_s:
                return self._stop(
                    StopReason.TELEMETRY_LOST,
                    f"no telemetry for {cfg.telemetry_lost_after_s:.0f} s: stopping. Check the "
                    "link and that the autopilot (or simulator) is still running",
                )

    def _in_order(
        self, new: list[ReceivedBundle], pending: ReceivedBundle | None
    ) -> list[ReceivedBundle]:
        """Real time: only bundles newer than any taken so far (a duplicate or a bundle
        overtaken on the link is dropped and counted, never flown: it would step the
        controller back in time)."""
        newest = pending or self._newest
        kept = []
        for b in new:
            if newest is not None and b.estimate.t_boot_us <= newest.estimate.t_boot_us:
                self.out_of_order_bundles += 1
                continue
            kept.append(b)
            newest = b
        return kept

    def _timesync(self) -> None:
        """Ask for the round trip every so often; hand new answers to the guard."""
        if self.guard is None:
            return
        now = self._now()
        if now >= self._next_timesync_s:
            self.client.send_timesync()
            self._next_timesync_s = now + self.guard.config.timesync_period_s
        fresh = [rtt for t, rtt in self.client.round_trips if t > self._round_trips_seen_s]
        if fresh:
            self._round_trips_seen_s = self.client.round_trips[-1][0]
            self.guard.add_round_trips(fresh)

    # -- lockstep repairs ----------------------------------------------------------------------
    def _lockstep_answer(self, bundle: ReceivedBundle) -> bool:
        """Answer one lockstep bundle once (see the module docstring); True at the duration."""
        est = bundle.estimate
        if not est.bundle_complete and est.load_valid:
            # A part was lost (the position, the quaternion): the plant sends it again. (A
            # bundle without a valid load is answered: with the safe hold, see _problem.)
            self.lockstep_repairs.incomplete += 1
            return False
        answered = self._answered
        if answered is not None and est.t_boot_us <= answered[0]:
            if est.t_boot_us == answered[0]:
                self.lockstep_repairs.answered_again += 1
                self._send(answered[1], est.stamp_ms)
            else:
                self.lockstep_repairs.stale += 1
            return False
        done = self._cycle(bundle, fresh=True)
        self._answered = (est.t_boot_us, self._last_sent)
        return done

    # -- one cycle ---------------------------------------------------------------------------
    def _cycle(self, bundle: ReceivedBundle, *, fresh: bool) -> bool:
        """Act on one bundle; True when the mission's duration is reached."""
        cfg = self.config
        est = bundle.estimate
        if self._t0_boot_us is None:
            self._t0_boot_us = est.t_boot_us
            sx, sz = self.mission.start_xz_m
            self._offset_xz_m = (sx - float(est.x[0]), sz - float(est.x[1]))
        t_s = (est.t_boot_us - self._t0_boot_us) / 1e6
        self._newest = bundle
        self.t_s = t_s
        x = shift_to_mission_frame(est.x, self._offset_xz_m)
        disturbance: FloatArray | None = None
        if self.load_estimator is not None:
            x, disturbance = self._planar_estimate(t_s, est, x, fresh)
        problem = self._problem(est, x, bundle, fresh)
        out: ControlOutput | None = None
        if problem:
            cmd = self.hold
            self.record.hold_cycles += 1
        elif not fresh and self._held is not None:
            cmd = self._held  # no new telemetry yet: keep the setpoint stream alive
        elif cfg.paper_timing and self._held is not None and t_s < self._next_solve_t_s:
            cmd = self._held
        else:
            x_ctrl, theta_ctrl = x, est.theta_rad
            if self.compensator is not None:
                rtt = self.guard.round_trip_s if self.guard is not None else None
                x_ctrl, theta_ctrl = self.compensator.compensate(
                    x, est.theta_rad, bundle.received_s, self._now(), rtt
                )
            planar = cast(Controller, self.controller)  # ControlLoop3d has its own _cycle
            out = planar.step(
                t_s,
                x_ctrl,
                self.mission.reference(t_s),
                theta_rad=theta_ctrl,
                disturbance=disturbance,
            )
            cmd = out.command
            self._held = cmd
            self._after_solve(out, t_s, self.compensator)
        self._warn_transition(problem)
        self._last_sent = cmd
        self._send_counting_clamps(cmd, est.stamp_ms)
        sent_s = self._now()
        if self.load_estimator is not None:
            self.load_estimator.flown(
                0.0, cmd.theta_rad, cmd.thrust_n, self._sent_t_s(t_s, bundle, sent_s)
            )
        if self.compensator is not None:
            self.compensator.note_sent(sent_s, cmd)
        if fresh and not problem and self.guard is not None:
            acting = None
            if (c := self.compensator) is not None and c.last_horizon_s > 0.0:
                acting = c.segments(bundle.received_s, c.last_link_s, 3.0 * cfg.period_s)
            self._degraded = self.guard.on_cycle(
                t_s, bundle.received_s, x, est.theta_rad, cmd, cfg.period_s, acting
            )
        latency_s = self.timer.record(bundle.received_s, sent_s, fresh=fresh)
        self._last_cycle_s = sent_s
        if fresh and not problem:
            self._record_sample(t_s, x, cmd)
        if self.diagnostics is not None:
            self.diagnostics.write(t_s, est, x, cmd, out, problem, latency_s, fresh,
                                   **self._estimate_field(fresh))  # fmt: skip
        self._progress(t_s, x, cmd, out)
        return cfg.duration_s is not None and t_s >= cfg.duration_s - 1e-9

    def _sent_t_s(self, t_s: float, bundle: ReceivedBundle, sent_s: float) -> float | None:
        """When a command was sent, on the vehicle's clock (mission time): the cycle's bundle
        time plus the wall time from its receipt to the send; None in lockstep (the plant
        waits for the command: it flies from the bundle on)."""
        if self.config.lockstep:
            return None
        return t_s + max(0.0, sent_s - bundle.received_s)

    def _estimate_field(self, fresh: bool) -> dict[str, Any]:
        """The diagnostics record's `estimate` (only with the estimate source, fresh cycles)."""
        if self.load_estimator is None or not fresh or self.estimate is None:
            return {}
        return {"estimate": self.estimate}

    def _planar_estimate(
        self, t_s: float, est: StateEstimate, x: FloatArray, fresh: bool
    ) -> tuple[FloatArray, FloatArray | None]:
        """(state, disturbance) for a planar controller from the estimator: a fresh bundle
        is fused; a re-used one (real time, no new telemetry) keeps the last answer. Until
        the estimate is valid: the measured position and velocity, the load hanging."""
        assert self.load_estimator is not None
        if not fresh and self._estimated is not None:
            return self._estimated
        p = np.array([x[0], 0.0, x[1]])
        v = np.array([x[2], 0.0, x[3]])
        e = self.load_estimator.update(t_s, est, p, v)
        self.estimate = e
        if e.valid:
            self._estimated = (np.array(e.x, dtype=float), np.array(e.disturbance, dtype=float))
        else:
            self._estimated = (np.array([x[0], x[1], x[2], x[3], 0.0, 0.0]), None)
        return self._estimated

    def _send(self, cmd: AnyCommand, stamp_ms: int) -> bool:
        """Send one setpoint; True if its thrust had to be clamped."""
        if isinstance(cmd, Command3d):
            yaw_ned = yaw_model_to_ned(cmd.yaw_rad)
            return self.client.send_setpoint3(
                cmd.roll_rad, cmd.theta_rad, yaw_ned, cmd.thrust_n, stamp_ms
            )
        return self.client.send_setpoint(cmd.theta_rad, cmd.thrust_n, stamp_ms)

    def _send_counting_clamps(self, cmd: AnyCommand, stamp_ms: int) -> None:
        if self._send(cmd, stamp_ms):
            self.record.thrust_clamped += 1
            if self.record.thrust_clamped == 1:
                self.say(
                    f"warning: thrust {cmd.thrust_n:.1f} N is outside the autopilot's 0..1 "
                    "range and was clamped (counted; see the end of the run)"
                )

    def _problem(self, est: StateEstimate, x: FloatArray, b: ReceivedBundle, fresh: bool) -> str:
        """Why the state cannot be used ("" if it can)."""
        stale = self.config.stale_after_s
        if not fresh and not self.config.lockstep and self._now() - b.received_s > stale:
            return f"no telemetry for {self._now() - b.received_s:.2f} s"
        if self.load_estimator is None and (not est.load_valid or est.load_age_s > stale):
            return "load sensor lost"
        if est.position_age_s > stale or est.attitude_age_s > stale:
            return (
                f"stale state (position {est.position_age_s:.2f} s, attitude "
                f"{est.attitude_age_s:.2f} s old)"
            )
        if not np.all(np.isfinite(x)):
            return "non-finite state"
        return ""

    def _warn_transition(self, problem: str) -> None:
        # Warned once per kind of problem: the ages in the text change every cycle.
        # A link that flickers (usable, stale, usable ...) would say both lines every cycle:
        # each kind of line is said at most every few seconds, with the count of repeats.
        kind = re.sub(r"\d+\.\d+", "#", problem) if problem else ""
        if kind and kind != self._hold_reason:
            self._say_limited(
                f"warning: {problem} at t={self.t_s:.2f} s: safe hold (level, hover thrust)"
            )
        elif not kind and self._hold_reason:
            self._say_limited(f"telemetry usable again at t={self.t_s:.2f} s: resuming control")
        self._hold_reason = kind

    def _after_solve(
        self, out: ControlOutput | ControlOutput3d, t_s: float, compensator: Any
    ) -> None:
        """A solve's bookkeeping, planar and 3-D: counted, its time told to the delay
        compensation (if on), the next paper-timing solve scheduled."""
        self._count_solve(out)
        if compensator is not None:
            compensator.note_solve(out.diagnostics.solve_time_s)
        cfg = self.config
        if cfg.paper_timing:
            # Every round(period * rate) cycles, as the in-process simulator does (17 at
            # 50 Hz), with half a cycle of tolerance for real-time stamps.
            self._next_solve_t_s = t_s + (cfg.resolve_every - 0.5) / cfg.rate_hz

    def _count_solve(self, out: ControlOutput | ControlOutput3d) -> None:
        d = out.diagnostics
        self.record.solve_times.append(d.solve_time_s)
        if d.status is not SolveStatus.OK:
            self.record.failures += 1
            if self.record.failures <= 3:
                self.say(
                    f"warning: solver {d.status.value} at t={self.t_s:.2f} s, fallback "
                    f"{d.fallback.value}: {d.message}"
                )

    def _record_sample(self, t_s: float, x: FloatArray, cmd: Command) -> None:
        x_ref_m = self.mission.reference_xz_m(t_s)[0]
        self.record.add(t_s, x, cmd.theta_rad, cmd.thrust_n, x_ref_m)

    def _progress(self, t_s: float, x: FloatArray, cmd: Command, out: ControlOutput | None) -> None:
        if t_s - self._last_progress_t_s < self.config.progress_every_s - 1e-9:
            return
        self._last_progress_t_s = t_s
        solve = f"{out.diagnostics.solve_time_s * 1e3:.2f} ms" if out is not None else "held"
        self.say(
            f"t={t_s:6.2f} s  x={x[0]:+.3f} m  z={x[1]:+.3f} m  phi={math.degrees(x[4]):+7.2f} deg"
            f"  theta_cmd={math.degrees(cmd.theta_rad):+6.2f} deg  T={cmd.thrust_n:5.1f} N"
            f"  solve {solve}"
        )


def describe_record(record: FlightRecord) -> dict[str, Any]:
    return {
        "samples": record.samples,
        "hold_cycles": record.hold_cycles,
        "thrust_clamped": record.thrust_clamped,
        "solver_calls": record.solve_times.count,
        "solver_failures": record.failures,
    }
