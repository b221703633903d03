"""The load from an estimator (`--load-source estimate`): no load message, no payload position.

Each fresh telemetry bundle becomes an `offboard.estimation.Measurement`: the attitude
(roll, model pitch, model yaw), local position and velocity (model frame, already shifted
into the mission's frame by the loop) and the vehicle's acceleration, from

1. the accelerometer's specific force (HIGHRES_IMU, else SCALED_IMU: `StateEstimate.
   specific_force_frd_m_s2`) turned into the model frame with the measured attitude, gravity
   removed (`frames.specific_force_frd_to_accel`), when it is at most `IMU_STALE_S` older
   than the bundle; an IMU that goes quiet for a while leaves the filter on position and
   velocity alone for those samples;
2. or, for a vehicle that streams no IMU at all (none within `IMU_WAIT_S` of the first
   bundle), the velocity differentiated between bundles: the filter is then rebuilt with an
   accelerometer sigma of sqrt(2) sigma_v / dt (the difference of two velocity fixes), so it
   trusts that acceleration as little as it deserves.

The estimator (`PlanarEkf` for the planar controllers, `SpatialEkf` for the 3-D ones) gets
the command flown since the previous bundle: the last one that took effect before the bundle
was measured. The real-time loop says when it sent each command on the vehicle's clock
(`flown(..., sent_t_s)`: the cycle's bundle time plus the wall time from its receipt to the
send), and a command takes effect `APPLY_DELAY_S` later (the link, the autopilot's loop).
Normally that is the command sent after the previous bundle; but a cycle that overran (a
32 ms solve at the takeover, at 50 Hz) sends its command after the next bundle has been
measured, and that bundle was flown with the command before. Told the late one, the filter read the
difference as a force: on ArduCopter's flavour the NMPC's first command after the takeover
(20 N, after the excitation's 47 N) was taken as flown 30 ms early, the filter put 4.9 N of
"wind" where the swing's pull was and lost the swing (6.8 deg RMS of error, the swing not
damped). Without times (the in-process loops, lockstep: the plant waits for the command)
the last command is taken, as before.

**A payload's position, fused.** Where the payload reports its own position (ArduPilot's
payload as its own system, `payload.PayloadLoadSource`, given as `payload`), each *new*
payload sample (about 10 Hz) that the payload source judges usable (on a taut line, at most
`payload.MAX_HORIZON_S` old) becomes the measurement's `load_q`: the cable direction carried
to the bundle's time, fused by the filter as a swing-angle measurement. One fusion per
sample, not per bundle: the 50 Hz carries of one sample are not independent measurements.
Without new samples (none yet, the payload silent, a slack line) the bundle is fused without
it, so the estimate never depends on the payload; the stats count what was fused. What it returns is
what the controller flies on: the state (planar `S`, 3-D `P3` of swing angles) and the
disturbance (the wind and the hover thrust's shortfall, each shrunk by its significance:
`offboard.estimation.disturbance_gate`; model frame; `heading_disturbance`
turns a 3-D one into the controller's heading frame). Until the estimate is valid the
controller gets the measured position and velocity with the load hanging, as the in-process
loops do (`tools/closed_loop.py`).

Pure: no sockets or clocks (the update's duration is measured with `time.perf_counter`, for
the summary only).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.codec import StateEstimate
from slung_load_model import FloatArray, Params
from slung_load_model.frames import rotate_about_z, specific_force_frd_to_accel
from slung_load_model.layout3d import ND3

from ..estimation import (
    CommandInput,
    EkfTuning,
    Estimate,
    Estimator,
    Measurement,
    PlanarEkf,
    SpatialEkf,
    spatial_tuning,
)
from .payload import PayloadLoadSource

IMU_STALE_S = 0.1  # an accelerometer reading older than this (against the bundle) is not used
IMU_WAIT_S = 0.5  # no IMU this long after the first bundle: differentiate the velocity
COMMANDS_KEPT = 8  # sent commands remembered to find the one a bundle was flown with
APPLY_DELAY_S = 0.005  # a command takes effect about this long after it is sent


@dataclass(frozen=True)
class EstimateStats:
    """What the estimate source did in a run (the summary's `vehicle.estimate`)."""

    estimator: str
    acceleration_from: str  # "HIGHRES_IMU", "SCALED_IMU", "differentiated velocity", "none"
    updates: int
    invalid_updates: int
    samples_without_accel: int
    update_median_ms: float | None
    update_p99_ms: float | None
    hover_thrust_n: float | None  # the last valid estimate's
    force_n: tuple[float, ...] | None
    restarts_or_messages: int
    payload: str = "none"  # "system N fused", "none" (no payload given)
    payload_fused: int = 0  # payload samples fused as a cable direction
    payload_unused: int = 0  # new payload samples not fused (slack line, too old, no direction)
    slack_phases: int = 0  # the filter saw the line slack this often (`estimation.slack`)
    late_commands: int = 0  # bundles measured before the last command sent took effect

    def describe(self) -> str:
        median = "n/a" if self.update_median_ms is None else f"{self.update_median_ms:.3f} ms"
        p99 = "n/a" if self.update_p99_ms is None else f"{self.update_p99_ms:.3f} ms"
        hover = "n/a" if self.hover_thrust_n is None else f"{self.hover_thrust_n:.2f} N"
        force = "n/a" if self.force_n is None else ", ".join(f"{f:+.2f}" for f in self.force_n)
        payload = (
            f"; payload {self.payload}: {self.payload_fused} samples fused, "
            f"{self.payload_unused} not usable"
            if self.payload != "none"
            else "; no payload fused"
        )
        return (
            f"estimate load source: {self.estimator}, acceleration from "
            f"{self.acceleration_from}; {self.updates} updates ({self.invalid_updates} not "
            f"valid, {self.samples_without_accel} without an acceleration), update median "
            f"{median}, p99 {p99}; last hover thrust {hover}, force [{force}] N; line slack "
            f"{self.slack_phases} times; {self.late_commands} bundles flown with the command "
            f"before the last{payload}"
        )

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def measurement_from_telemetry(
    est: StateEstimate,
    p_m: FloatArray,
    v_m_s: FloatArray,
    accel_m_s2: FloatArray | None,
    load_q: FloatArray | None = None,
) -> Measurement:
    """A `Measurement` from a bundle: its attitude, the given (mission-frame) position and
    velocity (3 each, model frame), acceleration and, where a payload gave one, the cable
    direction (model frame)."""
    return Measurement(
        roll_rad=est.roll_rad,
        theta_rad=est.theta_rad,
        yaw_rad=est.yaw_rad,
        p_m=np.asarray(p_m, dtype=float),
        v_m_s=np.asarray(v_m_s, dtype=float),
        accel_m_s2=accel_m_s2,
        load_q=load_q,
    )


def imu_accel_m_s2(est: StateEstimate, gravity_m_s2: float) -> FloatArray | None:
    """The vehicle's acceleration (model frame, gravity removed) from the bundle's
    accelerometer reading, or None (none yet, too old, not finite)."""
    f = est.specific_force_frd_m_s2
    if f is None or not est.imu_age_s <= IMU_STALE_S:
        return None
    a = specific_force_frd_to_accel(f, est.roll_rad, est.theta_rad, est.yaw_rad, gravity_m_s2)
    return np.array(a) if all(map(math.isfinite, a)) else None  # floats: cheaper than numpy's


def heading_disturbance(d_model: FloatArray, yaw_rad: float) -> FloatArray:
    """A `D3` disturbance in the model frame as the heading frame sees it (both forces turned
    by -yaw about z)."""
    d = np.asarray(d_model, dtype=float).reshape(ND3)
    return np.concatenate(
        [rotate_about_z(d[0:3].tolist(), -yaw_rad), rotate_about_z(d[3:6].tolist(), -yaw_rad)]
    )


class EstimateLoadSource:
    """The estimator behind `--load-source estimate` (see the module docstring).

    `update(t_s, est, p_m, v_m_s)` for each fresh bundle; `flown(cmd)` after each setpoint
    sent (the command the next update is told was flown); `stats()` at the end."""

    def __init__(
        self,
        params: Params,
        *,
        three_d: bool,
        tuning: EkfTuning | None = None,
        estimator: Estimator | None = None,
        say: Callable[[str], None] = print,
        payload: PayloadLoadSource | None = None,
    ) -> None:
        """`estimator`: one already built (e.g. reused across flights; reset here), else a
        `PlanarEkf` (`three_d`: `SpatialEkf`) on `params` with `tuning` (default: the filter's
        own, `EkfTuning()` or `spatial_tuning()`). `payload`: a
        payload source whose new samples are fused (see the module docstring)."""
        self.params = params
        self.payload = payload
        self._payload_t_s: float | None = None  # the newest payload sample already used
        self._payload_fused = 0
        self._payload_unused = 0
        self.three_d = three_d
        self.tuning = tuning or (spatial_tuning() if three_d else EkfTuning())
        self.say = say
        if estimator is not None:
            estimator.reset()
        self.estimator: Estimator = self._build(self.tuning) if estimator is None else estimator
        self._flown: CommandInput | None = None
        self._sent: deque[tuple[float | None, CommandInput]] = deque(maxlen=COMMANDS_KEPT)
        self._late = 0
        self._first_t_s: float | None = None
        self._last_v: tuple[float, FloatArray] | None = None
        self._accel_from = "none"
        self._differentiating = False
        self._update_s: list[float] = []
        self._invalid = 0
        self._without_accel = 0
        self._messages = 0
        self._last_valid: Estimate | None = None
        self.last: Estimate | None = None

    def _build(self, tuning: EkfTuning) -> Estimator:
        cls = SpatialEkf if self.three_d else PlanarEkf
        return cls(self.params, tuning)

    def flown(
        self, roll_rad: float, theta_rad: float, thrust_n: float, sent_t_s: float | None = None
    ) -> None:
        """The setpoint just sent, at `sent_t_s` on the clock of `update`'s `t_s` (None: not
        known, taken as flown from the previous bundle on)."""
        self._flown = CommandInput(roll_rad, theta_rad, thrust_n)
        self._sent.append((sent_t_s, self._flown))

    def command_flown_before(self, t_s: float) -> CommandInput | None:
        """The last command in effect before the bundle measured at `t_s` (see the module
        docstring); the oldest kept if every one came later."""
        if not self._sent:
            return self._flown
        for sent_t_s, cmd in reversed(self._sent):
            if sent_t_s is None or sent_t_s + APPLY_DELAY_S <= t_s:
                return cmd
        return self._sent[0][1]

    def update(
        self, t_s: float, est: StateEstimate, p_m: FloatArray, v_m_s: FloatArray
    ) -> Estimate:
        """Fuse one fresh bundle (`p_m`, `v_m_s`: its position and velocity in the mission's
        model frame, 3 each)."""
        if self._first_t_s is None:
            self._first_t_s = t_s
        v = np.asarray(v_m_s, dtype=float)
        accel = imu_accel_m_s2(est, self.params.physics.gravity_m_s2)
        if accel is not None:
            self._accel_from = est.imu_source or "IMU"
        elif (
            est.specific_force_frd_m_s2 is None
            and not self._differentiating
            and t_s - self._first_t_s >= IMU_WAIT_S
        ):
            self._start_differentiating(t_s)
        if self._differentiating and accel is None:
            accel = self._differentiated(t_s, v)
        self._last_v = (t_s, v)
        if accel is None:
            self._without_accel += 1
        meas = measurement_from_telemetry(est, p_m, v, accel, self._payload_direction(est))
        t0 = time.perf_counter()
        flown = self.command_flown_before(t_s)
        if flown is not self._flown:
            self._late += 1
        e = self.estimator.update(t_s, meas, flown)
        self._update_s.append(time.perf_counter() - t0)
        if e.valid:
            self._last_valid = e
        else:
            self._invalid += 1
        if e.message:
            self._messages += 1
        self.last = e
        return e

    def _payload_direction(self, est: StateEstimate) -> FloatArray | None:
        """The cable direction from a payload sample not used before, carried to the
        bundle's time, if the payload source judges it usable (else None)."""
        payload = self.payload
        if payload is None or payload.newest is None:
            return None
        sample_t = payload.newest[0].t_s
        if self._payload_t_s is not None and sample_t <= self._payload_t_s:
            return None
        self._payload_t_s = sample_t
        cable = payload.cable_at(est.t_boot_s)
        if cable is None or not cable.valid or cable.slack:
            self._payload_unused += 1
            return None
        self._payload_fused += 1
        return np.asarray(cable.q, dtype=float)

    def _start_differentiating(self, t_s: float) -> None:
        """No IMU: rebuild the filter trusting the velocity's difference as it deserves."""
        period = max(1e-3, t_s - self._last_v[0]) if self._last_v is not None else 0.02
        sigma = math.sqrt(2.0) * self.tuning.velocity_sigma_m_s / period
        self.tuning = dataclasses.replace(self.tuning, accel_sigma_m_s2=sigma)
        self.estimator = self._build(self.tuning)
        self._differentiating = True
        self._accel_from = "differentiated velocity"
        self.say(
            f"estimate: no HIGHRES_IMU or SCALED_IMU within {IMU_WAIT_S:g} s: the acceleration "
            f"is the velocity differentiated (sigma {sigma:.2f} m/s^2); the filter restarts"
        )

    def _differentiated(self, t_s: float, v: FloatArray) -> FloatArray | None:
        if self._last_v is None:
            return None
        t_prev, v_prev = self._last_v
        dt = t_s - t_prev
        if not 0.0 < dt <= IMU_WAIT_S:
            return None
        return (v - v_prev) / dt

    def stats(self) -> EstimateStats:
        times = np.array(self._update_s) * 1e3
        last = self._last_valid
        return EstimateStats(
            estimator=self.estimator.name,
            acceleration_from=self._accel_from,
            updates=len(self._update_s),
            invalid_updates=self._invalid,
            samples_without_accel=self._without_accel,
            update_median_ms=float(np.median(times)) if times.size else None,
            update_p99_ms=float(np.percentile(times, 99)) if times.size else None,
            hover_thrust_n=None if last is None else float(last.hover_thrust_n),
            force_n=None if last is None else tuple(float(f) for f in last.force_n),
            restarts_or_messages=self._messages,
            payload="none" if self.payload is None else f"system {self.payload.payload_system}",
            payload_fused=self._payload_fused,
            payload_unused=self._payload_unused,
            slack_phases=int(getattr(getattr(self.estimator, "line", None), "slack_phases", 0)),
            late_commands=self._late,
        )
