"""The three controllers the paper compares, behind the `offboard.controller_api` contract.

    make_controller("nmpc", params)                      # NMPC on the load model (default solver)
    make_controller("nmpc", params, solver="ipopt")      # the reference solver
    make_controller("nmpc", params, solver="sqp_qrqp", rti=True)
    make_controller("mpc", params)                       # same OCP, load-blind model
    make_controller("lqr", params)                       # hover LQR, saturated

In 3-D (roll, theta, thrust and a held yaw; `offboard.controller_api.Controller3d`):

    make_controller3d("nmpc3d", params)                  # NMPC on the 3-D load model
    make_controller3d("mpc3d", params)                   # same OCP, load-blind model
    make_controller3d("lqr3d", params)                   # 3-D hover LQR, saturated

Constructing an MPC controller may compile C code (cached on disk, see `compile_cache`);
importing this package never does.
"""

from __future__ import annotations

from slung_load_model import ModelKind, Params

from ..controller_api import Controller, Controller3d
from .compile_cache import CACHE_ENV_VAR, cache_dir
from .lqr import LqrController, hover_lqr_gain, input_bounds
from .lqr3d import Lqr3dController, hover_lqr_gain3
from .options import (
    DEFAULT_SOLVER,
    SOLVER_NAMES,
    ControllerOptionError,
    LqrOptions,
    PredictiveOptions,
    parse_options,
)
from .predictive import PredictiveController
from .predictive3d import Predictive3dController

CONTROLLER_NAMES = ("nmpc", "mpc", "lqr")
_PREDICTION_MODEL = {"nmpc": ModelKind.SIMPLIFIED, "mpc": ModelKind.NO_LOAD}
CONTROLLER3D_NAMES = ("nmpc3d", "mpc3d", "lqr3d")
_PREDICTION_MODEL3D = {"nmpc3d": ModelKind.SIMPLIFIED, "mpc3d": ModelKind.NO_LOAD}


def make_controller(name: str, params: Params, **options: object) -> Controller:
    """A controller by name (one of CONTROLLER_NAMES) with keyword options.

    nmpc / mpc options: solver (one of SOLVER_NAMES, default DEFAULT_SOLVER), rti, compiled,
    max_iter, tol, cache_dir, mu_init, iterative_refinement, adapt_cable (nmpc only; see
    `PredictiveOptions`). lqr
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


def make_controller3d(name: str, params: Params, **options: object) -> Controller3d:
    """A 3-D controller by name (one of CONTROLLER3D_NAMES) with keyword options.

    nmpc3d / mpc3d take the options of nmpc / mpc (`PredictiveOptions`); lqr3d takes none.
    Raises ControllerOptionError on an unknown name or option.
    """
    if name == "lqr3d":
        if options:
            raise ControllerOptionError(
                f"unknown option(s) {', '.join(map(repr, sorted(options)))} for controller "
                "'lqr3d'; allowed: (none)"
            )
        return Lqr3dController(params)
    if name in _PREDICTION_MODEL3D:
        opts = parse_options(PredictiveOptions, name, options)
        if opts.adapt_cable:
            raise ControllerOptionError("adapt_cable is a planar nmpc option, not one of 3-D")
        return Predictive3dController(name, params, _PREDICTION_MODEL3D[name], opts)
    raise ControllerOptionError(
        f"unknown 3-D controller {name!r}; choose one of {', '.join(CONTROLLER3D_NAMES)}"
    )


__all__ = [
    "CACHE_ENV_VAR",
    "CONTROLLER3D_NAMES",
    "CONTROLLER_NAMES",
    "DEFAULT_SOLVER",
    "SOLVER_NAMES",
    "ControllerOptionError",
    "Lqr3dController",
    "LqrController",
    "LqrOptions",
    "Predictive3dController",
    "PredictiveController",
    "PredictiveOptions",
    "cache_dir",
    "hover_lqr_gain",
    "hover_lqr_gain3",
    "input_bounds",
    "make_controller",
    "make_controller3d",
]
