"""Before and after control: the autopilot's own take-off from the ground, and its landing.

A flight starts on the ground. The NMPC does not fly the take-off: the autopilot's take-off
flies the ground contact, its land detector and the load lifting off the ground with its own
position controller, while the NMPC's model assumes an airborne vehicle with a taut cable, and every
scenario starts from a hover. So a landed PX4 vehicle takes off with its own take-off
(AUTO.TAKEOFF) to `--takeoff-height` above the take-off point, settles in AUTO.LOITER, and
offboard control is engaged from that hover. With `--land` the flight ends with the
autopilot's landing (AUTO.LAND) instead of a hand-back to a hold mode.

ArduCopter: switch to GUIDED, arm once its pre-arm checks pass (the EKF wait, said in plain
words; `vehicle_readiness.arm_when_ready`), NAV_TAKEOFF with param7 = the height above home,
wait until it hovers at the height, still in GUIDED. No attitude setpoints are sent in GUIDED
(ArduCopter would take them and leave its position hold); GUID_TIMEOUT covers the switch.

After the take-off (or for a vehicle already in the air) `calibrate_hover` hovers a few
seconds under the autopilot's own control and averages the throttle it reports applying
(`hover_calibration`): the hover throttle the thrust scale then uses.

Heights are above the take-off point: the local position's height when the take-off was
commanded (the local origin need not be on the ground). For PX4 the keep-alive streams hold
setpoints throughout, so its offboard signal never lapses between the phases.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from mavlink_bridge import codec
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from mavlink_bridge.vehicle_client import EngagementError, VehicleClient
from mavlink_bridge.vehicle_readiness import arm_when_ready
from mavlink_bridge.vehicle_state import LandedState

from .hover_calibration import HoverCalibration, HoverThrottleMeter

LANDED_STATE_WAIT_S = 3.0
HOME_WAIT_S = 3.0
TAKEOFF_TIMEOUT_S = 60.0
LAND_TIMEOUT_S = 60.0
PROGRESS_EVERY_S = 2.0
HEIGHT_TOLERANCE_M = 0.3
SPEED_TOLERANCE_M_S = 0.3
SETTLE_S = 1.0
PREARM_TIMEOUT_S = 120.0  # ArduCopter SITL needs 27-40 s at speed-up 1
CALIBRATION_S = 3.0


class GroundPhases:
    """Take-off before engagement and landing after control, for one vehicle."""

    def __init__(
        self,
        client: VehicleClient,
        *,
        hold_thrust_n: float,
        say: Callable[[str], None] = print,
        wall_clock_s: Callable[[], float] = time.monotonic,
        prearm_timeout_s: float = PREARM_TIMEOUT_S,
    ) -> None:
        self.client = client
        self.prearm_timeout_s = prearm_timeout_s
        self.hold_thrust_n = hold_thrust_n
        self.say = say
        self._now = wall_clock_s
        self.takeoff_z_m: float | None = None  # model z (up) of the take-off point
        self.took_off = False  # the take-off was accepted: the vehicle is in the air because of us

    # -- take-off ----------------------------------------------------------------------------
    def take_off_if_landed(self, height_m: float) -> bool:
        """Take off to `height_m` if the vehicle says it is on the ground; True if it did."""
        state = self.client.wait_for_landed_state(LANDED_STATE_WAIT_S)
        if state is None:
            self.say(
                f"the vehicle reported no landed state within {LANDED_STATE_WAIT_S:g} s: "
                "assuming it is airborne"
            )
            return False
        if state is not LandedState.ON_GROUND:
            return False
        if self.client.autopilot is Flavour.ARDUPILOT:
            self._take_off_guided(height_m)
        else:
            self._take_off(height_m)
        return True

    def _take_off_guided(self, height_m: float) -> None:
        """ArduCopter: GUIDED, arm when ready, NAV_TAKEOFF above home, hover in GUIDED."""
        client = self.client
        client.stop_keepalive()
        guided = wire_mode(client.autopilot, FlightMode.GUIDED)
        ack = client.command(codec.CMD_DO_SET_MODE, (1.0, *guided.command_params), retries=8)
        if not ack.accepted:
            raise EngagementError(
                client.explain(
                    f"GUIDED refused before take-off ({ack.result_name})",
                    "Check the vehicle's messages",
                )
            )
        if not client.armed:
            self.say("arming in GUIDED (waiting for the pre-arm checks if needed) ...")
            arm_when_ready(client, self.prearm_timeout_s)
        z_m = self._height_and_speed()[0]
        if not math.isfinite(z_m):
            raise EngagementError(
                "cannot take off: the vehicle sends no local position and attitude (were the "
                "streams refused?), so the height above the take-off point cannot be followed"
            )
        self.takeoff_z_m = z_m
        self.say(f"taking off in GUIDED to {height_m:.1f} m above home ...")
        ack_seq = client.take_off(height_m)
        self.took_off = True
        self._wait_for_hover(height_m, ack_seq, FlightMode.GUIDED)
        self.say(f"hovering at {height_m:.1f} m above the take-off point (GUIDED)")

    def calibrate_hover(
        self,
        parameter_name: str,
        parameter_value: float | None,
        *,
        override: float | None = None,
        duration_s: float = CALIBRATION_S,
    ) -> HoverCalibration | None:
        """Hover `duration_s` under the autopilot's control, averaging the throttle it says it
        applies at a steady hover (see `hover_calibration`)."""
        client, meter = self.client, HoverThrottleMeter()
        client.applied_throttle.clear()
        end = self._now() + duration_s
        while self._now() < end:
            client.pump(0.02)
            est = client.decoder.latest()
            while client.applied_throttle:
                received_s, rec = client.applied_throttle.popleft()
                if est is not None:
                    meter.add(rec.throttle, float(est.x[3]), est.theta_rad, rec.source, received_s)
        return meter.result(parameter_name, parameter_value, override=override)

    def _take_off(self, height_m: float) -> None:
        home_m = self.client.wait_for_home(HOME_WAIT_S)
        if home_m is None:
            raise EngagementError(
                "cannot take off: the vehicle reports no home position, and PX4's take-off "
                "altitude is given above mean sea level. Check its GPS fix or EKF origin"
            )
        self.client.start_keepalive(self.hold_thrust_n)
        if not self.client.armed:
            self.client.arm()
        z_m = self._height_and_speed()[0]
        if not math.isfinite(z_m):
            raise EngagementError(
                "cannot take off: the vehicle sends no local position and attitude, so the "
                "height above the take-off point cannot be followed"
            )
        self.takeoff_z_m = z_m
        target_m = home_m + height_m
        self.say(
            f"taking off to {height_m:.1f} m above the take-off point ({target_m:.2f} m above "
            "mean sea level) ..."
        )
        ack_seq = self.client.take_off(target_m)
        self.took_off = True
        self._wait_for_hover(height_m, ack_seq)
        self.say(f"hovering at {height_m:.1f} m above the take-off point; settling {SETTLE_S:g} s")
        self.client.pump_for(SETTLE_S)

    def _wait_for_hover(
        self, height_m: float, ack_seq: int, mode: FlightMode = FlightMode.LOITER
    ) -> None:
        """Until the height is reached, the climb has stopped and the mode is `mode` (PX4
        back in LOITER, ArduCopter still in GUIDED), judged by heartbeats received after the
        take-off's ACK."""
        start = self._now()
        next_progress = start + PROGRESS_EVERY_S
        while True:
            self.client.pump(0.05)
            h, vz = self._height_and_speed()
            hb = self.client.newest_heartbeat_after(ack_seq)
            if (
                abs(h - height_m) < HEIGHT_TOLERANCE_M
                and abs(vz) < SPEED_TOLERANCE_M_S
                and self.client.flight_mode(hb) is mode
            ):
                return
            now = self._now()
            if hb is not None and not hb.armed:
                raise EngagementError(self.client.explain("the vehicle disarmed during take-off"))
            if now - start > TAKEOFF_TIMEOUT_S:
                raise EngagementError(
                    self.client.explain(
                        f"take-off did not reach {height_m:.1f} m and hover within "
                        f"{TAKEOFF_TIMEOUT_S:g} s (at {h:.2f} m, {self.client.mode})",
                        "Take over with the RC or a ground station",
                    )
                )
            if now >= next_progress:
                next_progress = now + PROGRESS_EVERY_S
                self.say(
                    f"taking off: {h:.1f} of {height_m:.1f} m above the take-off point, "
                    f"vertical speed {vz + 0.0:+.1f} m/s, {self.client.mode}"
                )

    def _height_and_speed(self) -> tuple[float, float]:
        """(height above the take-off point, or the local z before it is known; climb rate)."""
        est = self.client.decoder.latest()
        if est is None:
            return math.nan, math.nan
        z_m, vz_m_s = float(est.x[1]), float(est.x[3])
        return z_m - (self.takeoff_z_m or 0.0), vz_m_s

    # -- landing -----------------------------------------------------------------------------
    def land(self) -> None:
        """The autopilot's landing; returns once it is on the ground and disarmed."""
        self.client.start_keepalive(self.hold_thrust_n)
        how, ack_seq = self.client.land()
        self.say(f"landing ({how}) ...")
        start = self._now()
        next_progress = start + PROGRESS_EVERY_S
        while not self._landed_and_disarmed(ack_seq):
            self.client.pump(0.05)
            now = self._now()
            if now - start > LAND_TIMEOUT_S:
                raise EngagementError(
                    self.client.explain(
                        f"the vehicle did not report landed and disarmed within "
                        f"{LAND_TIMEOUT_S:g} s ({self._where()})",
                        "Take over with the RC or a ground station now",
                    )
                )
            if now >= next_progress:
                next_progress = now + PROGRESS_EVERY_S
                self.say(f"landing: {self._where()}")
        self.client.stop_keepalive()
        self.say(f"landed and disarmed ({self.client.mode})")

    def _landed_and_disarmed(self, ack_seq: int) -> bool:
        """On the ground and disarmed, by a landed state and a heartbeat after the ACK."""
        client = self.client
        hb = client.newest_heartbeat_after(ack_seq)
        on_ground = client.landed_state is LandedState.ON_GROUND
        return on_ground and client.landed_state_seq > ack_seq and hb is not None and not hb.armed

    def _where(self) -> str:
        h, vz = self._height_and_speed()
        state = self.client.landed_state.value if self.client.landed_state else "unknown"
        height = (
            f"{h:.1f} m above the take-off point, "
            if self.takeoff_z_m is not None and math.isfinite(h)
            else ""
        )
        return f"{height}vertical speed {vz + 0.0:+.1f} m/s, {state}, {self.client.mode}"
