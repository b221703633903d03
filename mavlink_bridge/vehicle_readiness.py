"""Before a flight: ask for the streams the offboard needs, and wait until the vehicle can arm.

**Streams.** ArduCopter streams almost nothing until asked (HEARTBEAT, a little SYS_STATUS).
`request_streams` asks for each message the offboard reads with MAV_CMD_SET_MESSAGE_INTERVAL;
a message the vehicle refuses (or does not acknowledge) is asked again with the older
REQUEST_DATA_STREAM of its group. Then it listens and reports the rates it actually gets: a
vehicle may serve less than asked (link bandwidth, SRn_* limits), and the loop and the
payload predictor must know.

**Arming.** ArduCopter refuses to arm until its EKF has a position (27-40 s after boot in SITL
at speed-up 1), saying why in "PreArm: ..." texts. `arm_when_ready` tries to arm every few
seconds until it is accepted or a bound passes, and says in plain words what the vehicle is
waiting for meanwhile.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from . import codec
from .ardupilot_wire import (
    CMD_SET_MESSAGE_INTERVAL,
    MESSAGE_GROUPS,
    encode_request_data_stream,
    message_interval_params,
)
from .vehicle_client import EngagementError, VehicleClient

MEASURE_S = 2.0
ARM_RETRY_EVERY_S = 3.0
REPORT_EVERY_S = 5.0
ENOUGH_FRACTION = 0.8  # a stream at this fraction of the rate asked for is "as asked"


@dataclass(frozen=True)
class StreamRate:
    """One message asked for: the rate asked, how, and the rate measured."""

    message: str
    asked_hz: float
    how: str  # "SET_MESSAGE_INTERVAL", "REQUEST_DATA_STREAM" or "refused"
    got_hz: float
    measured_s: float = MEASURE_S

    @property
    def judged(self) -> bool:
        """Enough messages were due in the measurement to judge the rate (at least 4)."""
        return self.asked_hz * self.measured_s >= 4.0

    @property
    def short(self) -> bool:
        return self.judged and self.got_hz < ENOUGH_FRACTION * self.asked_hz

    def describe(self) -> str:
        flag = " (LESS than asked)" if self.short else ""
        if not self.judged:
            flag = f" (asked {self.asked_hz:g} Hz: too slow to judge in {self.measured_s:g} s)"
        return f"{self.message} {self.got_hz:.1f} Hz{flag}"

    def to_dict(self) -> dict[str, object]:
        return {
            "message": self.message,
            "asked_hz": self.asked_hz,
            "how": self.how,
            "got_hz": self.got_hz,
        }


def offboard_streams(
    rate_hz: float,
    *,
    ardupilot: bool,
    payload: bool,
    load_3d: bool = False,
    terrain: bool = False,
    estimate: bool = False,
) -> dict[str, float]:
    """The messages (name -> Hz) the offboard asks for: ArduCopter streams only on request
    (with the load messages of this project's plant: DEBUG_VECT, in 3-D DEBUG_FLOAT_ARRAY too,
    unless the load comes from the payload); a payload source needs the vehicle's global
    position at the loop rate (PX4 streams the rest by itself); answering terrain needs the
    vehicle's TERRAIN_REQUEST, in ArduPilot's EXTRA3 group; a load estimator (`estimate`)
    needs the accelerometer (HIGHRES_IMU) at the loop rate instead of the load messages.
    Empty: nothing to ask."""
    wanted: dict[str, float] = {}
    if ardupilot:
        wanted = {
            "ATTITUDE": rate_hz,
            "LOCAL_POSITION_NED": rate_hz,
            "GLOBAL_POSITION_INT": 5.0,
            "EXTENDED_SYS_STATE": 2.0,
            "SYS_STATUS": 1.0,
            "ATTITUDE_TARGET": 10.0,
            "HOME_POSITION": 0.5,
        }
        if estimate:
            wanted["HIGHRES_IMU"] = rate_hz  # the estimator's acceleration
        elif not payload:
            wanted["DEBUG_VECT"] = rate_hz  # the load angle: it closes the bundle
            if load_3d:
                wanted["DEBUG_FLOAT_ARRAY"] = rate_hz  # the 3-D load direction before it
    if ardupilot and terrain:
        wanted["TERRAIN_REQUEST"] = 1.0
    if payload:
        wanted["GLOBAL_POSITION_INT"] = rate_hz
    return wanted


def request_streams(
    client: VehicleClient,
    wanted_hz: Mapping[str, float],
    *,
    measure_s: float = MEASURE_S,
    payload_system: int | None = None,
) -> list[StreamRate]:
    """Ask for every stream in `wanted_hz` (message name -> Hz); measure and report them."""
    how: dict[str, str] = {}
    fallback_groups: dict[int, float] = {}
    for name, hz in wanted_hz.items():
        try:
            ack = client.command(
                CMD_SET_MESSAGE_INTERVAL,
                message_interval_params(name, hz),
                retries=2,
                timeout_s=0.3,
            )
            accepted = ack.accepted
        except EngagementError:  # no answer at all
            accepted = False
        if accepted:
            how[name] = "SET_MESSAGE_INTERVAL"
        elif name in MESSAGE_GROUPS:
            group = MESSAGE_GROUPS[name]
            fallback_groups[group] = max(fallback_groups.get(group, 0.0), hz)
            how[name] = "REQUEST_DATA_STREAM"
        else:
            how[name] = "refused"
    for group, hz in fallback_groups.items():
        client.link.send(
            encode_request_data_stream(
                group,
                hz,
                target_system=client.target_system,
                target_component=client.target_component,
            )
        )
    client.pump_for(measure_s)
    rates = [
        StreamRate(
            name, hz, how[name], client.received_rate_hz(name, window_s=measure_s), measure_s
        )
        for name, hz in wanted_hz.items()
    ]
    client.say("streams (measured): " + ", ".join(r.describe() for r in rates))
    if fallback_groups:
        names = [r.message for r in rates if r.how == "REQUEST_DATA_STREAM"]
        client.say(f"SET_MESSAGE_INTERVAL refused for {', '.join(names)}: REQUEST_DATA_STREAM sent")
    if payload_system is not None:
        got = client.received_rate_hz(
            "GLOBAL_POSITION_INT", system=payload_system, window_s=measure_s
        )
        client.say(
            f"payload (system {payload_system}): GLOBAL_POSITION_INT {got:.1f} Hz"
            + ("" if got > 0 else " -- NOTHING heard: check --payload-sysid and the payload")
        )
    return rates


# What ArduCopter's arming refusals mean, in plain words (substring -> explanation).
_PLAIN = (
    ("Need Position Estimate", "its EKF has no position yet (GPS not in use)"),
    ("waiting for home", "it has no home position yet"),
    ("Gyros inconsistent", "its gyros are still settling"),
    ("Accels inconsistent", "its accelerometers are still settling"),
    ("EKF attitude is bad", "its EKF attitude has not converged"),
    ("not using configured AHRS", "its EKF is not running yet"),
    ("GPS", "its GPS has no usable fix yet"),
    ("Throttle", "the throttle is not at minimum"),
    ("RC", "the RC is not calibrated or not present"),
)


def plain_words(reason: str) -> str:
    """An autopilot's arming refusal, said plainly (the original kept in quotes)."""
    for key, words in _PLAIN:
        if key.lower() in reason.lower():
            return f'{words} ("{reason}")'
    return f'"{reason}"'


