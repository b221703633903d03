"""Scenario definitions: initial state, reference, disturbance profile, metric window.

Scenario files are TOML (see `scenarios/*.toml`); `load_scenario("damping")` finds a packaged
one by name, `load_scenario("my.toml")` reads a file. Angles in files are in degrees
(`phi_deg`), everything else in SI units named in the key.

Planar and 3-D (docs/model.md §5.6). A planar file (the paper's scenarios) describes the x-z
plane: positions and forces in the planar model frame (x North, z up). A file that uses any
3-D key (`Scenario.is_3d`) describes the 3-D model frame (x North, **y West**, z up; NWU):

- positions and velocities are model-frame keys (`y_m`, `vy_m_s`: + = West);
- angles in the horizontal are **compass-style** (from North toward East, as NED yaw):
  `yaw_deg` (the heading to hold), `swing_azimuth_deg` (the bearing of the load from the
  vehicle), `wind_from_deg` (where the wind comes from, as a weather report says it);
- `[trajectory]` (kind "lemniscate") replaces `[[reference]]` with an analytic path.

A planar scenario is the 3-D one restricted to the x-z plane: `initial_state3`,
`reference3` and `disturbance3` give every scenario in 3-D, and the planar fields
(`initial_state`, `reference_at`, `disturbance.at`) give the x-z projection of a 3-D one.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import check_keys, number, read_toml
from .errors import ConfigError
from .frames import bearing_to_model3, compass_to_model_rad
from .layout import FloatArray, state
from .layout3d import (
    P3,
    cable_from_swing,
    exact_to_angles,
    planar_to_exact,
    state3,
)
from .trajectory import TRAJECTORY_KINDS, Lemniscate

SCENARIO_DIR = Path(__file__).with_name("scenarios")

Disturbance3Fn = Callable[[float, FloatArray], FloatArray]
"""(t_s, x_s3) -> D3 forces: the 3-D plant's disturbance input (`plant_sim.physics3d`)."""


@dataclass(frozen=True)
class Waypoint:
    t_s: float
    x_m: float
    z_m: float
    y_m: float = 0.0  # 3-D files only (+ = West)


@dataclass(frozen=True)
class Gust:
    """A 1-cosine gust: amplitude * (1 - cos(2 pi (t - start) / duration)) / 2 over the window.

    Amplitudes: forces on the vehicle (fx, fy, fz) and on the load (flx, fly, flz) [N] in the
    model frame, and the planar torque on the load about the pivot T_phi [N m]."""

    start_s: float
    duration_s: float
    fx_n: float = 0.0
    fz_n: float = 0.0
    tphi_n_m: float = 0.0
    fy_n: float = 0.0
    flx_n: float = 0.0
    fly_n: float = 0.0
    flz_n: float = 0.0

    def shape(self, t_s: float) -> float:
        tau = (t_s - self.start_s) / self.duration_s
        if not 0.0 <= tau <= 1.0:
            return 0.0
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * tau))

    def forces3(self) -> FloatArray:
        return np.array([self.fx_n, self.fy_n, self.fz_n, self.flx_n, self.fly_n, self.flz_n])


