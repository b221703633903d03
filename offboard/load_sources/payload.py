"""The load angle from a payload that reports its own position (a second MAVLink system).

ArduCopter SITL's slung payload (and a real payload with its own GPS and autopilot) sends
GLOBAL_POSITION_INT at about 10 Hz as its own system. The vehicle sends its own, requested
at the loop rate. This source turns the two into the cable direction q (unit vector from the
vehicle to the load, model frame x North, y West, z up) and its rate: the 3-D controllers
fly on them (`StateEstimate.x3`, the cable part of `layout3d.S3`), the planar ones on their
projection into the x-z plane (phi, omega):

1. **Time alignment.** Each payload sample is put on the vehicle's clock. A payload simulated
   inside the autopilot stamps with the same boot clock (detected: its stamps stay within
   `SHARED_CLOCK_WINDOW_S` of the vehicle's clock at receipt); a payload with its own
   autopilot has its own boot clock, mapped by the smallest offset seen (the least delayed
   sample), as NTP does with one-way stamps. The vehicle's position is interpolated at the
   payload sample's time (extrapolated with its velocity just past the newest sample), so
   the relative position and velocity are of one instant.
2. **Predictor.** The newest payload sample is 0-150 ms older than the bundle the controller
   acts on (10 Hz samples, link delay). Its cable direction and rate are carried forward to
   the bundle's time by the taut-line pendulum with a moving pivot,
   q'' = [(-g e_z - a) - ((-g e_z - a) . q) q] / l - |q'|^2 q, with the pivot acceleration a
   from the vehicle's velocity track, RK4 in steps of at most `PREDICT_STEP_S`. A sample
   older than `MAX_HORIZON_S` is not used (the load counts as lost: the loop holds).
3. **Slack line.** ArduPilot's line is a spring that pulls only over the last 10 cm of its
   length: a payload closer than cable length - `SLACK_MARGIN_M` hangs on a slack line (or
   rests on the ground) and the pendulum model does not hold. A brief slack (the elastic
   line bouncing at the end of a hard pull, up to `SLACK_TOLERATED_S`) keeps the measured
   direction and rate, carried forward linearly instead of by the pendulum; a longer one (the
   payload on the ground, a line gone slack for good) and the load counts as lost.

Pure: records in, estimates out; the caller (the offboard process) feeds it what the vehicle
client receives.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavlink_bridge.codec import GlobalPosition, StateEstimate
from slung_load_model import FloatArray
from slung_load_model.frames import ned_to_model3
from slung_load_model.layout3d import S3

from .geodesy import GeoOrigin

SHARED_CLOCK_WINDOW_S = (-0.05, 0.5)  # payload stamp this close behind the vehicle's: one clock
MAX_HORIZON_S = 0.4  # a payload sample older than this (after prediction) is not used
PREDICT_STEP_S = 0.01
SLACK_MARGIN_M = 0.10  # ArduPilot's tension ramps from 0 to full over the last 10 cm
SLACK_TOLERATED_S = 0.5  # a slack line for longer than this: the load counts as lost
TRACK_LENGTH = 200  # vehicle samples kept (4 s at 50 Hz)
OFFSET_WINDOW = 50  # payload samples over which the smallest clock offset is taken
ACCEL_BASELINE_S = 0.1  # the pivot acceleration: velocity difference over this long
BUNDLE_STAMP_TOLERANCE_S = 1e-3 + 1e-9
NO_DIRECTION_M = 0.01  # a payload closer than this to the vehicle gives no cable direction


@dataclass(frozen=True)
class CableEstimate:
    """The cable at one vehicle time (model frame NWU)."""

    t_s: float  # vehicle boot clock
    q: FloatArray  # unit vector from the vehicle to the load
    q_dot_1_s: FloatArray
    distance_m: float  # measured at the sample (not predicted)
    slack: bool
    slack_for_s: float  # how long the line has been slack at the sample (0: taut)
    horizon_s: float  # how far the prediction carried the newest sample
    valid: bool  # usable by a controller: a recent sample on a taut line

    @property
    def phi_rad(self) -> float:
        """The planar swing angle in the x-z plane (0 hanging, + toward North)."""
        return math.atan2(float(self.q[0]), float(-self.q[2]))

    @property
    def omega_rad_s(self) -> float:
        qx, qz = float(self.q[0]), float(self.q[2])
        qdx, qdz = float(self.q_dot_1_s[0]), float(self.q_dot_1_s[2])
        return (qx * qdz - qz * qdx) / max(qx * qx + qz * qz, 1e-12)

    @property
    def swing_deg(self) -> float:
        return math.degrees(math.acos(max(-1.0, min(1.0, -float(self.q[2])))))


@dataclass(frozen=True)
class PayloadStats:
    """What the source saw in a run (for the summary and the log)."""

    payload_samples: int
    vehicle_samples: int
    slack_samples: int
    slack_episodes: int
    unusable_samples: int  # not aligned (no vehicle track around the sample's time)
    clock: str  # "shared", "mapped (offset X s)" or "unknown"
    line_length_mean_m: float | None
    horizon_max_s: float
    fills: int
    fills_invalid: int

    def describe(self) -> str:
        length = "n/a" if self.line_length_mean_m is None else f"{self.line_length_mean_m:.3f} m"
        return (
            f"payload load source: {self.payload_samples} payload samples, "
            f"{self.vehicle_samples} vehicle samples, clock {self.clock}, measured line "
            f"{length}, {self.slack_samples} slack samples in {self.slack_episodes} episodes, "
            f"{self.unusable_samples} not "
            f"aligned, prediction horizon max {self.horizon_max_s * 1e3:.0f} ms, "
            f"{self.fills_invalid} of {self.fills} bundles without a usable load"
        )


@dataclass(frozen=True)
class _Sample:
    t_s: float  # vehicle clock
    p_ned_m: FloatArray
    v_ned_m_s: FloatArray


def _vec(values: tuple[float, float, float]) -> FloatArray:
    return np.array(values, dtype=float)


class ClockAlignment:
    """Maps a payload's boot clock onto the vehicle's (see module docstring, step 1)."""

    def __init__(self) -> None:
        self._offsets: deque[float] = deque(maxlen=OFFSET_WINDOW)

    def add(self, payload_t_s: float, vehicle_clock_at_receipt_s: float) -> None:
        self._offsets.append(vehicle_clock_at_receipt_s - payload_t_s)

    @property
    def offset_s(self) -> float | None:
        """Vehicle time minus payload time (0 for a shared clock); None before a sample."""
        if not self._offsets:
            return None
        least = min(self._offsets)
        lo, hi = SHARED_CLOCK_WINDOW_S
        return 0.0 if lo <= least <= hi else least

    def describe(self) -> str:
        offset = self.offset_s
        if offset is None:
            return "unknown"
        return "shared" if offset == 0.0 else f"mapped (offset {offset:+.3f} s)"


class VehicleTrack:
    """The vehicle's recent positions and velocities (NED, vehicle clock)."""

    def __init__(self) -> None:
        self.samples: deque[_Sample] = deque(maxlen=TRACK_LENGTH)

    def add(self, sample: _Sample) -> None:
        if self.samples and sample.t_s <= self.samples[-1].t_s:
            return  # a duplicate or an overtaken message
        self.samples.append(sample)

    def at(self, t_s: float) -> tuple[FloatArray, FloatArray] | None:
        """(position, velocity) interpolated at `t_s`; extrapolated with the velocity up to
        MAX_HORIZON_S past the newest sample; None outside the track."""
        s = self.samples
        if not s or t_s < s[0].t_s:
            return None
        newest = s[-1]
        if t_s >= newest.t_s:
            dt = t_s - newest.t_s
            if dt > MAX_HORIZON_S:
                return None
            return newest.p_ned_m + newest.v_ned_m_s * dt, newest.v_ned_m_s
        times = [x.t_s for x in s]
        i = int(np.searchsorted(times, t_s, side="right"))
        a, b = s[i - 1], s[i]
        w = (t_s - a.t_s) / (b.t_s - a.t_s)
        return (1 - w) * a.p_ned_m + w * b.p_ned_m, (1 - w) * a.v_ned_m_s + w * b.v_ned_m_s

    def acceleration_ned(self) -> FloatArray:
        """The newest acceleration: the velocity difference over about ACCEL_BASELINE_S."""
        s = self.samples
        if len(s) < 2:
            return np.zeros(3)
        newest = s[-1]
        for older in reversed(s):
            if newest.t_s - older.t_s >= ACCEL_BASELINE_S:
                return (newest.v_ned_m_s - older.v_ned_m_s) / (newest.t_s - older.t_s)
        older = s[0]
        return (newest.v_ned_m_s - older.v_ned_m_s) / (newest.t_s - older.t_s)


