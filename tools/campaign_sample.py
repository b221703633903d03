"""One sample of a Monte-Carlo campaign: drawing its plant and flying it (no Dask here).

A campaign (`tools/campaign.py`) is a `CampaignConfig`; sample i's plant is drawn by
`draw_sample(config, i)` from its own generator, seeded with (seed, i, spread), so a sample is
reproducible alone and a spread's draw does not depend on which other spreads are given.
`fly_sample(config, i)` flies it with the in-process closed loop (`closed_loop.run_closed_loop`,
the one `simulate.py` uses) and returns a JSON-ready record. It never raises for a flight: an
exception inside the flight is a record with status "exception". The controller is built once
per process and reset between flights (its compiled solver is cached on disk).
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.controller_api import Controller
from offboard.controllers import make_controller
from slung_load_model import ConfigError, Params, S, Scenario, load_params, load_scenario
from slung_load_model.metrics import SETTLE_THRESHOLD_DEG
from slung_load_model.scenario import Disturbance

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop import run_closed_loop
    from .plant_params import plant_params
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop import run_closed_loop
    from plant_params import plant_params


@dataclass(frozen=True)
class Spread:
    """A parameter a campaign can draw: `fraction` f gives a draw u ~ U(-f, f)."""

    name: str
    stream: int  # fixed id of its random stream (never reuse one)
    max_fraction: float
    meaning: str


SPREADS: dict[str, Spread] = {
    s.name: s
    for s in (
        Spread("load_mass", 1, 0.95, "load mass x (1 + u)"),
        Spread("cable_length", 2, 0.95, "cable length x (1 + u)"),
        Spread("vehicle_mass", 3, 0.95, "vehicle mass x (1 + u)"),
        Spread("inner_gains", 4, 0.95, "the inner pitch PID's Kp, Ki, Kd, each x (1 + u) (one u)"),
        Spread(
            "wind",
            5,
            1.0,
            "a constant horizontal force Fx = u x the plant's weight (M + m) g, "
            "added to the scenario's",
        ),
        Spread(
            "swing",
            6,
            0.95,
            "the scenario's initial swing phi0 x (1 + u) (none if it starts hanging)",
        ),
    )
}
# Unstable: the swing still above the settle threshold, or the vehicle this far from its
# reference, in the last 2 s; or the vehicle this far from it at any time.
UNSTABLE_FINAL_X_M = 1.0
UNSTABLE_MAX_X_M = 20.0


def parse_spreads(text: str) -> tuple[tuple[str, float], ...]:
    """`load_mass=0.3,cable_length=0.3` -> (("cable_length", 0.3), ("load_mass", 0.3))."""
    out: dict[str, float] = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        spread = SPREADS.get(name.strip())
        if not sep or spread is None:
            raise ConfigError(
                f"--spread {item!r}: expected NAME=FRACTION with NAME one of {', '.join(SPREADS)}"
            )
        try:
            fraction = float(value)
        except ValueError:
            fraction = math.nan
        if not 0.0 <= fraction <= spread.max_fraction:
            raise ConfigError(
                f"--spread {item!r}: FRACTION must be a number in [0, {spread.max_fraction:g}]"
            )
        out[spread.name] = fraction
    return tuple(sorted(out.items()))


@dataclass(frozen=True)
class CampaignConfig:
    """Everything that decides a campaign's flights (the JSONL header records it)."""

    scenario: str
    controller: str
    spreads: tuple[tuple[str, float], ...]
    seed: int
    params_file: str | None = None  # the controller's
    plant_params_file: str | None = None  # the nominal plant (default: the controller's)
    plant_sets: tuple[str, ...] = ()
    duration_s: float | None = None
    rate_hz: float = 50.0
    hover_calibrated: bool = True
    solver: str | None = None
    adapt_cable: bool = False  # the nmpc estimates the cable length in flight

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["spreads"] = dict(self.spreads)
        d["plant_sets"] = list(self.plant_sets)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> CampaignConfig:
        return CampaignConfig(
            **{
                **d,
                "spreads": tuple(sorted(dict(d["spreads"]).items())),
                "plant_sets": tuple(d["plant_sets"]),
            }
        )


@dataclass(frozen=True)
class Sample:
    """Sample i: the draw u of each spread and the plant and scenario it gives."""

    index: int
    draws: dict[str, float]
    plant: Params
    scenario: Scenario


def draw(seed: int, index: int, spread: str, fraction: float) -> float:
    """u ~ U(-fraction, fraction) from the stream of (seed, sample, spread) alone."""
    rng = np.random.default_rng([seed, index, SPREADS[spread].stream])
    return float(fraction * (2.0 * rng.random() - 1.0))


