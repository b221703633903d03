"""What a flight log gives the 3-D scene: vehicle and load samples, the reference, the NMPC's
predicted paths and the processes' events, each with its log time and (where known) the
vehicle's boot time, the simulation clock.

- A plant log (`/sim/truth`): the true vehicle and load, in the plant's local frame (the
  autopilot's local origin). The reference comes from the attached scenario, moved to where the
  vehicle was at the first engagement (the offboard takes the vehicle to be at the scenario's
  initial position then). `with_offboard()` adds an offboard log's predicted paths, moved the
  same way (both logs stamp with the plant's boot clock).
- An offboard log (`/offboard/diagnostics`): the offboard's state estimate, reference and
  predictions, in its mission frame (the vehicle at the scenario's initial position at
  engagement).
The cable length and arm length come from the attached `params.toml` (packaged defaults, with
a warning, if the log has none).

3-D logs: a 3-D plant's truth records (`y_m`, `roll_rad`, `yaw_rad`, `load_y_m`) and a 3-D
controller's diagnostics (`state3`, `roll_meas_rad`, `yaw_cmd_rad`; predictions of 10 numbers
a node in the heading frame) give the samples their y, roll, yaw and the load's y; a planar
log leaves them 0, so the scene stays the x-z plane's.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slung_load_model import ConfigError, Params, Scenario, default_params, load_scenario
from slung_load_model.frames import Vec3, load_on_line, rotate_about_z
from slung_load_model.layout3d import cable_direction
from slung_load_model.params import params_from_dict
from slung_load_model.scenario import scenario_from_dict

from ..errors import FlightLogError
from ..flight_log import FlightLog
from .geometry import Drawing

TRUTH_TOPIC = "/sim/truth"
SIM_EVENTS_TOPIC = "/sim/events"
DIAGNOSTICS_TOPIC = "/offboard/diagnostics"
OFFBOARD_EVENTS_TOPIC = "/offboard/events"
PARAMS_ATTACHMENT = "params.toml"
PLANT_SCENARIO_ATTACHMENT = "scenario.toml"


Shift = Callable[[float, float], tuple[float, float]]


@dataclass(frozen=True)
class Stamp:
    wall_ns: int  # the record's log time
    boot_s: float | None  # the vehicle's boot clock (simulation clock), if the record has it


@dataclass(frozen=True)
class VehicleSample:
    stamp: Stamp
    x_m: float
    z_m: float
    theta_rad: float
    phi_rad: float
    load_xz_m: tuple[float, float]
    taut: bool = True
    y_m: float = 0.0  # 3-D (0 in a planar log): West, roll, model yaw, the load's y
    roll_rad: float = 0.0
    yaw_rad: float = 0.0
    load_y_m: float = 0.0

    @property
    def position_m(self) -> Vec3:
        return (self.x_m, self.y_m, self.z_m)

    @property
    def load_m(self) -> Vec3:
        return (self.load_xz_m[0], self.load_y_m, self.load_xz_m[1])


@dataclass(frozen=True)
class Prediction:
    stamp: Stamp
    vehicle_xz_m: list[tuple[float, float]]  # the x-z projection (the side view)
    load_xz_m: list[tuple[float, float]]
    vehicle_m: list[Vec3] = field(default_factory=list)  # in 3-D (y = 0 from a planar log)
    load_m: list[Vec3] = field(default_factory=list)


@dataclass(frozen=True)
class ReferenceSample:
    stamp: Stamp
    x_m: float
    z_m: float
    y_m: float = 0.0


@dataclass(frozen=True)
class LogLine:
    stamp: Stamp
    level: int  # foxglove.Log level: 1 debug, 2 info, 3 warning, 4 error, 5 fatal
    name: str  # who said it: plant_sim / offboard / autopilot
    text: str


@dataclass
class SceneInputs:
    drawing: Drawing
    frame: str  # what `world` is, in words
    vehicle: list[VehicleSample] = field(default_factory=list)
    references: list[ReferenceSample] = field(default_factory=list)
    predictions: list[Prediction] = field(default_factory=list)
    log_lines: list[LogLine] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    mission_shift: Shift | None = None  # offboard mission frame -> this frame (plant logs)
    mission_shift_y_m: float = 0.0  # and along y (3-D)


def _num(record: dict[str, Any], key: str) -> float | None:
    v = record.get(key)
    return float(v) if isinstance(v, int | float) else None


def log_params(log: FlightLog, warnings: list[str]) -> Params:
    data = log.attachments.get(PARAMS_ATTACHMENT)
    if data is None:
        warnings.append(
            f"{log.path}: no {PARAMS_ATTACHMENT} attached; drawing with the packaged parameters"
        )
        return default_params()
    try:
        return params_from_dict(tomllib.loads(data.decode()), f"{log.path}:{PARAMS_ATTACHMENT}")
    except (ConfigError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise FlightLogError(
            f"{log.path}: attached {PARAMS_ATTACHMENT} is unusable: {exc}"
        ) from exc


def _attached_scenario(log: FlightLog, name: str | None) -> Scenario | None:
    """The scenario attached to the log (the plant's `scenario.toml`, the offboard's
    `<name>.toml`), else the packaged scenario `name`."""
    for att_name, data in log.attachments.items():
        if not att_name.endswith(".toml") or att_name == PARAMS_ATTACHMENT:
            continue
        try:
            sc = scenario_from_dict(tomllib.loads(data.decode()), f"{log.path}:{att_name}")
        except (ConfigError, tomllib.TOMLDecodeError, UnicodeDecodeError):
            continue
        if name is None or sc.name == name:
            return sc
    if name is not None:
        try:
            return load_scenario(name)
        except ConfigError:
            return None
    return None


def _events(log: FlightLog, topic: str, name: str) -> list[LogLine]:
    out = []
    for m in log.messages([topic]):
        r = m.json()
        severity = r.get("severity")
        level = _syslog_to_log_level(severity) if isinstance(severity, int) else 2
        text = str(r.get("text", ""))
        who = "autopilot" if r.get("source") in ("text", "event") else name
        kind = r.get("kind")
        if isinstance(kind, str) and kind not in ("notice",):
            text = f"{kind}: {text}"
        boot_ms = r.get("boot_ms")
        boot_s = boot_ms / 1000.0 if isinstance(boot_ms, int) else None
        out.append(LogLine(Stamp(m.log_time_ns, boot_s), level, who, text))
    return out


def _syslog_to_log_level(severity: int) -> int:
    if severity <= 2:
        return 5
    return {3: 4, 4: 3, 5: 2, 6: 2}.get(severity, 1)


def _first_engagement_t_s(log: FlightLog) -> float | None:
    for m in log.messages([SIM_EVENTS_TOPIC]):
        r = m.json()
        if r.get("kind") == "engaged":
            return _num(r, "t_s")
    return None


def plant_inputs(log: FlightLog) -> SceneInputs:
    warnings: list[str] = []
    drawing = Drawing.of(log_params(log, warnings))
    inputs = SceneInputs(drawing, "the plant's local frame (the autopilot's local origin)")
    inputs.warnings.extend(warnings)
    t0 = _first_engagement_t_s(log)
    pos0: tuple[float, float] | None = None
    for m in log.messages([TRUTH_TOPIC]):
        r = m.json()
        x, z, theta, phi = (_num(r, k) for k in ("x_m", "z_m", "theta_rad", "phi_rad"))
        if x is None or z is None or theta is None or phi is None:
            continue
        lx, lz = _num(r, "load_x_m"), _num(r, "load_z_m")
        load = (lx, lz) if lx is not None and lz is not None else None
        t = _num(r, "t_s")
        sample = VehicleSample(
            stamp=Stamp(m.log_time_ns, _num(r, "boot_s")),
            x_m=x,
            z_m=z,
            theta_rad=theta,
            phi_rad=phi,
            load_xz_m=load or load_on_line(x, z, phi, drawing.cable_m),
            taut=r.get("contact", "taut") == "taut",
            y_m=_num(r, "y_m") or 0.0,
            roll_rad=_num(r, "roll_rad") or 0.0,
            yaw_rad=_num(r, "yaw_rad") or 0.0,
            load_y_m=_num(r, "load_y_m") or 0.0,
        )
        inputs.vehicle.append(sample)
        if pos0 is None and t0 is not None and t is not None and t >= t0 - 1e-9:
            pos0 = (x, z)
            inputs.mission_shift_y_m = sample.y_m
    scenario = _attached_scenario(log, None)
    if scenario is not None and t0 is not None and pos0 is not None:
        inputs.mission_shift = _mission_to_local(scenario, pos0)
        inputs.mission_shift_y_m -= float(scenario.initial_state3[1])
        inputs.references = _plant_references(
            log, scenario, t0, inputs.mission_shift, inputs.mission_shift_y_m
        )
        inputs.frame += f"; the reference of scenario {scenario.name} moved to the engagement point"
    elif scenario is None:
        inputs.warnings.append(f"{log.path}: no scenario attached; no reference drawn")
    inputs.log_lines = _events(log, SIM_EVENTS_TOPIC, "plant_sim")
    return inputs


def _mission_to_local(scenario: Scenario, pos0: tuple[float, float]) -> Shift:
    sx, sz = float(scenario.initial_state[0]), float(scenario.initial_state[1])

    def shift(x: float, z: float) -> tuple[float, float]:
        return x - sx + pos0[0], z - sz + pos0[1]

    return shift


def _plant_references(
    log: FlightLog, scenario: Scenario, t0: float, shift: Shift, shift_y_m: float = 0.0
) -> list[ReferenceSample]:
    out = []
    for m in log.messages([TRUTH_TOPIC]):
        r = m.json()
        t = _num(r, "t_s")
        if t is None or t < t0 - 1e-9:
            continue
        x, z = shift(*scenario.reference_at(t - t0))
        y = _reference_y(scenario, t - t0) + shift_y_m
        out.append(ReferenceSample(Stamp(m.log_time_ns, _num(r, "boot_s")), x, z, y))
    return out


def _reference_y(scenario: Scenario, t_s: float) -> float:
    """The reference's y (West) at scenario time t: 0 for a planar scenario."""
    if not scenario.is_3d:
        return 0.0
    p, _ = scenario.reference3(np.array([t_s]))
    return float(p[0, 1])


