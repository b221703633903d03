"""Where the offboard's load angle comes from (`--load-source`): the choice, and the sources.

- ``message``: the vehicle's DEBUG_VECT ``LOAD`` (phi, phi rate, tension), as this project's
  plant sends it: the bundle closes on the load vector (`mavlink_bridge.codec`).
- ``payload``: a payload that reports its own position, a second MAVLink system's
  GLOBAL_POSITION_INT (ArduCopter SITL's slung payload, or a payload with its own GPS and
  autopilot): `payload.PayloadLoadSource` turns it into the cable direction and rate.
- ``estimate``: no load message and no payload position: an estimator of the load from the
  vehicle's own motion (attitude, position, velocity, HIGHRES_IMU / SCALED_IMU, the command
  flown): `estimate.EstimateLoadSource` (docs/estimation.md); the controller also takes its
  wind and hover-thrust estimates into its prediction (offset-free). With `--payload-sysid`
  a payload that reports its own position is fused as a cable-direction measurement each
  time a new sample arrives (`--fuse-payload no` switches that off); the estimate never
  needs it.
"""

from __future__ import annotations

from enum import StrEnum

from ..errors import ConfigurationError


class LoadSourceKind(StrEnum):
    MESSAGE = "message"
    PAYLOAD = "payload"
    ESTIMATE = "estimate"


LOAD_SOURCE_HELP = (
    "where the load angle comes from: 'message' (the vehicle's DEBUG_VECT LOAD, as the "
    "plant sends it; the default), 'payload' (a payload that reports its own position: a "
    "second MAVLink system's GLOBAL_POSITION_INT, --payload-sysid), 'estimate' (no load "
    "sensor: an EKF estimates the swing, the hover thrust and the wind from attitude, "
    "position, velocity and HIGHRES_IMU (or SCALED_IMU, else the differentiated velocity); "
    "the controller flies on it, offset-free)"
)


def check_load_source(
    kind: LoadSourceKind, payload_sysid: int | None, fuse_payload: bool = True
) -> None:
    """A clear configuration error for a choice that cannot fly (ConfigurationError)."""
    if kind is LoadSourceKind.PAYLOAD and payload_sysid is None:
        raise ConfigurationError(
            "--load-source payload needs --payload-sysid N: the MAVLink system id the payload "
            "reports its position with (ArduCopter SITL: SIM_SLUP_SYSID, default 2)"
        )
    if kind is LoadSourceKind.MESSAGE and payload_sysid is not None:
        raise ConfigurationError(
            "--payload-sysid is only used with --load-source payload or estimate (fused)"
        )
    if not fuse_payload and kind is not LoadSourceKind.ESTIMATE:
        raise ConfigurationError("--fuse-payload is only used with --load-source estimate")