@dataclass(frozen=True)
class Disturbance:
    """A steady part plus gusts. The planar fields (fx, fz, T_phi) come first; fy and the load
    forces are 3-D only (a wind direction in the file is resolved into them when loading)."""

    fx_n: float = 0.0
    fz_n: float = 0.0
    tphi_n_m: float = 0.0
    gusts: tuple[Gust, ...] = ()
    fy_n: float = 0.0
    flx_n: float = 0.0
    fly_n: float = 0.0
    flz_n: float = 0.0

    def at(self, t_s: float) -> FloatArray:
        """[Fx, Fz, T_phi] at time t (scenario time, 0 = start of offboard control): the x-z
        projection (fy and the load forces are not in the planar model)."""
        d = np.array([self.fx_n, self.fz_n, self.tphi_n_m])
        for g in self.gusts:
            d += g.shape(t_s) * np.array([g.fx_n, g.fz_n, g.tphi_n_m])
        return d

    def forces3_at(self, t_s: float) -> tuple[FloatArray, float]:
        """The six D3 forces and the planar torque T_phi at time t."""
        f = np.array([self.fx_n, self.fy_n, self.fz_n, self.flx_n, self.fly_n, self.flz_n])
        tphi = self.tphi_n_m
        for g in self.gusts:
            k = g.shape(t_s)
            if k:
                f += k * g.forces3()
                tphi += k * g.tphi_n_m
        return f, tphi

    @property
    def has_torque(self) -> bool:
        """T_phi is not zero at some time (its 3-D force then depends on the cable)."""
        return self.tphi_n_m != 0.0 or any(g.tphi_n_m != 0.0 for g in self.gusts)


@dataclass(frozen=True)
class PlantChange:
    """A change of the plant's own physics at scenario time `t_s` (file: `[[plant_change]]`):
    the load's mass becomes `load_mass_kg` (a payload picked up or dropped). The plant alone
    changes; the controllers keep the parameters they were built with."""

    t_s: float
    load_mass_kg: float


@dataclass(frozen=True)
class MetricWindow:
    start_s: float
    end_s: float


@functools.cache
def _table_i_cable_m() -> float:
    from .params import default_params  # the packaged Table I values (read once)

    return default_params().physics.cable_length_m