def _offboard_reference(log: FlightLog) -> Callable[[float], tuple[float, float, float]] | None:
    """(x, z, y) of the mission's reference at scenario time t."""
    record = log.metadata.get("mission", {})
    if record.get("kind") == "reference":
        try:
            fixed = (float(record["x_m"]), float(record["z_m"]), 0.0)
        except (KeyError, ValueError):
            return None
        return lambda t: fixed
    if record.get("kind") == "scenario":
        sc = _attached_scenario(log, record.get("scenario"))
        if sc is None:
            return None
        scenario = sc

        def at(t: float) -> tuple[float, float, float]:
            x, z = scenario.reference_at(t)
            return x, z, _reference_y(scenario, t)

        return at
    return None


def _predicted_node(row: list[Any], yaw_rad: float, cable_m: float) -> tuple[Vec3, Vec3] | None:
    """(vehicle, load) positions of one predicted node, model frame: a planar row [x, z, vx,
    vz, phi, omega, ...] or a 3-D one (`P3`, 10 numbers, in the heading frame: turned back by
    the held yaw)."""
    if not isinstance(row, list) or len(row) < 5 or any(v is None for v in row[:5]):
        return None
    if len(row) == 10:
        if any(v is None for v in row):
            return None
        p = rotate_about_z([float(v) for v in row[0:3]], yaw_rad)
        q = rotate_about_z(cable_direction(float(row[6]), float(row[7])).tolist(), yaw_rad)
        return p, (p[0] + cable_m * q[0], p[1] + cable_m * q[1], p[2] + cable_m * q[2])
    x, z, phi = float(row[0]), float(row[1]), float(row[4])
    lx, lz = load_on_line(x, z, phi, cable_m)
    return (x, 0.0, z), (lx, 0.0, lz)