def arm_when_ready(client: VehicleClient, timeout_s: float) -> float:
    """Arm, retrying while the vehicle's pre-arm checks refuse; returns the seconds waited.

    EngagementError (with the vehicle's reasons) if it still refuses after `timeout_s`."""
    start = client.wall_s()
    next_report = start  # the first refusal is said at once, then every REPORT_EVERY_S
    while True:
        ack = client.command(codec.CMD_ARM_DISARM, (1.0,), retries=3)
        now = client.wall_s()
        if ack.accepted:
            waited = now - start
            if waited > 1.0:
                client.say(f"armed after waiting {waited:.0f} s for the vehicle to be ready")
            return waited
        if now - start > timeout_s:
            raise EngagementError(
                client.explain(
                    f"the vehicle was not ready to arm within {timeout_s:.0f} s (answer "
                    f"{ack.result_name})",
                    "Check its pre-arm messages (EKF, GPS, sensors); a SITL may need longer: "
                    "--prearm-timeout",
                    settle_s=0.5,
                )
            )
        client.pump_for(0.3)
        if client.wall_s() >= next_report:
            next_report = client.wall_s() + REPORT_EVERY_S
            reasons = client.recent_reasons(window_s=2 * ARM_RETRY_EVERY_S + REPORT_EVERY_S)
            said = "; ".join(plain_words(r) for r in reasons) or "no reason given yet"
            client.say(
                f"waiting for the vehicle to be ready to arm ({client.wall_s() - start:.0f} s "
                f"of at most {timeout_s:.0f} s): {said}"
            )
        client.pump_for(max(0.0, ARM_RETRY_EVERY_S - 0.3))
