"""Foxglove messages of the 3-D scene (built and encoded with the `foxglove-sdk` package).

Topics (schemas `foxglove.*`, protobuf-encoded as the SDK writes them):
- `/foxglove/tf` FrameTransforms: world -> base_link (vehicle) and world -> load.
- `/foxglove/vehicle` SceneUpdate: the body and its four rotors (boxes and cylinders in
  base_link, frame-locked, the front rotor red), the cable (a line, grey when slack), the load
  (a sphere) and its trail over the last seconds (a line strip).
- `/foxglove/reference` SceneUpdate: the position reference (a green translucent sphere with a
  vertical drop line and a label).
- `/foxglove/prediction` SceneUpdate: the NMPC's predicted vehicle path (blue line strip with
  points) and the predicted load path (orange), from each solved cycle.
- `/foxglove/log` Log: the processes' events.
Every message carries full entities (no incremental updates), so seeking shows the scene.
A 3-D log's samples carry y, roll and yaw: the scene is then the flight in 3-D (a planar log's
are 0: its x-z plane, as before).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from slung_load_model.frames import Vec3, attitude3_world_quaternion, model3_to_world

from .geometry import BODY_FRAME, LOAD_FRAME, WORLD_FRAME, Drawing
from .sources import LogLine, Prediction, VehicleSample

TF_TOPIC = "/foxglove/tf"
VEHICLE_TOPIC = "/foxglove/vehicle"
REFERENCE_TOPIC = "/foxglove/reference"
PREDICTION_TOPIC = "/foxglove/prediction"
LOG_TOPIC = "/foxglove/log"

BODY_COLOR = Color(r=0.25, g=0.27, b=0.30, a=1.0)
ROTOR_COLOR = Color(r=0.55, g=0.57, b=0.60, a=0.75)
FRONT_ROTOR_COLOR = Color(r=0.85, g=0.15, b=0.15, a=0.85)
CABLE_TAUT_COLOR = Color(r=0.95, g=0.85, b=0.30, a=1.0)
CABLE_SLACK_COLOR = Color(r=0.6, g=0.6, b=0.6, a=0.8)
LOAD_COLOR = Color(r=0.95, g=0.50, b=0.10, a=1.0)
TRAIL_COLOR = Color(r=0.95, g=0.50, b=0.10, a=0.45)
REFERENCE_COLOR = Color(r=0.15, g=0.80, b=0.30, a=0.55)
PREDICTED_VEHICLE_COLOR = Color(r=0.20, g=0.45, b=0.95, a=0.95)
PREDICTED_LOAD_COLOR = Color(r=1.0, g=0.65, b=0.35, a=0.85)
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)

_LEVELS = {
    1: LogLevel.Debug,
    2: LogLevel.Info,
    3: LogLevel.Warning,
    4: LogLevel.Error,
    5: LogLevel.Fatal,
}


def timestamp(log_ns: int) -> Timestamp:
    sec, nsec = divmod(max(0, log_ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def _vec(v: Vec3) -> Vector3:
    return Vector3(x=v[0], y=v[1], z=v[2])


def _point(p_m: Vec3) -> Point3:
    x, y, z = model3_to_world(*p_m)
    return Point3(x=x, y=y, z=z)


def _pose(v: Vec3, q: Quaternion = IDENTITY) -> Pose:
    return Pose(position=_vec(v), orientation=q)


def transforms(s: VehicleSample, t_ns: int) -> FrameTransforms:
    qx, qy, qz, qw = attitude3_world_quaternion(s.roll_rad, s.theta_rad, s.yaw_rad)
    ts = timestamp(t_ns)
    return FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=ts,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=BODY_FRAME,
                translation=_vec(model3_to_world(*s.position_m)),
                rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
            ),
            FrameTransform(
                timestamp=ts,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=LOAD_FRAME,
                translation=_vec(model3_to_world(*s.load_m)),
                rotation=IDENTITY,
            ),
        ]
    )


def _body_entity(d: Drawing, ts: Timestamp) -> SceneEntity:
    span = 2.0 * d.arm_m
    cubes = [
        CubePrimitive(
            pose=_pose((0.0, 0.0, 0.0)),
            size=Vector3(x=d.body_m, y=d.body_m, z=d.body_height_m),
            color=BODY_COLOR,
        ),
        CubePrimitive(  # front-rear arm
            pose=_pose((0.0, 0.0, 0.0)),
            size=Vector3(x=span, y=d.arm_width_m, z=d.arm_width_m),
            color=BODY_COLOR,
        ),
        CubePrimitive(  # left-right arm
            pose=_pose((0.0, 0.0, 0.0)),
            size=Vector3(x=d.arm_width_m, y=span, z=d.arm_width_m),
            color=BODY_COLOR,
        ),
    ]
    rotors = [
        CylinderPrimitive(
            pose=_pose(hub),
            size=Vector3(x=2 * d.rotor_radius_m, y=2 * d.rotor_radius_m, z=0.012),
            bottom_scale=1.0,
            top_scale=1.0,
            color=FRONT_ROTOR_COLOR if name == "front" else ROTOR_COLOR,
        )
        for name, hub in d.rotor_positions().items()
    ]
    return SceneEntity(
        timestamp=ts,
        frame_id=BODY_FRAME,
        id="vehicle",
        frame_locked=True,
        cubes=cubes,
        cylinders=rotors,
    )


def vehicle_scene(s: VehicleSample, d: Drawing, t_ns: int, trail: Sequence[Vec3]) -> SceneUpdate:
    ts = timestamp(t_ns)
    cable = SceneEntity(
        timestamp=ts,
        frame_id=WORLD_FRAME,
        id="cable",
        lines=[
            LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=_pose((0.0, 0.0, 0.0)),
                thickness=d.cable_thickness_m,
                points=[_point(s.position_m), _point(s.load_m)],
                color=CABLE_TAUT_COLOR if s.taut else CABLE_SLACK_COLOR,
            )
        ],
    )
    load = SceneEntity(
        timestamp=ts,
        frame_id=LOAD_FRAME,
        id="load",
        frame_locked=True,
        spheres=[
            SpherePrimitive(
                pose=_pose((0.0, 0.0, 0.0)),
                size=Vector3(x=d.load_diameter_m, y=d.load_diameter_m, z=d.load_diameter_m),
                color=LOAD_COLOR,
            )
        ],
    )
    entities = [_body_entity(d, ts), cable, load]
    if len(trail) >= 2:
        entities.append(
            SceneEntity(
                timestamp=ts,
                frame_id=WORLD_FRAME,
                id="load_trail",
                lines=[
                    LinePrimitive(
                        type=LinePrimitiveLineType.LineStrip,
                        pose=_pose((0.0, 0.0, 0.0)),
                        thickness=0.006,
                        points=[_point(p) for p in trail],
                        color=TRAIL_COLOR,
                    )
                ],
            )
        )
    return SceneUpdate(entities=entities)


def reference_scene(
    x_m: float, z_m: float, t_ns: int, ground_z_m: float, y_m: float = 0.0
) -> SceneUpdate:
    ts = timestamp(t_ns)
    where = model3_to_world(x_m, y_m, z_m)
    marker = SceneEntity(
        timestamp=ts,
        frame_id=WORLD_FRAME,
        id="reference",
        spheres=[
            SpherePrimitive(
                pose=_pose(where), size=Vector3(x=0.15, y=0.15, z=0.15), color=REFERENCE_COLOR
            )
        ],
        lines=[
            LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=_pose((0.0, 0.0, 0.0)),
                thickness=0.005,
                points=[_point((x_m, y_m, z_m)), _point((x_m, y_m, min(ground_z_m, z_m)))],
                color=REFERENCE_COLOR,
            )
        ],
        texts=[
            TextPrimitive(
                pose=_pose((where[0], where[1], where[2] + 0.15)),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=REFERENCE_COLOR,
                text="reference",
            )
        ],
    )
    return SceneUpdate(entities=[marker])


def _strip(points: Iterable[Vec3], color: Color) -> LinePrimitive:
    return LinePrimitive(
        type=LinePrimitiveLineType.LineStrip,
        pose=_pose((0.0, 0.0, 0.0)),
        thickness=0.02,
        points=[_point(p) for p in points],
        color=color,
    )


def prediction_scene(p: Prediction, t_ns: int) -> SceneUpdate:
    ts = timestamp(t_ns)
    entities = [
        SceneEntity(
            timestamp=ts,
            frame_id=WORLD_FRAME,
            id="predicted_vehicle",
            lines=[_strip(p.vehicle_m, PREDICTED_VEHICLE_COLOR)],
            spheres=[
                SpherePrimitive(
                    pose=_pose(model3_to_world(*v)),
                    size=Vector3(x=0.05, y=0.05, z=0.05),
                    color=PREDICTED_VEHICLE_COLOR,
                )
                for v in p.vehicle_m
            ],
        ),
        SceneEntity(
            timestamp=ts,
            frame_id=WORLD_FRAME,
            id="predicted_load",
            lines=[_strip(p.load_m, PREDICTED_LOAD_COLOR)],
        ),
    ]
    return SceneUpdate(entities=entities)


def log_message(line: LogLine, t_ns: int) -> Log:
    return Log(
        timestamp=timestamp(t_ns),
        level=_LEVELS.get(line.level, LogLevel.Unknown),
        message=line.text,
        name=line.name,
        file="",
        line=0,
    )


@dataclass(frozen=True)
class FoxgloveSchema:
    name: str
    encoding: str
    data: bytes


def schemas() -> dict[str, FoxgloveSchema]:
    """Topic -> the SDK's schema of its message type."""

    def of(cls: type[FrameTransforms] | type[SceneUpdate] | type[Log]) -> FoxgloveSchema:
        s = cls.get_schema()
        return FoxgloveSchema(s.name, s.encoding, bytes(s.data))

    return {
        TF_TOPIC: of(FrameTransforms),
        VEHICLE_TOPIC: of(SceneUpdate),
        REFERENCE_TOPIC: of(SceneUpdate),
        PREDICTION_TOPIC: of(SceneUpdate),
        LOG_TOPIC: of(Log),
    }
