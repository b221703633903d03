"""The planar multirotor + slung-load system model, shared by controllers and plant.

Pure: parameters, state/input layout, equations of motion (CasADi), scenarios, metrics.
Imports no other package of this project.
"""

from .dynamics import Linearisation, Model, ModelKind, build_model, hover_input, linearise, rk4_step
from .errors import ConfigError, ModelError
from .layout import NU, NX, D, FloatArray, S, U, phi_paper_rad, state
from .metrics import Metrics, compute_metrics, compute_metrics3
from .params import PRESETS as PARAM_PRESETS
from .params import Params, default_params, load_params
from .scenario import Scenario, load_scenario, scenario_names

__all__ = [
    "NU",
    "NX",
    "PARAM_PRESETS",
    "ConfigError",
    "D",
    "FloatArray",
    "Linearisation",
    "Metrics",
    "Model",
    "ModelError",
    "ModelKind",
    "Params",
    "S",
    "Scenario",
    "U",
    "build_model",
    "compute_metrics",
    "compute_metrics3",
    "default_params",
    "hover_input",
    "linearise",
    "load_params",
    "load_scenario",
    "phi_paper_rad",
    "rk4_step",
    "scenario_names",
    "state",
]
