"""What the vehicle's sensors report: the plant's truth with realistic noise and bias (pure,
seeded; docs/estimation.md "Sensor noise" gives every figure's source).

A `SensorModel` turns one truth sample into a `SensorReading` as an autopilot would publish
it: local position and velocity (its navigation filter's output, GNSS-aided), attitude
(roll, model pitch theta, yaw), the accelerometer's specific force in body FRD
(HIGHRES_IMU xacc/yacc/zacc), and the load's cable direction only when the vehicle carries a
load sensor (`load_sensor`; `--no-load-sensor` withholds it).

Noise levels (`NOISE_LEVELS`): "none" (the truth, exactly), "realistic" (RTK-aided
position, a calibrated MEMS IMU in a vibrating airframe), "high" (plain GNSS, a poorly
isolated IMU). Each channel has white noise per sample, a constant bias drawn once per
flight (turn-on bias) and, for position and accelerometer, a bias random walk; everything is
drawn from one seeded generator, so a (level, seed) pair gives the same flight every time.

The accelerometer follows the plant's contact (`plant_sim.contact`): on a taut line the exact
model's acceleration (the cable pulls the vehicle), with the line slack the vehicle's alone
(thrust, gravity and the external force; the resting load pulls nothing), landed none. (It
read the taut model in every contact state before: a load resting on the ground still pulled
the accelerometer, which no real IMU shows.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from slung_load_model import FloatArray, Model, ModelKind, Params, build_model
from slung_load_model.dynamics3d import Model3d, build_model3d
from slung_load_model.frames import attitude3_to_quaternion, frd_to_model3, model3_to_frd
from slung_load_model.params import Physics

from .contact import Contact
from .physics import Truth
from .physics3d import Truth3d
from .plant3d import Truth3dView


@dataclass(frozen=True)
class SensorNoise:
    """One-sigma figures of one noise level (white: per sample at the telemetry rate)."""

    position_m: float = 0.0  # white
    position_walk_m: float = 0.0  # random walk per sqrt(s) (GNSS drift)
    velocity_m_s: float = 0.0
    attitude_rad: float = 0.0  # white, each axis
    attitude_bias_rad: float = 0.0  # turn-on bias, each axis (the AHRS's tilt error)
    accel_m_s2: float = 0.0  # white, each axis (vibration after the autopilot's low-pass)
    accel_bias_m_s2: float = 0.0  # turn-on bias, each axis (after calibration)
    accel_walk_m_s2: float = 0.0  # bias random walk per sqrt(s)


NOISE_LEVELS: dict[str, SensorNoise] = {
    "none": SensorNoise(),
    "realistic": SensorNoise(
        position_m=0.02,
        position_walk_m=0.001,
        velocity_m_s=0.03,
        attitude_rad=math.radians(0.1),
        attitude_bias_rad=math.radians(0.3),
        accel_m_s2=0.15,
        accel_bias_m_s2=0.05,
        accel_walk_m_s2=0.006,
    ),
    "high": SensorNoise(
        position_m=0.1,
        position_walk_m=0.02,
        velocity_m_s=0.1,
        attitude_rad=math.radians(0.3),
        attitude_bias_rad=math.radians(1.0),
        accel_m_s2=0.5,
        accel_bias_m_s2=0.15,
        accel_walk_m_s2=0.02,
    ),
}


@dataclass(frozen=True)
class SensorReading:
    """One sample as the autopilot publishes it (model frame except the body-frame IMU)."""

    t_s: float
    p_m: FloatArray  # (3,) model frame, x North, y West, z up
    v_m_s: FloatArray  # (3,)
    roll_rad: float
    theta_rad: float  # + = nose down
    yaw_rad: float  # model yaw, from North toward West
    specific_force_frd_m_s2: FloatArray  # (3,) body FRD, what an accelerometer reads
    load_q: FloatArray | None  # (3,) cable direction, None without a load sensor


def noise_level(name: str) -> SensorNoise:
    """The `SensorNoise` of a level name; ValueError naming the levels for an unknown one."""
    try:
        return NOISE_LEVELS[name]
    except KeyError:
        raise ValueError(
            f"unknown sensor noise level {name!r}; choose one of {', '.join(NOISE_LEVELS)}"
        ) from None


class SensorModel:
    """Seeded sensor noise over truth samples; `read_planar(truth)` for the planar plant,
    `read(...)` for any truth given as vectors."""

    def __init__(
        self,
        params: Params,
        level: str | SensorNoise = "realistic",
        *,
        seed: int = 0,
        load_sensor: bool = True,
    ) -> None:
        self.params = params
        self.noise = noise_level(level) if isinstance(level, str) else level
        self.load_sensor = load_sensor
        self._rng = np.random.default_rng(seed)
        n = self.noise
        self._attitude_bias = self._rng.normal(0.0, 1.0, 3) * n.attitude_bias_rad
        self._accel_bias = self._rng.normal(0.0, 1.0, 3) * n.accel_bias_m_s2
        self._position_drift = np.zeros(3)
        self._t_s: float | None = None
        self._models: dict[Physics, Model] = {}
        self._models3d: dict[Physics, Model3d] = {}

    def read(
        self,
        t_s: float,
        p_m: FloatArray,
        v_m_s: FloatArray,
        attitude_rad: tuple[float, float, float],
        accel_m_s2: FloatArray,
        load_q: FloatArray | None,
    ) -> SensorReading:
        """Corrupt one truth sample: position, velocity, (roll, theta, yaw), the vehicle's
        true acceleration (model frame) and cable direction."""
        n, rng = self.noise, self._rng
        dt = 0.0 if self._t_s is None else max(0.0, t_s - self._t_s)
        self._t_s = t_s
        if dt > 0.0:
            root = math.sqrt(dt)
            self._position_drift += rng.normal(0.0, 1.0, 3) * n.position_walk_m * root
            self._accel_bias += rng.normal(0.0, 1.0, 3) * n.accel_walk_m_s2 * root
        roll, theta, yaw = attitude_rad
        g = self.params.physics.gravity_m_s2
        specific_world = np.asarray(accel_m_s2, dtype=float) + np.array([0.0, 0.0, g])
        f_frd = np.array(model3_to_frd(specific_world, roll, theta, yaw))
        f_frd = f_frd + self._accel_bias + rng.normal(0.0, 1.0, 3) * n.accel_m_s2
        att = (
            np.array([roll, theta, yaw])
            + self._attitude_bias
            + rng.normal(0.0, 1.0, 3) * n.attitude_rad
        )
        p = np.asarray(p_m, dtype=float) + self._position_drift
        p = p + rng.normal(0.0, 1.0, 3) * n.position_m
        v = np.asarray(v_m_s, dtype=float) + rng.normal(0.0, 1.0, 3) * n.velocity_m_s
        q = None
        if self.load_sensor and load_q is not None:
            q = np.asarray(load_q, dtype=float).copy()
        return SensorReading(
            t_s=t_s,
            p_m=p,
            v_m_s=v,
            roll_rad=float(att[0]),
            theta_rad=float(att[1]),
            yaw_rad=float(att[2]),
            specific_force_frd_m_s2=f_frd,
            load_q=q,
        )

    def true_accel_planar(self, truth: Truth, physics: Physics | None = None) -> FloatArray:
        """The planar vehicle's acceleration (model frame, 3-vector with y = 0) at a truth
        sample: the exact model at the produced thrust and the acting disturbance, on the
        physics the plant flies now (`physics`, default the constructor's: pass the plant's
        after a `PlantChange`)."""
        phys = self.params.physics if physics is None else physics
        if truth.contact is not Contact.TAUT:
            up = np.array([math.sin(truth.theta_rad), 0.0, math.cos(truth.theta_rad)])
            d = truth.disturbance
            force = np.array([float(d[0]), 0.0, float(d[1])])
            return _untethered_accel(truth.contact, truth.thrust_n, up, force, phys)
        model = self._models.get(phys)
        if model is None:
            model = self._models[phys] = build_model(ModelKind.EXACT, phys)
        xdot = model.xdot(
            truth.state, np.array([truth.theta_rad, truth.thrust_n]), truth.disturbance
        )
        return np.array([xdot[2], 0.0, xdot[3]])

    def read_planar(self, truth: Truth, physics: Physics | None = None) -> SensorReading:
        """A planar plant's truth sample through the sensors (the plane y = 0, wings level);
        `physics`: the plant's current physics (see `true_accel_planar`)."""
        s = truth.state
        phi = float(s[4])
        return self.read(
            truth.t_s,
            np.array([s[0], 0.0, s[1]]),
            np.array([s[2], 0.0, s[3]]),
            (0.0, truth.theta_rad, 0.0),
            self.true_accel_planar(truth, physics),
            np.array([math.sin(phi), 0.0, -math.cos(phi)]),
        )

    def true_accel_3d(self, truth: Truth3d, physics: Physics | None = None) -> FloatArray:
        """The 3-D vehicle's acceleration (model frame) at a truth sample: the exact 3-D model
        with the produced thrust along the body's up axis."""
        return self._accel_3d(
            truth.state,
            (truth.roll_rad, truth.theta_rad, truth.yaw_rad),
            truth.thrust_n,
            truth.disturbance,
            physics,
        )

    def _accel_3d(
        self,
        x_s3: FloatArray,
        attitude: tuple[float, float, float],
        thrust_n: float,
        disturbance: FloatArray,
        physics: Physics | None,
    ) -> FloatArray:
        phys = self.params.physics if physics is None else physics
        model = self._models3d.get(phys)
        if model is None:
            model = self._models3d[phys] = build_model3d(ModelKind.EXACT, phys)
        assert model.f_force is not None
        up = np.array(frd_to_model3((0.0, 0.0, -1.0), *attitude))
        xdot = np.asarray(model.f_force(x_s3, thrust_n * up, disturbance), dtype=float)
        return xdot.reshape(-1)[3:6]

    def read_3d(self, truth: Truth3d, physics: Physics | None = None) -> SensorReading:
        """A 3-D plant's truth sample through the sensors."""
        return self.read(
            truth.t_s,
            truth.p_m,
            truth.v_m_s,
            (truth.roll_rad, truth.theta_rad, truth.yaw_rad),
            self.true_accel_3d(truth, physics),
            truth.q_cable,
        )


