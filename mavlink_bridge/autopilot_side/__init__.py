"""The vehicle side of MAVLink, used by the plant simulator: decode what a ground station or
offboard computer sends into the vehicle side's typed events (`mavlink_bridge.vehicle_events`),
and encode the vehicle's telemetry and answers the way PX4 or ArduCopter would.

The simulator's autopilot logic stays free of MAVLink names; this package is the only place
where the vehicle's wire format is spelled.
"""

from .decode import VehicleDecoder
from .encode import VehicleEncoder

__all__ = ["VehicleDecoder", "VehicleEncoder"]