def _predictions(
    log: FlightLog, drawing: Drawing, shift: Shift | None, shift_y_m: float = 0.0
) -> list[Prediction]:
    out = []
    for m in log.messages([DIAGNOSTICS_TOPIC]):
        r = m.json()
        rows = r.get("predicted_states")
        if not r.get("solved") or not isinstance(rows, list) or not rows:
            continue
        yaw = _num(r, "yaw_cmd_rad") or 0.0
        vehicle: list[Vec3] = []
        load: list[Vec3] = []
        for row in rows:
            node = _predicted_node(row, yaw, drawing.cable_m)
            if node is None:
                continue
            (x, y, z), (lx, ly, lz) = node
            if shift is not None:
                (x, z), (lx, lz) = shift(x, z), shift(lx, lz)
                y, ly = y + shift_y_m, ly + shift_y_m
            vehicle.append((x, y, z))
            load.append((lx, ly, lz))
        stamp_ms = r.get("stamp_ms")
        boot_s = stamp_ms / 1000.0 if isinstance(stamp_ms, int) else None
        out.append(
            Prediction(
                Stamp(m.log_time_ns, boot_s),
                [(v[0], v[2]) for v in vehicle],
                [(v[0], v[2]) for v in load],
                vehicle,
                load,
            )
        )
    return out


