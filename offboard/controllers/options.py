"""Controller options: parsed and checked once, so a typo fails loudly at construction."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from ..errors import ConfigurationError

# Measured by tools/bench_solver.py (see docs/controllers.md): the fastest configuration that
# converges every solve at IPOPT's cost (issue 13's targets: median <= 0.30 ms, p99 <= 1 ms).
DEFAULT_SOLVER = "riccati_ip"
SOLVER_NAMES = ("sqp_qrqp", "fatrop", "riccati_ip", "ipopt", "sqp_qpoases")
INTERIOR_POINT_SOLVERS = ("fatrop", "riccati_ip")
RTI_SOLVERS = ("sqp_qrqp", "sqp_qpoases")


class ControllerOptionError(ConfigurationError):
    """An unknown controller name or option, or an option value of the wrong type or range."""


@dataclass(frozen=True)
class PredictiveOptions:
    """Options of the NMPC and the load-blind MPC.

    solver: one of SOLVER_NAMES. rti: one SQP step per call (real-time iteration; SQP solvers
    only). compiled: compile the NLP functions to C (cached on disk) when a C compiler exists.
    max_iter / tol: override the solver's iteration limit / convergence tolerance.
    cache_dir: override the compiled-code cache directory (else $SLUNG_SOLVER_CACHE, else
    ~/.cache/slung-load-nmpc/solvers).
    mu_init: the interior point's (fatrop's or riccati_ip's) initial barrier parameter, for
    every solve (fatrop's default: 1e-7 for a solve from a plan when the OCP's only
    inequalities are variable bounds, as in Table I's; 1e-3 for a cold start and with soft
    state bounds, `solvers.default_mu_init`; riccati_ip's: 1e-7 from a plan, 1e-3 cold).
    iterative_refinement: fatrop's iterative refinement of each linear solve (default on).
    adapt_cable: estimate the cable length online from the swing (`adaptation.py`) and
    predict with it, the soft x bound scaled with it (nmpc only; default off: the paper's
    NLP, the nominal length).
    """

    solver: str = DEFAULT_SOLVER
    rti: bool = False
    compiled: bool = True
    max_iter: int | None = None
    tol: float | None = None
    cache_dir: str | None = None
    mu_init: float | None = None
    iterative_refinement: bool = True
    adapt_cable: bool = False

    def __post_init__(self) -> None:
        if self.solver not in SOLVER_NAMES:
            raise ControllerOptionError(
                f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVER_NAMES)}"
            )
        if self.rti and self.solver not in RTI_SOLVERS:
            raise ControllerOptionError(
                f"rti=True needs an SQP solver ({', '.join(RTI_SOLVERS)}), not {self.solver!r}"
            )
        if self.max_iter is not None and self.max_iter < 0:
            raise ControllerOptionError(f"max_iter must be >= 0, got {self.max_iter}")
        if self.tol is not None and not 0.0 < self.tol < 1.0:
            raise ControllerOptionError(f"tol must be in (0, 1), got {self.tol}")
        if self.mu_init is not None and not 0.0 < self.mu_init <= 1e3:
            raise ControllerOptionError(f"mu_init must be in (0, 1000], got {self.mu_init}")
        if self.mu_init is not None and self.solver not in INTERIOR_POINT_SOLVERS:
            raise ControllerOptionError(
                f"mu_init is an option of {' and '.join(INTERIOR_POINT_SOLVERS)}, "
                f"not {self.solver!r}'s"
            )
        if not self.iterative_refinement and self.solver != "fatrop":
            raise ControllerOptionError(
                f"iterative_refinement is a fatrop option, not {self.solver!r}'s"
            )


@dataclass(frozen=True)
class LqrOptions:
    """Options of the hover LQR. discrete: use the discrete-time Riccati equation at the MPC
    step (the paper's gain is the continuous one, the default)."""

    discrete: bool = False


_TYPES: dict[str, tuple[type, ...]] = {
    "solver": (str,),
    "rti": (bool,),
    "compiled": (bool,),
    "max_iter": (int, type(None)),
    "tol": (float, int, type(None)),
    "cache_dir": (str, type(None)),
    "mu_init": (float, int, type(None)),
    "iterative_refinement": (bool,),
    "adapt_cable": (bool,),
    "discrete": (bool,),
}


def parse_options(cls: type[Any], controller: str, options: Mapping[str, object]) -> Any:
    """Build `cls` from keyword options, rejecting unknown names and wrong types."""
    allowed = [f.name for f in fields(cls)]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ControllerOptionError(
            f"unknown option(s) {', '.join(map(repr, unknown))} for controller {controller!r}; "
            f"allowed: {', '.join(allowed) or '(none)'}"
        )
    for key, value in options.items():
        ok = _TYPES[key]
        # bool is an int subclass: never accept True for max_iter, nor 1 for rti.
        if (isinstance(value, bool) and bool not in ok) or not isinstance(value, ok):
            names = "/".join(t.__name__ for t in ok)
            raise ControllerOptionError(
                f"option {key!r} of controller {controller!r} must be {names}, "
                f"got {type(value).__name__} {value!r}"
            )
    values = dict(options)
    for key in ("tol", "mu_init"):
        if isinstance(values.get(key), int):
            values[key] = float(values[key])  # type: ignore[arg-type]
    return cls(**values)