def pendulum_rates(
    q: FloatArray, q_dot: FloatArray, a_pivot: FloatArray, gravity_m_s2: float, cable_m: float
) -> FloatArray:
    """q'' of a taut line of length `cable_m` whose pivot accelerates by `a_pivot` (model
    frame, z up)."""
    f = np.array([0.0, 0.0, -gravity_m_s2]) - a_pivot
    return (f - float(f @ q) * q) / cable_m - float(q_dot @ q_dot) * q


def predict_cable(
    q: FloatArray,
    q_dot: FloatArray,
    a_pivot: FloatArray,
    dt_s: float,
    *,
    gravity_m_s2: float,
    cable_m: float,
) -> tuple[FloatArray, FloatArray]:
    """Carry (q, q') forward by `dt_s` (RK4 steps of at most PREDICT_STEP_S), kept unit and
    tangent."""
    if dt_s <= 0.0:
        return q, q_dot
    n = max(1, math.ceil(dt_s / PREDICT_STEP_S))
    h = dt_s / n
    # Plain floats: for six numbers numpy's per-call overhead is most of the cost (this runs
    # for every bundle, between the receipt and the controller).
    fx, fy, fz = -float(a_pivot[0]), -float(a_pivot[1]), -gravity_m_s2 - float(a_pivot[2])
    inv_l = 1.0 / cable_m

    def f(y: list[float]) -> list[float]:
        qx, qy, qz, dx, dy, dz = y
        fq = fx * qx + fy * qy + fz * qz
        dd = dx * dx + dy * dy + dz * dz
        return [dx, dy, dz,
                (fx - fq * qx) * inv_l - dd * qx,
                (fy - fq * qy) * inv_l - dd * qy,
                (fz - fq * qz) * inv_l - dd * qz]  # fmt: skip

    y = [float(v) for v in q] + [float(v) for v in q_dot]
    for _ in range(n):
        k1 = f(y)
        k2 = f([a + 0.5 * h * b for a, b in zip(y, k1, strict=True)])
        k3 = f([a + 0.5 * h * b for a, b in zip(y, k2, strict=True)])
        k4 = f([a + h * b for a, b in zip(y, k3, strict=True)])
        y = [
            a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
        ]
    q_new = np.array(y[:3]) / math.sqrt(y[0] ** 2 + y[1] ** 2 + y[2] ** 2)
    qd = np.array(y[3:])
    qd = qd - float(qd @ q_new) * q_new
    return q_new, qd