def offboard_inputs(log: FlightLog) -> SceneInputs:
    warnings: list[str] = []
    drawing = Drawing.of(log_params(log, warnings))
    inputs = SceneInputs(drawing, "the offboard's mission frame (the vehicle at the scenario's "
                         "initial position at engagement)")  # fmt: skip
    inputs.warnings.extend(warnings)
    reference = _offboard_reference(log)
    if reference is None:
        inputs.warnings.append(f"{log.path}: no usable mission record; no reference drawn")
    for m in log.messages([DIAGNOSTICS_TOPIC]):
        r = m.json()
        st = r.get("state")
        theta = _num(r, "theta_meas_rad")
        if not isinstance(st, list) or len(st) < 6 or any(v is None for v in st[:6]):
            continue
        x, z, phi = float(st[0]), float(st[1]), float(st[4])
        stamp_ms = r.get("stamp_ms")
        stamp = Stamp(m.log_time_ns, stamp_ms / 1000.0 if isinstance(stamp_ms, int) else None)
        sample = VehicleSample(
            stamp=stamp,
            x_m=x,
            z_m=z,
            theta_rad=theta if theta is not None else 0.0,
            phi_rad=phi,
            load_xz_m=load_on_line(x, z, phi, drawing.cable_m),
        )
        st3 = r.get("state3")
        if isinstance(st3, list) and len(st3) == 12 and all(v is not None for v in st3):
            p, q = [float(v) for v in st3[0:3]], [float(v) for v in st3[6:9]]
            n = math.sqrt(sum(c * c for c in q)) or 1.0
            load3 = [p[i] + drawing.cable_m * q[i] / n for i in range(3)]
            sample = dataclasses.replace(
                sample,
                load_xz_m=(load3[0], load3[2]),
                y_m=p[1],
                roll_rad=_num(r, "roll_meas_rad") or 0.0,
                yaw_rad=_num(r, "yaw_cmd_rad") or 0.0,
                load_y_m=load3[1],
            )
        inputs.vehicle.append(sample)
        t = _num(r, "t_s")
        if reference is not None and t is not None:
            rx, rz, ry = reference(t)
            inputs.references.append(ReferenceSample(stamp, rx, rz, ry))
    inputs.predictions = _predictions(log, drawing, None)
    inputs.log_lines = _events(log, OFFBOARD_EVENTS_TOPIC, "offboard")
    return inputs


def with_offboard(inputs: SceneInputs, offboard_log: FlightLog) -> None:
    """Add an offboard log's predicted paths and events to a plant log's scene, the paths moved
    from the mission frame to the plant's local frame. Both logs stamp with the plant's boot
    clock (and, on one machine, the same wall clock), so their times line up."""
    if inputs.mission_shift is None:
        raise FlightLogError(
            f"the plant log has no scenario attachment or engagement: cannot place the "
            f"predictions of {offboard_log.path} in its frame"
        )
    inputs.predictions = _predictions(
        offboard_log, inputs.drawing, inputs.mission_shift, inputs.mission_shift_y_m
    )
    inputs.log_lines += _events(offboard_log, OFFBOARD_EVENTS_TOPIC, "offboard")
    inputs.frame += f"; predictions from {offboard_log.path.name}"


def scene_inputs(log: FlightLog) -> SceneInputs:
    """Everything the scene draws, from a plant or an offboard log."""
    if log.counts.get(TRUTH_TOPIC):
        return plant_inputs(log)
    if log.counts.get(DIAGNOSTICS_TOPIC):
        return offboard_inputs(log)
    raise FlightLogError(
        f"{log.path}: neither {TRUTH_TOPIC} (a plant log) nor {DIAGNOSTICS_TOPIC} (an offboard "
        "log): nothing to draw in 3-D"
    )
