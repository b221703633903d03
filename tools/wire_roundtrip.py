"""The MAVLink wire without a socket: what the two-process path does to the numbers.

Over MAVLink the controller sees float32 telemetry and the plant sees a float32 quaternion and
a normalised float32 thrust. `WireRoundTrip` pushes the in-process values through the very
encoders and decoders the two processes use (plant telemetry encoder -> packed bytes ->
offboard telemetry decoder; offboard setpoint encoder -> packed bytes -> the plant's reading),
so the in-process simulation and a lockstep flight compute the same thing. That matters where
the closed loop is unstable (the LQR far from hover), which amplifies any rounding difference.

`SensedWire` is the wire of a vehicle without a load sensor, as the plant process sends it
with `--no-load-sensor --sensor-noise LEVEL` in lockstep: the truth through the plant's own
sensor model (`plant_sim.sensors.NoisyTelemetry`, same level and seed, so the same draws),
then ATTITUDE, ATTITUDE_QUATERNION, HIGHRES_IMU and LOCAL_NED (which closes the bundle) into
the offboard's estimate: what `--load-source estimate` feeds its estimator.

`WireRoundTrip3d` does the same for the 3-D plant and a 3-D controller (the `Wire3d` of
`closed_loop3d`): the 3-D state bundle (ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED,
DEBUG_FLOAT_ARRAY LOAD3, DEBUG_VECT LOAD) into the offboard's 3-D estimate, and a `Command3d`
through SET_ATTITUDE_TARGET's full quaternion into the roll, pitch, yaw and thrust the 3-D
plant's autopilot flies.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavlink_bridge.autopilot_side.encode import VehicleEncoder
from mavlink_bridge.codec import (
    StateEstimate,
    TelemetryDecoder,
    ThrustScale,
    encode_attitude_target,
    encode_attitude_target3,
)
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.vehicle_events import BUNDLE, BUNDLE3, Stream
from mavlink_bridge.vehicle_state import VehicleStatus
from offboard.controller_api import Command3d
from plant_sim.contact import Contact
from plant_sim.physics import Truth
from plant_sim.physics3d import Truth3d
from plant_sim.plant3d import view_of
from plant_sim.sensors import NoisyTelemetry
from slung_load_model import FloatArray, Params
from slung_load_model.frames import (
    quaternion_to_attitude3,
    quaternion_to_theta,
    yaw_model_to_ned,
    yaw_ned_to_model,
)
from slung_load_model.params import Physics

PX4_DEFAULT_HOVER_THROTTLE = 0.5  # MPC_THR_HOVER


@dataclass(frozen=True)
class Observed3d:
    """What the offboard side knows at a step: the exact 3-D state (`S3`, model frame NWU)
    and the attitude (roll, model pitch theta, model yaw) [rad]."""

    x_s3: FloatArray
    roll_rad: float
    theta_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class Setpoint3d:
    """What the plant's autopilot reads: roll, model pitch, model yaw [rad], thrust [N]."""

    roll_rad: float
    theta_rad: float
    yaw_rad: float
    thrust_n: float


class WireRoundTrip:
    def __init__(
        self,
        params: Params,
        hover_throttle: float = PX4_DEFAULT_HOVER_THROTTLE,
        plant_hover_thrust_n: float | None = None,
    ) -> None:
        """`params`: the controller's (its thrust scale); `plant_hover_thrust_n`: the thrust
        the plant's autopilot reads the hover throttle as (default: the controller's)."""
        self.hover_thrust_n = params.physics.hover_thrust_n
        self.plant_hover_thrust_n = (
            self.hover_thrust_n if plant_hover_thrust_n is None else plant_hover_thrust_n
        )
        self.hover_throttle = hover_throttle
        self._vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._offboard = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        self._encoder = VehicleEncoder(self._vehicle, Flavour.PX4)
        self._status = VehicleStatus(Flavour.PX4, FlightMode.OFFBOARD, True, True, False, False)
        self._decoder = TelemetryDecoder()
        self._scale = ThrustScale(self.hover_thrust_n, hover_throttle)

    @staticmethod
    def _bytes(mav: Any, msg: Any) -> Any:
        return mav.decode(bytearray(msg.pack(mav)))

    def telemetry(self, truth: Truth, boot_ms: int) -> StateEstimate:
        """The state estimate the offboard process decodes from the plant's state bundle."""
        est = None
        for stream in BUNDLE:
            msg = self._encoder.stream(stream, truth, self._status, boot_ms)
            est = self._decoder.decode(self._bytes(self._offboard, msg))
        assert isinstance(est, StateEstimate), "the load vector closes the bundle"
        return est

    def command(self, theta_rad: float, thrust_n: float, stamp_ms: int) -> tuple[float, float]:
        """(theta, T) as the plant reads the setpoint the offboard process sends for them."""
        msg, _ = encode_attitude_target(theta_rad, thrust_n, self._scale, stamp_ms)
        sp = self._bytes(self._vehicle, msg)
        return quaternion_to_theta(
            list(sp.q)
        ), sp.thrust * self.plant_hover_thrust_n / self.hover_throttle