def _untethered_accel(
    contact: Contact, thrust_n: float, up: FloatArray, force_n: FloatArray, physics: Physics
) -> FloatArray:
    """The vehicle's acceleration (model frame, 3-vector) with the line slack (the vehicle
    alone: thrust along `up`, gravity, the external force on it) or landed (at rest)."""
    if contact is Contact.LANDED:
        return np.zeros(3)
    a = (thrust_n * np.asarray(up, dtype=float) + np.asarray(force_n, dtype=float)) / (
        physics.vehicle_mass_kg
    )
    a[2] -= physics.gravity_m_s2
    return a


@dataclass(frozen=True)
class SensedTruth(Truth):
    """A planar truth with the accelerometer's reading (what HIGHRES_IMU carries)."""

    specific_force_frd_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SensedTruth3d(Truth3dView):
    """A 3-D truth with the accelerometer's reading."""

    specific_force_frd_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)


class NoisyTelemetry:
    """The plant process's sensors: `telemetry(truth)` is the truth the telemetry encoder
    reads with position, velocity and attitude as `SensorModel` corrupts them
    (`--sensor-noise`; the load sensor's angle and the ground-truth log stay exact), and
    `with_imu(truth)` adds the accelerometer's specific force (HIGHRES_IMU). One draw per truth
    sample, so every message of a bundle carries the same corrupted sample."""

    def __init__(self, params: Params, level: str, *, seed: int = 0) -> None:
        self.sensors = SensorModel(params, level, seed=seed)
        self._t_s: float | None = None
        self._last: tuple[Truth, SensorReading] | None = None

    def _sample(self, truth: Truth, physics: Physics | None) -> tuple[Truth, SensorReading]:
        if self._last is not None and self._t_s == truth.t_s:
            return self._last
        noisy: Truth
        if isinstance(truth, Truth3dView):
            x3 = truth.exact_state
            attitude = (truth.roll_rad, truth.theta_rad, truth.yaw_rad)
            if truth.contact is Contact.TAUT:
                accel = self.sensors._accel_3d(
                    x3, attitude, truth.thrust_n, truth.disturbance3, physics
                )
            else:
                phys = self.sensors.params.physics if physics is None else physics
                up = np.array(frd_to_model3((0.0, 0.0, -1.0), *attitude))
                force = np.asarray(truth.disturbance3, dtype=float)[0:3]
                accel = _untethered_accel(truth.contact, truth.thrust_n, up, force, phys)
            r = self.sensors.read(
                truth.t_s, x3[0:3], x3[3:6], attitude, accel, np.asarray(truth.load_direction)
            )
            exact = np.array(x3, dtype=float)
            exact[0:3], exact[3:6] = r.p_m, r.v_m_s
            noisy = replace(
                truth,
                state=_planar_state(truth.state, r),
                exact_state=exact,
                theta_rad=r.theta_rad,
                roll_angle_rad=r.roll_rad,
                yaw_angle_rad=r.yaw_rad,
                attitude_q_wxyz=_quaternion(r.roll_rad, r.theta_rad, r.yaw_rad),
            )
        else:
            r = self.sensors.read_planar(truth, physics)
            noisy = replace(
                truth,
                state=_planar_state(truth.state, r),
                theta_rad=r.theta_rad,
                attitude_q_wxyz=_quaternion(0.0, r.theta_rad, 0.0),
            )
        self._t_s, self._last = truth.t_s, (noisy, r)
        return noisy, r

    def telemetry(self, truth: Truth, physics: Physics | None = None) -> Truth:
        return self._sample(truth, physics)[0]

    def with_imu(self, truth: Truth, physics: Physics | None = None) -> Truth:
        """`truth` (as it is: the IMU stream's other fields are the gyro's) with the
        accelerometer's specific force of this sample."""
        _, r = self._sample(truth, physics)
        f = r.specific_force_frd_m_s2
        values = {fl.name: getattr(truth, fl.name) for fl in fields(truth) if fl.init}
        values["specific_force_frd_m_s2"] = (float(f[0]), float(f[1]), float(f[2]))
        if isinstance(truth, Truth3dView):
            return SensedTruth3d(**values)
        return SensedTruth(**values)


def _planar_state(state: FloatArray, r: SensorReading) -> FloatArray:
    s = np.array(state, dtype=float)
    s[0], s[1], s[2], s[3] = r.p_m[0], r.p_m[2], r.v_m_s[0], r.v_m_s[2]
    return s


def _quaternion(roll: float, theta: float, yaw_model: float) -> tuple[float, float, float, float]:
    q = attitude3_to_quaternion(roll, theta, -yaw_model)  # NED yaw = -model yaw
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])