@lru_cache(maxsize=8)
def _nominal(config: CampaignConfig) -> tuple[Params, Params, Scenario]:
    controller = load_params(config.params_file)
    plant = plant_params(controller, config.plant_params_file, config.plant_sets)
    return controller, plant, load_scenario(config.scenario)


def draw_sample(config: CampaignConfig, index: int) -> Sample:
    _, plant, scenario = _nominal(config)
    u = {name: draw(config.seed, index, name, f) for name, f in config.spreads}
    ph, il = plant.physics, plant.inner_loop
    physics: dict[str, float] = {}
    if "load_mass" in u:
        physics["load_mass_kg"] = ph.load_mass_kg * (1.0 + u["load_mass"])
    if "cable_length" in u:
        physics["cable_length_m"] = ph.cable_length_m * (1.0 + u["cable_length"])
    if "vehicle_mass" in u:
        physics["vehicle_mass_kg"] = ph.vehicle_mass_kg * (1.0 + u["vehicle_mass"])
    sections: dict[str, dict[str, Any]] = {"physics": physics} if physics else {}
    if "inner_gains" in u:
        k = 1.0 + u["inner_gains"]
        sections["inner_loop"] = {"kp": il.kp * k, "ki": il.ki * k, "kd": il.kd * k}
    sampled = plant.replace(**sections) if sections else plant
    if "wind" in u:
        d = scenario.disturbance
        fx = d.fx_n + u["wind"] * sampled.physics.hover_thrust_n
        wind = Disturbance(fx, d.fz_n, d.tphi_n_m, d.gusts)
        scenario = dataclasses.replace(scenario, disturbance=wind)
    if "swing" in u:
        x0 = scenario.initial_state.copy()
        x0[S.PHI] = float(np.clip(x0[S.PHI] * (1.0 + u["swing"]), -math.pi + 1e-6, math.pi - 1e-6))
        scenario = dataclasses.replace(scenario, initial_state=x0)
    return Sample(index, u, sampled, scenario)


_CONTROLLERS: dict[tuple[str, str | None, str | None, bool], Controller] = {}


def worker_controller(config: CampaignConfig) -> Controller:
    """This process's controller for the campaign, built (and its solver compiled or loaded
    from the on-disk cache) on first use, reset before each flight by the closed loop."""
    key = (config.controller, config.params_file, config.solver, config.adapt_cable)
    c = _CONTROLLERS.get(key)
    if c is None:
        c = build_controller(config)
        _CONTROLLERS[key] = c
    return c


def build_controller(config: CampaignConfig) -> Controller:
    """A new controller for the campaign (its solver compiled, or loaded from the cache)."""
    options: dict[str, object] = (
        {"solver": config.solver} if config.solver and config.controller != "lqr" else {}
    )
    if config.adapt_cable:
        options["adapt_cable"] = True
    return make_controller(config.controller, _nominal(config)[0], **options)


def is_unstable(metrics: dict[str, float | None]) -> bool:
    final_phi, final_x, max_x = (
        metrics["final_abs_phi_deg"],
        metrics["final_abs_x_m"],
        metrics["max_abs_x_m"],
    )
    return (
        final_phi is None
        or final_x is None
        or max_x is None
        or final_phi >= SETTLE_THRESHOLD_DEG
        or final_x > UNSTABLE_FINAL_X_M
        or max_x > UNSTABLE_MAX_X_M
    )


def fly_sample(config: CampaignConfig, index: int) -> dict[str, Any]:
    """Fly sample `index`; a JSON-ready record (see docs/campaigns.md for the fields)."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    record: dict[str, Any] = {"index": index}
    try:
        sample = draw_sample(config, index)
        record["draws"] = sample.draws
        record["plant_physics"] = dataclasses.asdict(sample.plant.physics)
        result = run_closed_loop(
            _nominal(config)[0],
            sample.scenario,
            config.controller,
            duration_s=config.duration_s,
            rate_hz=config.rate_hz,
            plant_params=sample.plant,
            hover_calibrated=config.hover_calibrated,
            controller=worker_controller(config),
        )
        summary = result.summary()
        metrics = dataclasses.asdict(summary.metrics)
        record.update(
            status="ok",
            metrics=metrics,
            solver_failures=summary.solver.failures,
            solver_calls=summary.solver.calls,
            solver_median_ms=summary.solver.median_ms,
            unstable=is_unstable(metrics),
        )
    except Exception as exc:  # a flight that raised is a result, not the campaign's end
        record.update(
            status="exception",
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(limit=6),
        )
    record["wall_s"] = time.perf_counter() - wall0
    record["cpu_s"] = time.process_time() - cpu0  # this process's CPU: the flight's own cost
    return record