class PayloadLoadSource:
    """See module docstring. Feed `on_position` every GLOBAL_POSITION_INT received (vehicle
    and payload); `fill(estimate)` puts the predicted load into a vehicle bundle."""

    name = "payload"

    def __init__(
        self,
        payload_system: int,
        *,
        cable_length_m: float,
        gravity_m_s2: float,
        vehicle_system: int = 1,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.payload_system = payload_system
        self.vehicle_system = vehicle_system
        self.cable_length_m = cable_length_m
        self.gravity_m_s2 = gravity_m_s2
        self.say = say
        self.origin: GeoOrigin | None = None
        self.track = VehicleTrack()
        self.clock = ClockAlignment()
        self._vehicle_receipt: tuple[float, float] | None = None  # (vehicle t, wall t)
        # (payload sample, distance, seconds slack at it or -1 when taut)
        self.newest: tuple[_Sample, float, float] | None = None
        self._payload_samples = 0
        self._vehicle_samples = 0
        self._slack_samples = 0
        self._unusable = 0
        self._lengths: list[float] = []
        self._horizon_max_s = 0.0
        self._fills = 0
        self._fills_invalid = 0
        self._slack_said: bool | None = None
        self._slack_since_s: float | None = None  # vehicle time the line went slack
        self._slack_episodes = 0
        self.latest: CableEstimate | None = None

    # -- input -------------------------------------------------------------------------------
    def on_position(self, rec: GlobalPosition, received_s: float) -> None:
        """A GLOBAL_POSITION_INT of the vehicle or of the payload (others are ignored)."""
        if not (math.isfinite(rec.latitude_deg) and math.isfinite(rec.longitude_deg)):
            return
        if rec.system_id == self.vehicle_system:
            self._on_vehicle(rec, received_s)
        elif rec.system_id == self.payload_system:
            self._on_payload(rec, received_s)

    def _ned(self, rec: GlobalPosition) -> FloatArray:
        assert self.origin is not None
        return _vec(self.origin.to_ned_m(rec.latitude_deg, rec.longitude_deg, rec.altitude_amsl_m))

    def _on_vehicle(self, rec: GlobalPosition, received_s: float) -> None:
        if self.origin is None:
            self.origin = GeoOrigin(rec.latitude_deg, rec.longitude_deg, rec.altitude_amsl_m)
        self._vehicle_samples += 1
        self.track.add(_Sample(rec.t_boot_s, self._ned(rec), _vec(rec.v_ned_m_s)))
        if self._vehicle_receipt is None or rec.t_boot_s >= self._vehicle_receipt[0]:
            self._vehicle_receipt = (rec.t_boot_s, received_s)

    def _on_payload(self, rec: GlobalPosition, received_s: float) -> None:
        self._payload_samples += 1
        if self.origin is None or self._vehicle_receipt is None:
            self._unusable += 1
            return
        vehicle_t, vehicle_wall = self._vehicle_receipt
        self.clock.add(rec.t_boot_s, vehicle_t + (received_s - vehicle_wall))
        offset = self.clock.offset_s or 0.0
        sample = _Sample(rec.t_boot_s + offset, self._ned(rec), _vec(rec.v_ned_m_s))
        vehicle = self.track.at(sample.t_s)
        if vehicle is None:
            self._unusable += 1
            return
        distance = float(np.linalg.norm(sample.p_ned_m - vehicle[0]))
        slack = distance < self.cable_length_m - SLACK_MARGIN_M
        if slack:
            self._slack_samples += 1
            if self._slack_since_s is None:
                self._slack_since_s = sample.t_s
                self._slack_episodes += 1
        else:
            self._lengths.append(distance)
            self._slack_since_s = None
        if self.newest is None or sample.t_s > self.newest[0].t_s:
            slack_for = 0.0 if self._slack_since_s is None else sample.t_s - self._slack_since_s
            self.newest = (sample, distance, slack_for if slack else -1.0)
        self._announce_slack(slack, sample.t_s, distance)

    def _announce_slack(self, slack: bool, t_s: float, distance_m: float) -> None:
        if self.say is not None and slack != self._slack_said:
            if slack:
                self.say(
                    f"payload: slack line at t_boot={t_s:.2f} s (payload {distance_m:.2f} m from "
                    f"the vehicle, cable {self.cable_length_m:g} m)"
                )
            elif self._slack_said is not None:
                self.say(f"payload: line taut again at t_boot={t_s:.2f} s ({distance_m:.2f} m)")
        self._slack_said = slack

    # -- output ------------------------------------------------------------------------------
    def cable_at(self, t_s: float) -> CableEstimate | None:
        """The cable at vehicle time `t_s` from the newest payload sample (None before one)."""
        if self.newest is None:
            return None
        sample, distance, slack_for = self.newest
        slack = slack_for >= 0.0
        vehicle = self.track.at(sample.t_s)
        if vehicle is None:
            return None
        p_rel = ned_to_model3(*(sample.p_ned_m - vehicle[0]))
        v_rel = ned_to_model3(*(sample.v_ned_m_s - vehicle[1]))
        r = np.array(p_rel)
        if float(np.linalg.norm(r)) < NO_DIRECTION_M:  # the payload at the vehicle (not yet
            return None  # placed on its line): no direction at all
        q = r / float(np.linalg.norm(r))
        q_dot = (np.array(v_rel) - float(np.array(v_rel) @ q) * q) / max(distance, 1e-9)
        horizon = t_s - sample.t_s
        a_pivot = np.array(ned_to_model3(*self.track.acceleration_ned()))
        if 0.0 < horizon <= MAX_HORIZON_S:
            if slack:  # no pendulum on a slack line: the direction carried on linearly
                q = q + q_dot * horizon
                q = q / float(np.linalg.norm(q))
                q_dot = q_dot - float(q_dot @ q) * q
            else:
                q, q_dot = predict_cable(
                    q,
                    q_dot,
                    a_pivot,
                    horizon,
                    gravity_m_s2=self.gravity_m_s2,
                    cable_m=self.cable_length_m,
                )
        slack_for_s = max(slack_for, 0.0)
        valid = -MAX_HORIZON_S <= horizon <= MAX_HORIZON_S and slack_for_s <= SLACK_TOLERATED_S
        return CableEstimate(t_s, q, q_dot, distance, slack, slack_for_s, horizon, valid)

    def fill(self, est: StateEstimate) -> StateEstimate:
        """The bundle with the predicted load at its time (load lost when there is none)."""
        self._fills += 1
        cable = self.cable_at(est.t_boot_s)
        self.latest = cable
        x = np.array(est.x, dtype=float)
        complete = (
            est.attitude_age_s < BUNDLE_STAMP_TOLERANCE_S
            and est.position_age_s < BUNDLE_STAMP_TOLERANCE_S
        )
        if cable is None or not cable.valid:
            self._fills_invalid += 1
            x[4:6] = math.nan
            x3_lost = np.array(est.x3, dtype=float)
            x3_lost[S3.QX :] = math.nan
            return dataclasses.replace(
                est,
                x=x,
                x3=x3_lost,
                load3_from_vehicle=False,
                load_valid=False,
                load_age_s=math.inf,
                cable_tension_n=math.nan,
                bundle_complete=complete,
            )
        self._horizon_max_s = max(self._horizon_max_s, cable.horizon_s)
        x[4], x[5] = cable.phi_rad, cable.omega_rad_s
        x3 = np.array(est.x3, dtype=float)
        x3[S3.QX : S3.QZ + 1] = cable.q
        x3[S3.QDX : S3.QDZ + 1] = cable.q_dot_1_s
        return dataclasses.replace(
            est,
            x=x,
            x3=x3,
            load3_from_vehicle=False,
            load_valid=True,
            load_age_s=max(0.0, cable.horizon_s),
            cable_tension_n=math.nan,
            bundle_complete=complete,
        )

    def stats(self) -> PayloadStats:
        return PayloadStats(
            payload_samples=self._payload_samples,
            vehicle_samples=self._vehicle_samples,
            slack_samples=self._slack_samples,
            slack_episodes=self._slack_episodes,
            unusable_samples=self._unusable,
            clock=self.clock.describe(),
            line_length_mean_m=float(np.mean(self._lengths)) if self._lengths else None,
            horizon_max_s=self._horizon_max_s,
            fills=self._fills,
            fills_invalid=self._fills_invalid,
        )
