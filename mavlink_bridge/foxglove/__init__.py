"""Foxglove 3-D view of a flight log: the vehicle, its rotors, the cable, the load, the
reference and the NMPC's predicted path as `foxglove.SceneUpdate` / `foxglove.FrameTransforms`
(written with the `foxglove-sdk` package), on the simulation clock. See docs/flight-log.md."""

from .convert import ConvertResult, convert
from .geometry import BODY_FRAME, LOAD_FRAME, WORLD_FRAME

__all__ = ["BODY_FRAME", "LOAD_FRAME", "WORLD_FRAME", "ConvertResult", "convert"]