def torque_to_load_force(tphi_n_m: float, q: FloatArray, cable_m: float) -> FloatArray:
    """The planar torque T_phi on the load about the pivot (about the East axis, -y, the
    sense in which phi grows) as a load force across the cable: F = (tau x q) / l with
    tau = (0, -T_phi, 0). Its torque l q x F is the part of tau across the cable; in the
    plane y = 0 it is T_phi / l along e_t = (cos phi, 0, sin phi)
    (`layout3d.planar_disturbance_to_3d`)."""
    qv = np.asarray(q, dtype=float)
    qv = qv / np.linalg.norm(qv)
    return np.cross(np.array([0.0, -tphi_n_m, 0.0]), qv) / cable_m


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    initial_state: FloatArray  # planar (x-z projection of a 3-D start)
    waypoints: tuple[Waypoint, ...]
    disturbance: Disturbance
    metric_window: MetricWindow
    source: str = ""
    plant_changes: tuple[PlantChange, ...] = ()
    is_3d: bool = False  # the file used a 3-D key
    yaw_rad: float = 0.0  # heading to hold, model frame (from North toward West)
    trajectory: Lemniscate | None = None
    start3: FloatArray | None = None  # the 3-D start of a 3-D file (S3); None: the planar one

    @property
    def initial_state3(self) -> FloatArray:
        """The exact 3-D start (`layout3d.S3`, model frame NWU); a planar start in y = 0."""
        if self.start3 is not None:
            return np.array(self.start3, dtype=float)
        return planar_to_exact(self.initial_state)

    def reference3(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions (n, 3) [m] and velocities (n, 3) [m/s] of the reference at scenario times
        (0 = start of offboard control), model frame: the trajectory, or the waypoint in force
        (the last one with t_s <= t) held at zero velocity. An `offboard.controller_api`
        TrajectoryFn."""
        t = np.asarray(times_s, dtype=float).reshape(-1)
        if self.trajectory is not None:
            return self.trajectory(t)
        wt = np.array([w.t_s for w in self.waypoints])
        wp = np.array([[w.x_m, w.y_m, w.z_m] for w in self.waypoints])
        idx = np.clip(np.searchsorted(wt, t, side="right") - 1, 0, len(wt) - 1)
        return wp[idx], np.zeros((t.size, 3))

    def reference_at(self, t_s: float) -> tuple[float, float]:
        """The (x, z) reference in force at time t: the last waypoint with t_s <= t (of a
        trajectory: its x and z at t)."""
        if self.trajectory is not None:
            p, _ = self.trajectory(np.array([t_s]))
            return float(p[0, 0]), float(p[0, 2])
        x, z = self.waypoints[0].x_m, self.waypoints[0].z_m
        for w in self.waypoints:
            if w.t_s <= t_s:
                x, z = w.x_m, w.z_m
        return x, z

    def reference_state_at(self, t_s: float) -> FloatArray:
        x, z = self.reference_at(t_s)
        return state(x_m=x, z_m=z)

    def disturbance3(
        self, t_s: float, x_s3: FloatArray, cable_m: float | None = None
    ) -> FloatArray:
        """The D3 forces at time t for the exact 3-D state x (model frame). The planar torque
        T_phi becomes a load force across the cable for the current cable direction
        (`torque_to_load_force`); `cable_m` defaults to Table I's cable (pass the plant's own
        when it differs, or use `disturbance3_fn`)."""
        f, tphi = self.disturbance.forces3_at(t_s)
        if tphi != 0.0:
            length = _table_i_cable_m() if cable_m is None else cable_m
            f[3:6] += torque_to_load_force(tphi, np.asarray(x_s3)[6:9], length)
        return f

    def disturbance3_fn(self, cable_m: float) -> Disturbance3Fn:
        """`disturbance3` bound to a plant's cable length: the 3-D plant's disturbance."""

        def disturbance(t_s: float, x_s3: FloatArray) -> FloatArray:
            return self.disturbance3(t_s, x_s3, cable_m)

        return disturbance

    @property
    def disturbance3_uses_state(self) -> bool:
        """Whether `disturbance3` depends on the state (only through T_phi's direction)."""
        return self.disturbance.has_torque


_PLANAR_INIT_KEYS = {"x_m", "z_m", "vx_m_s", "vz_m_s", "phi_deg", "omega_deg_s"}
_SWING_KEYS = {"swing_deg", "swing_azimuth_deg", "swing_rate_deg_s", "swing_sideways_deg_s"}
_INIT3_KEYS = {"y_m", "vy_m_s"} | _SWING_KEYS
_MOTION_KEYS = {"x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s"}
_FORCE_KEYS = {"fx_n", "fz_n", "tphi_n_m"}
_FORCE3_KEYS = {"fy_n", "flx_n", "fly_n", "flz_n"}
_WIND_KEYS = {"wind_from_deg", "wind_force_n", "wind_load_force_n"}
_GUST_KEYS = {"start_s", "duration_s"} | _FORCE_KEYS | _FORCE3_KEYS | _WIND_KEYS
_TRAJECTORY_KEYS = {"kind", "half_width_m", "period_s", "x_m", "y_m", "z_m", "axis_deg"}
_BIG = 1e6
_FORCE_MAX_N = 1e4
_ANGLE_MAX_DEG = 360.0


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve_scenario_path(name_or_file: str | Path) -> Path:
    p = Path(name_or_file)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = SCENARIO_DIR / f"{name_or_file}.toml"
    if not candidate.exists():
        raise ConfigError(
            f"unknown scenario {str(name_or_file)!r}: give a .toml file or one of "
            f"{', '.join(scenario_names())}"
        )
    return candidate


def load_scenario(name_or_file: str | Path) -> Scenario:
    path = resolve_scenario_path(name_or_file)
    return scenario_from_dict(read_toml(path), str(path))


def _table(where: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
    return value


def _optional(where: str, key: str, table: Mapping[str, Any], lo: float, hi: float) -> float:
    """An optional number (default 0) in [lo, hi]."""
    return float(number(where, key, table.get(key, 0.0), lo, hi))


def _angle(where: str, key: str, table: Mapping[str, Any]) -> float:
    return _optional(where, key, table, -_ANGLE_MAX_DEG, _ANGLE_MAX_DEG)


def _force(where: str, key: str, table: Mapping[str, Any], lo: float = -_FORCE_MAX_N) -> float:
    return _optional(where, key, table, lo, _FORCE_MAX_N)


def _initial_state(
    where: str, init: Mapping[str, Any], trajectory: Lemniscate | None
) -> tuple[FloatArray, FloatArray | None]:
    """(planar start, 3-D start or None for a planar file)."""
    check_keys(where, init, _PLANAR_INIT_KEYS | _INIT3_KEYS, set())
    planar_swing = {"phi_deg", "omega_deg_s"} & set(init)
    if planar_swing and _SWING_KEYS & set(init):
        raise ConfigError(
            f"{where}: give the swing either as the planar phi_deg / omega_deg_s or as the "
            f"3-D {', '.join(sorted(_SWING_KEYS))}, not both"
        )
    if trajectory is not None and _MOTION_KEYS & set(init):
        raise ConfigError(
            f"{where}: {', '.join(sorted(_MOTION_KEYS & set(init)))} not allowed with a "
            "[trajectory]: the vehicle starts on it, with its position and velocity at t = 0"
        )
    v = {k: _optional(where, k, init, -_BIG, _BIG) for k in _MOTION_KEYS}
    phi_deg = _optional(where, "phi_deg", init, -_BIG, _BIG)
    if abs(phi_deg) >= 180.0:
        raise ConfigError(f"{where}.phi_deg = {phi_deg} out of range (-180, 180)")
    omega_deg_s = _optional(where, "omega_deg_s", init, -_BIG, _BIG)
    if trajectory is not None:
        p0, v0 = trajectory(np.zeros(1))
        v.update(zip(("x_m", "y_m", "z_m"), p0[0].tolist(), strict=True))
        v.update(zip(("vx_m_s", "vy_m_s", "vz_m_s"), v0[0].tolist(), strict=True))
    planar = state(v["x_m"], v["z_m"], v["vx_m_s"], v["vz_m_s"],
                   math.radians(phi_deg), math.radians(omega_deg_s))  # fmt: skip
    if not (_INIT3_KEYS & set(init)) and trajectory is None:
        return planar, None
    if _SWING_KEYS & set(init):
        beta = math.radians(_optional(where, "swing_deg", init, 0.0, 179.0))
        psi = compass_to_model_rad(_angle(where, "swing_azimuth_deg", init))
        rate = math.radians(_optional(where, "swing_rate_deg_s", init, -_BIG, _BIG))
        sideways = math.radians(_optional(where, "swing_sideways_deg_s", init, -_BIG, _BIG))
        q = cable_from_swing(beta, psi)
        e_swing = np.array([math.cos(beta) * math.cos(psi), math.cos(beta) * math.sin(psi),
                            math.sin(beta)])  # fmt: skip
        e_clockwise = np.array([math.sin(psi), -math.cos(psi), 0.0])  # compass bearing grows
        qdot = rate * e_swing + sideways * e_clockwise
    else:
        phi, om = math.radians(phi_deg), math.radians(omega_deg_s)
        q = np.array([math.sin(phi), 0.0, -math.cos(phi)])
        qdot = om * np.array([math.cos(phi), 0.0, math.sin(phi)])
    x3 = state3((v["x_m"], v["y_m"], v["z_m"]), (v["vx_m_s"], v["vy_m_s"], v["vz_m_s"]), q, qdot)
    p = exact_to_angles(x3)  # the x-z projection, for the planar fields
    planar = state(p[P3.X], p[P3.Z], p[P3.VX], p[P3.VZ], p[P3.PHI_X], p[P3.OMEGA_X])
    return planar, x3


def _trajectory(where: str, tr: Mapping[str, Any]) -> Lemniscate:
    check_keys(where, tr, _TRAJECTORY_KEYS, {"kind", "half_width_m", "period_s"})
    if tr["kind"] not in TRAJECTORY_KINDS:
        raise ConfigError(
            f"{where}.kind = {tr['kind']!r}: unknown; choose one of {', '.join(TRAJECTORY_KINDS)}"
        )
    centre = tuple(_optional(where, k, tr, -_BIG, _BIG) for k in ("x_m", "y_m", "z_m"))
    return Lemniscate(
        half_width_m=float(number(where, "half_width_m", tr["half_width_m"], 1e-3, 1e4)),
        period_s=float(number(where, "period_s", tr["period_s"], 0.1, 1e5)),
        centre_m=(centre[0], centre[1], centre[2]),
        axis_rad=compass_to_model_rad(_angle(where, "axis_deg", tr)),
    )


def _forces(
    where: str, table: Mapping[str, Any], wind_from_default: float | None
) -> dict[str, float]:
    """The force fields of a [disturbance] or gust table, its wind resolved into fx, fy (on
    the vehicle) and flx, fly (on the load): the wind pushes toward where it blows to."""
    f = {k: _force(where, k, table) for k in _FORCE_KEYS | _FORCE3_KEYS}
    body = _force(where, "wind_force_n", table, 0.0)
    load = _force(where, "wind_load_force_n", table, 0.0)
    if "wind_from_deg" in table:
        wind_from: float | None = _angle(where, "wind_from_deg", table)
    else:
        wind_from = wind_from_default
    if body or load:
        if wind_from is None:
            raise ConfigError(f"{where}: wind_force_n / wind_load_force_n need wind_from_deg")
        to = bearing_to_model3(wind_from + 180.0)
        f["fx_n"] += body * to[0]
        f["fy_n"] += body * to[1]
        f["flx_n"] += load * to[0]
        f["fly_n"] += load * to[1]
    return f


def _uses_3d_keys(data: Mapping[str, Any]) -> bool:
    if {"yaw_deg", "trajectory"} & set(data):
        return True
    init = data.get("initial_state", {})
    if isinstance(init, Mapping) and _INIT3_KEYS & set(init):
        return True
    ref = data.get("reference", [])
    if isinstance(ref, list) and any(isinstance(w, Mapping) and "y_m" in w for w in ref):
        return True
    dist = data.get("disturbance", {})
    if not isinstance(dist, Mapping):
        return False
    tables = [dist, *[g for g in dist.get("gust", []) if isinstance(g, Mapping)]]
    return any((_FORCE3_KEYS | _WIND_KEYS) & set(t) for t in tables)


def _waypoints(where: str, ref: Any) -> tuple[Waypoint, ...]:
    if not isinstance(ref, list) or not ref:
        raise ConfigError(f"{where}.reference: expected a non-empty [[reference]] array")
    wps = []
    for i, w in enumerate(ref):
        wh = f"{where}.reference[{i}]"
        check_keys(wh, _table(wh, w), {"t_s", "x_m", "y_m", "z_m"}, {"t_s", "x_m", "z_m"})
        wps.append(
            Waypoint(
                number(wh, "t_s", w["t_s"], 0.0, _BIG),
                number(wh, "x_m", w["x_m"], -_BIG, _BIG),
                number(wh, "z_m", w["z_m"], -_BIG, _BIG),
                number(wh, "y_m", w.get("y_m", 0.0), -_BIG, _BIG),
            )
        )
    if wps[0].t_s != 0.0:
        raise ConfigError(f"{where}.reference[0].t_s must be 0 (the reference at the start)")
    if any(b.t_s <= a.t_s for a, b in itertools.pairwise(wps)):
        raise ConfigError(f"{where}.reference: t_s must increase strictly")
    return tuple(wps)


def _disturbance(where: str, dist: Mapping[str, Any]) -> Disturbance:
    check_keys(where, dist, _FORCE_KEYS | _FORCE3_KEYS | _WIND_KEYS | {"gust"}, set())
    steady = _forces(where, dist, None)
    wind_from = _angle(where, "wind_from_deg", dist) if "wind_from_deg" in dist else None
    gusts_in = dist.get("gust", [])
    if not isinstance(gusts_in, list):
        raise ConfigError(f"{where}.gust: expected an array of [[disturbance.gust]] tables")
    gusts = []
    for i, g in enumerate(gusts_in):
        gw = f"{where}.gust[{i}]"
        check_keys(gw, _table(gw, g), _GUST_KEYS, {"start_s", "duration_s"})
        gusts.append(
            Gust(
                start_s=number(gw, "start_s", g["start_s"], 0.0, _BIG),
                duration_s=number(gw, "duration_s", g["duration_s"], 1e-3, _BIG),
                **_forces(gw, g, wind_from),
            )
        )
    return Disturbance(gusts=tuple(gusts), **steady)


def scenario_from_dict(data: dict[str, Any], where: str = "<dict>") -> Scenario:
    top = {
        "name",
        "description",
        "duration_s",
        "yaw_deg",
        "initial_state",
        "reference",
        "trajectory",
        "disturbance",
        "metrics",
        "plant_change",
    }
    check_keys(where, data, top, {"name", "duration_s"})
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}.name: expected a non-empty string")
    duration = number(where, "duration_s", data["duration_s"], 0.01, 1e5)

    trajectory = None
    if "trajectory" in data:
        if "reference" in data:
            raise ConfigError(f"{where}: give either [[reference]] waypoints or a [trajectory]")
        tw = f"{where}[trajectory]"
        trajectory = _trajectory(tw, _table(tw, data["trajectory"]))
    elif "reference" not in data:
        raise ConfigError(f"{where}: missing required key(s) reference (or a [trajectory])")
    iw = f"{where}[initial_state]"
    x0, x0_3 = _initial_state(iw, _table(iw, data.get("initial_state", {})), trajectory)
    if trajectory is not None:
        p0, _ = trajectory(np.zeros(1))
        wps: tuple[Waypoint, ...] = (
            Waypoint(0.0, float(p0[0, 0]), float(p0[0, 2]), float(p0[0, 1])),
        )
    else:
        wps = _waypoints(where, data["reference"])
    dw = f"{where}[disturbance]"
    disturbance = _disturbance(dw, _table(dw, data.get("disturbance", {})))

    mw = f"{where}[metrics]"
    met = _table(mw, data.get("metrics", {}))
    check_keys(mw, met, {"start_s", "end_s"}, set())
    window = MetricWindow(
        number(mw, "start_s", met.get("start_s", 0.0), 0.0, _BIG),
        number(mw, "end_s", met.get("end_s", 6.0), 0.0, _BIG),
    )
    if window.end_s <= window.start_s:
        raise ConfigError(f"{mw}: end_s must be after start_s")
    changes = []
    for i, c in enumerate(data.get("plant_change", [])):
        cw = f"{where}.plant_change[{i}]"
        check_keys(cw, c, {"t_s", "load_mass_kg"}, {"t_s", "load_mass_kg"})
        changes.append(
            PlantChange(
                number(cw, "t_s", c["t_s"], 0.0, _BIG),
                number(cw, "load_mass_kg", c["load_mass_kg"], 0.0, 1000.0),
            )
        )
    if any(b.t_s <= a.t_s for a, b in itertools.pairwise(changes)):
        raise ConfigError(f"{where}.plant_change: t_s must increase strictly")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"{where}.description: expected a string")
    is_3d = _uses_3d_keys(data)
    return Scenario(
        name=name,
        description=desc,
        duration_s=duration,
        initial_state=x0,
        waypoints=wps,
        disturbance=disturbance,
        metric_window=window,
        source=where,
        plant_changes=tuple(changes),
        is_3d=is_3d,
        yaw_rad=compass_to_model_rad(_angle(where, "yaw_deg", data)),
        trajectory=trajectory,
        start3=x0_3 if is_3d else None,
    )
