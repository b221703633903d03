"""System parameters (paper Table I + X-4 Flyer airframe) as frozen dataclasses in SI units.

`load_params()` reads `params.toml` beside this module (or a file of the user's); every key
is checked: unknown keys and values outside their physical range raise `ConfigError` naming
the key and the allowed range.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ._toml import check_keys, load_table, read_toml
from .errors import ConfigError

DEFAULT_PARAMS_FILE = Path(__file__).with_name("params.toml")
# Named configurations shipped with the package: "paper" is Table I (params.toml, the
# default), "tuned" the NMPC tuned for 50 Hz near the limit (docs/controllers.md), "robust"
# the tuned one for the NMPC that learns the cable in flight (docs/campaigns.md §4).
PRESETS: dict[str, Path] = {
    "paper": DEFAULT_PARAMS_FILE,
    "tuned": Path(__file__).with_name("params_tuned.toml"),
    "robust": Path(__file__).with_name("params_robust.toml"),
}


@dataclass(frozen=True)
class Physics:
    gravity_m_s2: float
    vehicle_mass_kg: float
    load_mass_kg: float
    cable_length_m: float
    swing_damping_per_s: float

    @property
    def total_mass_kg(self) -> float:
        return self.vehicle_mass_kg + self.load_mass_kg

    @property
    def hover_thrust_n(self) -> float:
        """Thrust that holds vehicle and hanging load still: (M + m) g."""
        return self.total_mass_kg * self.gravity_m_s2


@dataclass(frozen=True)
class Limits:
    pitch_limit_rad: float
    thrust_margin_fraction: float
    # Soft state bounds of the OCP (beyond the paper; 0 = no bound): |x - x_ref| and |phi|.
    # Soft: the violation is a slack variable priced by the [mpc] slack weights, so a state
    # that starts outside (a 75 deg swing) never makes the problem infeasible.
    x_error_soft_limit_m: float = 0.0
    swing_soft_limit_rad: float = 0.0


@dataclass(frozen=True)
class MpcWeights:
    horizon_steps: int
    step_s: float
    rk4_substeps: int
    q_diag: tuple[float, ...]
    r_diag: tuple[float, ...]
    p_diag: tuple[float, ...]
    # First-order time constant of the autopilot's attitude loop in the prediction model;
    # 0 = pitch follows the command instantly, as the paper's model assumes.
    attitude_lag_s: float = 0.0
    # Non-uniform grid (beyond the paper): the first `fine_steps` of the horizon_steps
    # intervals last fine_step_s, the rest step_s. 0 = the uniform grid of Table I.
    fine_steps: int = 0
    fine_step_s: float = 0.02
    # Price of the soft bounds' slacks ([limits] *_soft_limit_*): an exact L1 penalty (above
    # the largest multiplier, the bound holds whenever it can) plus a small quadratic one
    # (keeps the slack's Hessian positive definite). Per unit of violation, per 1/3 s step.
    x_slack_l1_per_m: float = 1000.0
    x_slack_l2_per_m2: float = 100.0
    swing_slack_l1_per_rad: float = 1000.0
    swing_slack_l2_per_rad2: float = 100.0
    # Time-weighted swing cost (beyond the paper): the phi and omega weights of the node at
    # time t_k along the horizon are multiplied by 1 + swing_weight_growth_per_s * t_k, so a
    # swing left late costs more than the same swing now (a step toward a settle-time cost).
    swing_weight_growth_per_s: float = 0.0

    def __post_init__(self) -> None:
        for name, n in (("q_diag", 6), ("r_diag", 2), ("p_diag", 6)):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"{name} must have {n} entries, has {len(getattr(self, name))}")
        if self.fine_steps > self.horizon_steps:
            raise ConfigError(
                f"fine_steps ({self.fine_steps}) must not exceed horizon_steps "
                f"({self.horizon_steps})"
            )

    @property
    def steps_s(self) -> tuple[float, ...]:
        """The length of every interval of the horizon, first to last."""
        fine = (self.fine_step_s,) * self.fine_steps
        return fine + (self.step_s,) * (self.horizon_steps - self.fine_steps)

    @property
    def horizon_s(self) -> float:
        return sum(self.steps_s)


@dataclass(frozen=True)
class Airframe:
    inertia_xx_kg_m2: float  # roll (the 3-D plant); the X-4 is symmetric, = inertia_yy_kg_m2
    inertia_yy_kg_m2: float
    inertia_zz_kg_m2: float  # yaw (the 3-D plant)
    arm_length_m: float
    rotor_thrust_coeff_n_s2: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    rotor_torque_coeff_n_m_s2: float  # yaw reaction torque k w_i^2 (the 3-D plant)

    def __post_init__(self) -> None:
        if self.rotor_speed_min_rad_s >= self.rotor_speed_max_rad_s:
            raise ConfigError("rotor_speed_min_rad_s must be below rotor_speed_max_rad_s")


@dataclass(frozen=True)
class InnerLoop:
    kp: float
    ki: float
    kd: float
    filter_n_per_s: float
    derivative_on_measurement: bool
    physics_rate_hz: float


@dataclass(frozen=True)
class Params:
    physics: Physics
    limits: Limits
    mpc: MpcWeights
    airframe: Airframe
    inner_loop: InnerLoop

    @property
    def thrust_min_n(self) -> float:
        p = self.physics
        return (1.0 - self.limits.thrust_margin_fraction) * p.vehicle_mass_kg * p.gravity_m_s2

    @property
    def thrust_max_n(self) -> float:
        p = self.physics
        return (1.0 + self.limits.thrust_margin_fraction) * p.vehicle_mass_kg * p.gravity_m_s2

    def replace(self, **sections: Any) -> Params:
        """Copy with sections replaced, e.g. `p.replace(physics={"swing_damping_per_s": 0})`.

        Each keyword names a section and maps field names to new values.
        """
        new: dict[str, Any] = {}
        for name, changes in sections.items():
            if name not in _SECTIONS:
                raise ConfigError(f"unknown section {name!r}; allowed: {', '.join(_SECTIONS)}")
            current = dataclasses.asdict(getattr(self, name))
            current.update(changes)
            new[name] = _load_section(name, current, f"<replace>[{name}]")
        return dataclasses.replace(self, **new)


_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "physics": {
        "gravity_m_s2": (0.1, 100.0),
        "vehicle_mass_kg": (0.01, 1000.0),
        "load_mass_kg": (0.0, 1000.0),
        "cable_length_m": (0.01, 100.0),
        "swing_damping_per_s": (0.0, 100.0),
    },
    "limits": {
        "pitch_limit_rad": (0.01, 1.5),
        "thrust_margin_fraction": (0.0, 1.0),
        "x_error_soft_limit_m": (0.0, 1000.0),
        "swing_soft_limit_rad": (0.0, 1.5),
    },
    "mpc": {
        "horizon_steps": (1, 1000),
        "step_s": (1e-3, 10.0),
        "rk4_substeps": (1, 100),
        "q_diag": (0.0, 1e12),
        "r_diag": (1e-15, 1e12),
        "p_diag": (0.0, 1e12),
        "attitude_lag_s": (0.0, 2.0),
        "fine_steps": (0, 1000),
        "fine_step_s": (1e-3, 10.0),
        "x_slack_l1_per_m": (0.0, 1e9),
        "x_slack_l2_per_m2": (1e-9, 1e9),
        "swing_slack_l1_per_rad": (0.0, 1e9),
        "swing_slack_l2_per_rad2": (1e-9, 1e9),
        "swing_weight_growth_per_s": (0.0, 1e3),
    },
    "airframe": {
        "inertia_xx_kg_m2": (1e-5, 1e3),
        "inertia_yy_kg_m2": (1e-5, 1e3),
        "inertia_zz_kg_m2": (1e-5, 1e3),
        "arm_length_m": (1e-3, 10.0),
        "rotor_thrust_coeff_n_s2": (1e-9, 1.0),
        "rotor_speed_min_rad_s": (0.0, 1e5),
        "rotor_speed_max_rad_s": (1.0, 1e5),
        "rotor_torque_coeff_n_m_s2": (0.0, 1.0),
    },
    "inner_loop": {
        "kp": (-1e7, 1e7),
        "ki": (-1e7, 1e7),
        "kd": (-1e7, 1e7),
        "filter_n_per_s": (1.0, 1e5),
        "physics_rate_hz": (10.0, 1e6),
    },
}

_SECTIONS: dict[str, type] = {
    "physics": Physics,
    "limits": Limits,
    "mpc": MpcWeights,
    "airframe": Airframe,
    "inner_loop": InnerLoop,
}


def _load_section(name: str, table: Any, where: str) -> Any:
    return load_table(_SECTIONS[name], where, table, _RANGES[name])


def params_from_dict(data: dict[str, Any], where: str = "<dict>") -> Params:
    check_keys(where, data, set(_SECTIONS), set(_SECTIONS))
    sections = {name: _load_section(name, data[name], f"{where}[{name}]") for name in _SECTIONS}
    return Params(**sections)


def resolve_params_path(name_or_file: str | Path) -> Path:
    """The file of a preset name of PRESETS ("paper", "tuned"), or the path given."""
    if isinstance(name_or_file, str) and name_or_file in PRESETS:
        return PRESETS[name_or_file]
    return Path(name_or_file)


def load_params(path: str | Path | None = None) -> Params:
    """Load parameters from `path`: a TOML file, or a preset name of PRESETS ("paper",
    "tuned"); default: the packaged Table I file."""
    p = DEFAULT_PARAMS_FILE if path is None else resolve_params_path(path)
    return params_from_dict(read_toml(p), str(p))


def default_params() -> Params:
    return load_params(None)
