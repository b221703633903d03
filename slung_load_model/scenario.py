"""Scenario definitions: initial state, reference schedule, disturbance profile, metric window.

Scenario files are TOML (see `scenarios/*.toml`); `load_scenario("damping")` finds a packaged
one by name, `load_scenario("my.toml")` reads a file. Angles in files are in degrees
(`phi_deg`), everything else in SI units named in the key.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import check_keys, number, read_toml
from .errors import ConfigError
from .layout import FloatArray, state

SCENARIO_DIR = Path(__file__).with_name("scenarios")


@dataclass(frozen=True)
class Waypoint:
    t_s: float
    x_m: float
    z_m: float


@dataclass(frozen=True)
class Gust:
    """A 1-cosine gust: amplitude * (1 - cos(2 pi (t - start) / duration)) / 2 over the window."""

    start_s: float
    duration_s: float
    fx_n: float
    fz_n: float
    tphi_n_m: float

    def shape(self, t_s: float) -> float:
        tau = (t_s - self.start_s) / self.duration_s
        if not 0.0 <= tau <= 1.0:
            return 0.0
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * tau))


@dataclass(frozen=True)
class Disturbance:
    fx_n: float = 0.0
    fz_n: float = 0.0
    tphi_n_m: float = 0.0
    gusts: tuple[Gust, ...] = ()

    def at(self, t_s: float) -> FloatArray:
        """[Fx, Fz, T_phi] at time t (scenario time, 0 = start of offboard control)."""
        d = np.array([self.fx_n, self.fz_n, self.tphi_n_m])
        for g in self.gusts:
            d += g.shape(t_s) * np.array([g.fx_n, g.fz_n, g.tphi_n_m])
        return d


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


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    initial_state: FloatArray
    waypoints: tuple[Waypoint, ...]
    disturbance: Disturbance
    metric_window: MetricWindow
    source: str = ""
    plant_changes: tuple[PlantChange, ...] = ()

    def reference_at(self, t_s: float) -> tuple[float, float]:
        """The (x, z) reference in force at time t: the last waypoint with t_s <= t."""
        x, z = self.waypoints[0].x_m, self.waypoints[0].z_m
        for w in self.waypoints:
            if w.t_s <= t_s:
                x, z = w.x_m, w.z_m
        return x, z

    def reference_state_at(self, t_s: float) -> FloatArray:
        x, z = self.reference_at(t_s)
        return state(x_m=x, z_m=z)


_INIT_KEYS = {"x_m", "z_m", "vx_m_s", "vz_m_s", "phi_deg", "omega_deg_s"}
_GUST_KEYS = {"start_s", "duration_s", "fx_n", "fz_n", "tphi_n_m"}
_BIG = 1e6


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


def scenario_from_dict(data: dict[str, Any], where: str = "<dict>") -> Scenario:
    top = {
        "name",
        "description",
        "duration_s",
        "initial_state",
        "reference",
        "disturbance",
        "metrics",
        "plant_change",
    }
    check_keys(where, data, top, {"name", "duration_s", "reference"})
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}.name: expected a non-empty string")
    duration = number(where, "duration_s", data["duration_s"], 0.01, 1e5)

    init = data.get("initial_state", {})
    check_keys(f"{where}[initial_state]", init, _INIT_KEYS, set())
    iv = {
        k: number(f"{where}[initial_state]", k, init.get(k, 0.0), -_BIG, _BIG) for k in _INIT_KEYS
    }
    if abs(iv["phi_deg"]) >= 180.0:
        raise ConfigError(
            f"{where}[initial_state].phi_deg = {iv['phi_deg']} out of range (-180, 180)"
        )
    x0 = state(
        iv["x_m"],
        iv["z_m"],
        iv["vx_m_s"],
        iv["vz_m_s"],
        math.radians(iv["phi_deg"]),
        math.radians(iv["omega_deg_s"]),
    )

    ref = data["reference"]
    if not isinstance(ref, list) or not ref:
        raise ConfigError(f"{where}.reference: expected a non-empty [[reference]] array")
    wps = []
    for i, w in enumerate(ref):
        wh = f"{where}.reference[{i}]"
        check_keys(wh, w, {"t_s", "x_m", "z_m"}, {"t_s", "x_m", "z_m"})
        wps.append(
            Waypoint(
                number(wh, "t_s", w["t_s"], 0.0, _BIG),
                number(wh, "x_m", w["x_m"], -_BIG, _BIG),
                number(wh, "z_m", w["z_m"], -_BIG, _BIG),
            )
        )
    if wps[0].t_s != 0.0:
        raise ConfigError(f"{where}.reference[0].t_s must be 0 (the reference at the start)")
    if any(b.t_s <= a.t_s for a, b in itertools.pairwise(wps)):
        raise ConfigError(f"{where}.reference: t_s must increase strictly")

    dist = data.get("disturbance", {})
    dw = f"{where}[disturbance]"
    check_keys(dw, dist, {"fx_n", "fz_n", "tphi_n_m", "gust"}, set())
    gusts = []
    for i, g in enumerate(dist.get("gust", [])):
        gw = f"{dw}.gust[{i}]"
        check_keys(gw, g, _GUST_KEYS, _GUST_KEYS)
        gusts.append(
            Gust(
                number(gw, "start_s", g["start_s"], 0.0, _BIG),
                number(gw, "duration_s", g["duration_s"], 1e-3, _BIG),
                number(gw, "fx_n", g["fx_n"], -1e4, 1e4),
                number(gw, "fz_n", g["fz_n"], -1e4, 1e4),
                number(gw, "tphi_n_m", g["tphi_n_m"], -1e4, 1e4),
            )
        )
    disturbance = Disturbance(
        fx_n=number(dw, "fx_n", dist.get("fx_n", 0.0), -1e4, 1e4),
        fz_n=number(dw, "fz_n", dist.get("fz_n", 0.0), -1e4, 1e4),
        tphi_n_m=number(dw, "tphi_n_m", dist.get("tphi_n_m", 0.0), -1e4, 1e4),
        gusts=tuple(gusts),
    )

    met = data.get("metrics", {})
    mw = f"{where}[metrics]"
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
    return Scenario(
        name=name,
        description=desc,
        duration_s=duration,
        initial_state=x0,
        waypoints=tuple(wps),
        disturbance=disturbance,
        metric_window=window,
        source=where,
        plant_changes=tuple(changes),
    )