# The plant's lockstep bundle without the load sensor (plant_sim.app: the IMU before the position)
SENSED_BUNDLE = (Stream.EULER_ANGLES, Stream.QUATERNION, Stream.IMU, Stream.LOCAL_NED)
SENSED_BUNDLE3 = SENSED_BUNDLE


class SensedWire:
    """The plant's sensors and the wire without a load sensor (see the module docstring):
    `telemetry(truth, physics, boot_ms)` -> the `StateEstimate` the offboard decodes, its
    accelerometer reading included. Planar and 3-D (`three_d`: a `Truth3d` is viewed as the
    3-D plant sends it)."""

    def __init__(
        self,
        params: Params,
        plant_params: Params,
        level: str,
        *,
        seed: int = 0,
        plant_hover_thrust_n: float | None = None,
        three_d: bool = False,
    ) -> None:
        self._wire = WireRoundTrip(params, plant_hover_thrust_n=plant_hover_thrust_n)
        self._wire._decoder = TelemetryDecoder(position_closes_bundle=True)
        self.sensors = NoisyTelemetry(plant_params, level, seed=seed)
        self.level = level
        self.three_d = three_d
        self.cable_m = plant_params.physics.cable_length_m

    def telemetry(self, truth: Truth | Truth3d, physics: Physics, boot_ms: int) -> StateEstimate:
        w = self._wire
        vehicle: Truth = (
            view_of(truth, Contact.TAUT, truth.state[0:3], self.cable_m)  # type: ignore[arg-type]
            if self.three_d
            else truth  # type: ignore[assignment]
        )
        est = None
        for stream in SENSED_BUNDLE3 if self.three_d else SENSED_BUNDLE:
            if stream is Stream.IMU:
                seen = self.sensors.with_imu(vehicle, physics)
            elif self.level != "none":  # as the plant: the truth itself without noise
                seen = self.sensors.telemetry(vehicle, physics)
            else:
                seen = vehicle
            msg = w._encoder.stream(stream, seen, w._status, boot_ms)
            est = w._decoder.decode(w._bytes(w._offboard, msg))
        assert isinstance(est, StateEstimate), "the position closes the bundle"
        return est


class WireRoundTrip3d:
    """The 3-D wire, a `closed_loop3d.Wire3d`: `telemetry` (a `PlantPhysics3d` truth -> what
    the offboard's 3-D loop reads from its estimate: `x3`, roll, theta, yaw) and `command` (a
    `Command3d` -> the roll, theta, yaw (model frame) and thrust the plant's autopilot holds),
    through the processes' encoders and decoders, bytes included."""

    def __init__(
        self,
        params: Params,
        hover_throttle: float = PX4_DEFAULT_HOVER_THROTTLE,
        plant_hover_thrust_n: float | None = None,
    ) -> None:
        """Arguments as `WireRoundTrip`'s."""
        self._planar = WireRoundTrip(params, hover_throttle, plant_hover_thrust_n)
        self.cable_m = params.physics.cable_length_m

    def estimate(self, truth: Truth3d, boot_ms: int) -> StateEstimate:
        """The offboard's estimate of the plant's 3-D state bundle at `truth`."""
        w = self._planar
        vehicle = view_of(truth, Contact.TAUT, truth.state[0:3], self.cable_m)
        est = None
        for stream in BUNDLE3:
            msg = w._encoder.stream(stream, vehicle, w._status, boot_ms)
            est = w._decoder.decode(w._bytes(w._offboard, msg))
        assert isinstance(est, StateEstimate), "the load vector closes the bundle"
        return est

    def telemetry(self, truth: Truth3d, boot_ms: int) -> Observed3d:
        est = self.estimate(truth, boot_ms)
        return Observed3d(np.array(est.x3, dtype=float), est.roll_rad, est.theta_rad,
                          est.yaw_rad)  # fmt: skip

    def command(self, command: Command3d, stamp_ms: int) -> Setpoint3d:
        w = self._planar
        yaw_ned = yaw_model_to_ned(command.yaw_rad)
        msg, _ = encode_attitude_target3(
            command.roll_rad, command.theta_rad, yaw_ned, command.thrust_n, w._scale, stamp_ms
        )
        sp = w._bytes(w._vehicle, msg)
        roll, theta, yaw_sp_ned = quaternion_to_attitude3(tuple(float(c) for c in sp.q))
        thrust = float(sp.thrust) * w.plant_hover_thrust_n / w.hover_throttle
        return Setpoint3d(roll, theta, yaw_ned_to_model(yaw_sp_ned), thrust)
