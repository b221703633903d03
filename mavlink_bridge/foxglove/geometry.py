"""The 3-D frames of the Foxglove scene and the vehicle's drawing dimensions.

The conversions themselves (model -> NWU world, pitch -> quaternion) live in
`slung_load_model/frames.py` with every other frame conversion.

World frame `world`: right-handed **x North, y West, z up** (NWU). The model's plane is
y = 0: model x (North) is world x, model z (up) is world z, so a model position reads
unchanged in the scene. (ENU would put North on y; NWU keeps the model's axes.)

Body frame `base_link`: FLU (x forward = North at yaw 0, y left = West, z up), at the vehicle's
centre of gravity, where the cable is attached. The model pitch theta (+ = nose down, thrust
tilted toward +x) is a rotation by +theta about the body y axis: R_y(theta) takes the nose
(1, 0, 0) to (cos theta, 0, -sin theta).

Load frame `load`: at the load's centre, axes parallel to the world's.
"""

from __future__ import annotations

from dataclasses import dataclass

from slung_load_model import Params
from slung_load_model.frames import (  # the conversions live with every other frame conversion
    Vec3,
)

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
LOAD_FRAME = "load"


@dataclass(frozen=True)
class Drawing:
    """Sizes of the drawn vehicle and load [m]."""

    cable_m: float
    arm_m: float
    rotor_radius_m: float = 0.12
    body_m: float = 0.18
    body_height_m: float = 0.06
    arm_width_m: float = 0.025
    load_diameter_m: float = 0.22
    cable_thickness_m: float = 0.012

    @staticmethod
    def of(params: Params) -> Drawing:
        arm = params.airframe.arm_length_m
        return Drawing(
            cable_m=params.physics.cable_length_m,
            arm_m=arm,
            rotor_radius_m=min(0.12, 0.45 * arm),
        )

    def rotor_positions(self) -> dict[str, Vec3]:
        """Rotor hubs in `base_link` ("+" layout: front on the nose, left on +y)."""
        h = 0.5 * self.body_height_m + 0.01
        a = self.arm_m
        return {
            "front": (a, 0.0, h),
            "rear": (-a, 0.0, h),
            "left": (0.0, a, h),
            "right": (0.0, -a, h),
        }
