"""The three controllers the paper compares, behind the `offboard.controller_api` contract.

    make_controller("nmpc", params)                      # NMPC on the load model (default solver)
    make_controller("nmpc", params, solver="ipopt")      # the reference solver
    make_controller("nmpc", params, solver="sqp_qrqp", rti=True)
    make_controller("mpc", params)                       # same OCP, load-blind model
    make_controller("lqr", params)                       # hover LQR, saturated

Constructing an MPC controller may compile C code (cached on disk, see `compile_cache`);
importing this package never does.
"""

from __future__ import annotations

from slung_load_model import ModelKind, Params

from ..controller_api import Controller
from .compile_cache import CACHE_ENV_VAR, cache_dir
from .lqr import LqrController, hover_lqr_gain, input_bounds
from .options import (
    DEFAULT_SOLVER,
    SOLVER_NAMES,
    ControllerOptionError,
    LqrOptions,
    PredictiveOptions,
    parse_options,
)
from .predictive import PredictiveController

CONTROLLER_NAMES = ("nmpc", "mpc", "lqr")
_PREDICTION_MODEL = {"nmpc": ModelKind.SIMPLIFIED, "mpc": ModelKind.NO_LOAD}


def make_controller(name: str, params: Params, **options: object) -> Controller:
    """A controller by name (one of CONTROLLER_NAMES) with keyword options.

    nmpc / mpc options: solver (one of SOLVER_NAMES, default DEFAULT_SOLVER), rti, compiled,
    max_iter, tol, cache_dir, mu_init, iterative_refinement (see `PredictiveOptions`). lqr
    options: discrete.
    Raises ControllerOptionError on an unknown name or option.
    """
    if name == "lqr":
        return LqrController(params, parse_options(LqrOptions, name, options))
    if name in _PREDICTION_MODEL:
        opts = parse_options(PredictiveOptions, name, options)
        return PredictiveController(name, params, _PREDICTION_MODEL[name], opts)
    raise ControllerOptionError(
        f"unknown controller {name!r}; choose one of {', '.join(CONTROLLER_NAMES)}"
    )


__all__ = [
    "CACHE_ENV_VAR",
    "CONTROLLER_NAMES",
    "DEFAULT_SOLVER",
    "SOLVER_NAMES",
    "ControllerOptionError",
    "LqrController",
    "LqrOptions",
    "PredictiveController",
    "PredictiveOptions",
    "cache_dir",
    "hover_lqr_gain",
    "input_bounds",
    "make_controller",
]
