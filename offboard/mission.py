"""What the vehicle is asked to do: a scenario's reference schedule, or one fixed point.

Positions are in the model frame anchored at engagement: the vehicle is taken to be at the
scenario's initial position (or at 0, 0 for `--reference`) when offboard control begins, so a
real vehicle is never sent to the autopilot's local origin by accident, and a simulated run
starting at the scenario's initial state sees the same numbers as the in-process simulator.

In 3-D (model frame x North, y West, z up) the same holds for (x, y, z): `start_xyz_m`,
`reference3` (the scenario's positions and velocities at scenario times; a fixed point: held,
zero velocity) and `yaw_rad`, the heading to hold (model yaw, from North toward West).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slung_load_model import FloatArray, Params, Scenario, hover_input, load_scenario, state
from slung_load_model.scenario import MetricWindow

from .controller_api import Reference, Reference3d
from .errors import ConfigurationError
from .heading_frame import heading_reference, scenario_reference

DEFAULT_WINDOW = MetricWindow(0.0, 6.0)


@dataclass(frozen=True)
class Mission:
    name: str
    params: Params
    scenario: Scenario | None = None
    fixed_xz_m: tuple[float, float] | None = None

    @staticmethod
    def from_scenario(name_or_file: str, params: Params) -> Mission:
        sc = load_scenario(name_or_file)
        return Mission(name=sc.name, params=params, scenario=sc)

    @staticmethod
    def fixed(x_m: float, z_m: float, params: Params) -> Mission:
        return Mission(name=f"reference {x_m:g},{z_m:g}", params=params, fixed_xz_m=(x_m, z_m))

    def to_metadata(self) -> dict[str, str]:
        """The mission as a structured flight-log metadata record (all values strings)."""
        if self.scenario is not None:
            return {"kind": "scenario", "scenario": self.scenario.name}
        assert self.fixed_xz_m is not None
        x_m, z_m = self.fixed_xz_m
        return {"kind": "reference", "x_m": repr(x_m), "z_m": repr(z_m)}

    @staticmethod
    def from_metadata(record: dict[str, str], params: Params) -> Mission:
        """The mission `to_metadata()` wrote; ValueError naming what is missing or malformed."""
        kind = record.get("kind")
        if kind == "scenario" and record.get("scenario"):
            return Mission.from_scenario(record["scenario"], params)
        if kind == "reference":
            try:
                return Mission.fixed(float(record["x_m"]), float(record["z_m"]), params)
            except (KeyError, ValueError):
                raise ConfigurationError(
                    f"mission record {record} lacks numeric x_m and z_m"
                ) from None
        raise ConfigurationError(f"mission record {record} has no kind 'scenario' or 'reference'")

    @property
    def duration_s(self) -> float | None:
        return self.scenario.duration_s if self.scenario is not None else None

    @property
    def window(self) -> MetricWindow:
        return self.scenario.metric_window if self.scenario is not None else DEFAULT_WINDOW

    @property
    def start_xz_m(self) -> tuple[float, float]:
        """Where the vehicle is taken to be at engagement (model frame)."""
        if self.scenario is None:
            return 0.0, 0.0
        x0 = self.scenario.initial_state
        return float(x0[0]), float(x0[1])

    def reference_xz_m(self, t_s: float) -> tuple[float, float]:
        if self.scenario is not None:
            return self.scenario.reference_at(t_s)
        assert self.fixed_xz_m is not None
        return self.fixed_xz_m

    @property
    def is_3d(self) -> bool:
        """The scenario uses 3-D keys (a planar controller cannot fly it)."""
        return self.scenario is not None and bool(self.scenario.is_3d)

    @property
    def yaw_rad(self) -> float:
        return float(self.scenario.yaw_rad) if self.scenario is not None else 0.0

    @property
    def start_xyz_m(self) -> tuple[float, float, float]:
        """Where the vehicle is taken to be at engagement, 3-D model frame."""
        if self.scenario is None:
            return 0.0, 0.0, 0.0
        x0 = self.scenario.initial_state3
        return float(x0[0]), float(x0[1]), float(x0[2])

    def reference3(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions (n, 3) [m] and velocities (n, 3) [m/s] at scenario times, model frame."""
        if self.scenario is not None:
            return self.scenario.reference3(np.asarray(times_s, dtype=float))
        assert self.fixed_xz_m is not None
        t = np.asarray(times_s, dtype=float).reshape(-1)
        x_m, z_m = self.fixed_xz_m
        return np.tile([x_m, 0.0, z_m], (t.size, 1)), np.zeros((t.size, 3))

    def reference3d(self, t_s: float, input_ref: FloatArray) -> Reference3d:
        """What a 3-D controller tracks at scenario time `t_s`, in the heading frame
        (`heading_frame.scenario_reference`: a trajectory over the horizon, a waypoint held;
        a fixed point held)."""
        if self.scenario is not None:
            return scenario_reference(self.scenario, t_s, input_ref, self.yaw_rad)
        return heading_reference(self.reference3, input_ref, self.yaw_rad)

    def reference(self, t_s: float) -> Reference:
        x_m, z_m = self.reference_xz_m(t_s)
        return Reference(state=state(x_m=x_m, z_m=z_m), input=hover_input(self.params.physics))


def parse_reference(text: str) -> tuple[float, float]:
    """`"X,Z"` in metres -> (x, z); raises ValueError with the expected form."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x_m, z_m = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigurationError(
            f"--reference expects X,Z in metres (e.g. 2,0), got {text!r}"
        ) from None
    if not (np.isfinite(x_m) and np.isfinite(z_m)):
        raise ConfigurationError(f"--reference must be finite, got {text!r}")
    return x_m, z_m


def shift_to_mission_frame(x: FloatArray, offset_xz_m: tuple[float, float]) -> FloatArray:
    out = np.array(x, dtype=float)
    out[0] += offset_xz_m[0]
    out[1] += offset_xz_m[1]
    return out
