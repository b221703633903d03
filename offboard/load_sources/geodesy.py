"""Latitude, longitude and altitude as local NED metres about an origin (flat earth).

Over the few hundred metres a flight covers the flat-earth error is far below the 1e-7 deg
(1.1 cm) resolution of GLOBAL_POSITION_INT; the radius is WGS-84's equatorial one, the one the
plant's vehicle codec uses to put its positions on the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_378_137.0


@dataclass(frozen=True)
class GeoOrigin:
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float

    def to_ned_m(
        self, latitude_deg: float, longitude_deg: float, altitude_amsl_m: float
    ) -> tuple[float, float, float]:
        """(north, east, down) [m] of a point relative to this origin."""
        north = math.radians(latitude_deg - self.latitude_deg) * EARTH_RADIUS_M
        east = (
            math.radians(longitude_deg - self.longitude_deg)
            * EARTH_RADIUS_M
            * math.cos(math.radians(self.latitude_deg))
        )
        return north, east, -(altitude_amsl_m - self.altitude_amsl_m)
