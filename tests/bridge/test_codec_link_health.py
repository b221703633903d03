"""What the offboard needs from the wire to judge a link: TIMESYNC answers (the round trip)
and a bundle's completeness (a lost part must not pass as complete), on real MAVLink 2 bytes."""

from __future__ import annotations

import math
from typing import Any

from test_codec import wire

from mavlink_bridge import codec
from mavlink_bridge.dialect import mavlink
from slung_load_model import frames


def _parts(t_ms: int, pitch: float = -0.1) -> dict[str, Any]:
    q = frames.euler_to_quaternion(0.0, pitch, 0.0)
    return {
        "euler": mavlink.MAVLink_attitude_message(t_ms, 0.0, pitch, 0.0, 0.0, 0.0, 0.0),
        "quaternion": mavlink.MAVLink_attitude_quaternion_message(t_ms, *q, 0.0, 0.0, 0.0),
        "position": mavlink.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, -5.0, 0, 0, 0),
        "load": mavlink.MAVLink_debug_vect_message(b"LOAD", t_ms * 1000, 0.3, 0.0, 10.0),
    }


def _decode(dec: codec.TelemetryDecoder, t_ms: int, *, skip: str = "") -> Any:
    out = None
    for name, msg in _parts(t_ms).items():
        if name != skip:
            out = dec.decode(wire(msg))
    return out


def test_a_timesync_answer_decodes_to_the_round_trip_fields() -> None:
    dec = codec.TelemetryDecoder()
    request = wire(codec.encode_timesync_request(123_456_789), 1, 191)
    assert (request.tc1, request.ts1) == (0, 123_456_789)
    assert dec.decode(request) is None  # a request (tc1 = 0) is not an answer
    answer = dec.decode(wire(mavlink.MAVLink_timesync_message(987_000_000, 123_456_789)))
    assert answer == codec.TimesyncReply(vehicle_ns=987_000_000, request_ns=123_456_789)
    other = wire(mavlink.MAVLink_timesync_message(5, 6), src_system=7)
    assert dec.decode(other) is None  # another system's answer


def test_a_bundle_missing_a_part_is_not_complete() -> None:
    dec = codec.TelemetryDecoder()
    assert _decode(dec, 1000).bundle_complete
    # the Euler attitude lost: the quaternion has the same stamp, the bundle is whole
    assert _decode(dec, 1020, skip="euler").bundle_complete
    # the quaternion lost: the Euler copy alone rounds differently: not complete
    est = _decode(dec, 1040, skip="quaternion")
    assert not est.bundle_complete and est.load_valid and math.isfinite(est.theta_rad)
    # the position lost: the bundle carries the previous one's
    assert not _decode(dec, 1060, skip="position").bundle_complete
    assert _decode(dec, 1080).bundle_complete
    # a re-sent bundle whose quaternion is lost this time, after the first copy's came: the
    # Euler copy of the re-send overwrote it, so still not complete
    assert not _decode(dec, 1100, skip="position").bundle_complete
    assert not _decode(dec, 1100, skip="quaternion").bundle_complete
    assert _decode(dec, 1100).bundle_complete
    # a vehicle that never sends quaternions completes bundles with the Euler attitude
    euler_only = codec.TelemetryDecoder()
    assert _decode(euler_only, 1000, skip="quaternion").bundle_complete
