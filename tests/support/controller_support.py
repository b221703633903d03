"""Shared by the controller tests: a temporary solver cache and one compiled NMPC per process.

The cache lives in the system temp dir (never the home dir); importing this module points
SLUNG_SOLVER_CACHE there before any controller is built. Compiled libraries are keyed by a
hash of the problem, so reusing the directory across runs and pytest-xdist workers is safe
(the lock in `compile_cache` makes a second worker wait for the first one's build).
"""

from __future__ import annotations

import os
import tempfile
from functools import cache
from pathlib import Path

import casadi as ca

from offboard.controllers import CACHE_ENV_VAR, PredictiveController, make_controller
from slung_load_model import Params, default_params, load_params

TEST_CACHE_DIR = Path(tempfile.gettempdir()) / f"slung-solver-cache-tests-{os.getuid()}"
os.environ[CACHE_ENV_VAR] = str(TEST_CACHE_DIR)


@cache
def _compiled(name: str, preset: str) -> PredictiveController:
    ctrl = make_controller(name, load_params(preset))
    assert isinstance(ctrl, PredictiveController)
    return ctrl


def compiled_controller(name: str, preset: str = "paper") -> PredictiveController:
    """The default (compiled) `name` controller on a parameter preset ("paper" = Table I,
    "tuned"), reset; built once per process."""
    ctrl = _compiled(name, preset)
    ctrl.reset()
    return ctrl


def uncompiled_controller(
    name: str, params: Params | None = None, **options: object
) -> PredictiveController:
    ctrl = make_controller(name, params or default_params(), compiled=False, **options)
    assert isinstance(ctrl, PredictiveController)
    return ctrl


# The environment a child Python needs to import these helpers (pytest configures its own path).
SUPPORT_ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join(
        [str(Path(__file__).resolve().parent), os.environ.get("PYTHONPATH", "")]
    ),
}


def tiny_sources(build: Path) -> list[Path]:
    x = ca.SX.sym("x")
    f = ca.Function("tiny", [x], [ca.sin(x) * 2])
    code = ca.CodeGenerator("tiny", {"with_header": False})
    code.add(f)
    path = build / "tiny.c"
    path.write_text(code.dump())
    return [path]
