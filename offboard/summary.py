"""The run summary (`RunSummary`), shared by the offboard process and the in-process simulator.

JSON form (every key always present; numbers may be null when undefined, e.g. no solver call):

    {"scenario": str, "controller": str, "duration_s": float,
     "metrics": {"rms_x_m", "rms_phi_paper_deg", "rms_phi_dev_deg", "rms_theta_deg",
                 "ce_deg_s", "window_start_s", "window_end_s", "max_abs_x_m",
                 "max_abs_phi_deg", "max_abs_theta_deg", "settle_5deg_s",
                 "final_abs_phi_deg", "final_abs_x_m",
                 "rms_xy_m", "max_swing_deg", "swing_settle_s"},
     "solver": {"calls", "median_ms", "p99_ms", "max_ms", "failures"},
     "loop": {"latency_p99_ms", "overruns"}}

Metrics are `slung_load_model.compute_metrics` over the recorded trajectory (its docstring
says which window each figure uses: RMS and CE over window_start_s..window_end_s, settle from
the window start, maxima over the whole run, finals over the last 2 s, angles wrapped).
A 3-D run (`build_summary3`, `slung_load_model.compute_metrics3`) fills the same record: the
planar figures of its x-z projection, and `rms_xy_m`, `max_swing_deg` (over the window) and
`swing_settle_s` (the swing magnitude's settle from the window start) in 3-D; a planar run
gives those for the plane (rms_xy_m = rms_x_m, ...). A summary file written before the three
3-D keys existed reads with them null.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from slung_load_model import Metrics, compute_metrics, compute_metrics3
from slung_load_model.scenario import MetricWindow

from .sample_reservoir import SampleReservoir


@dataclass(frozen=True)
class LoopStats:
    """Loop timing of a run (None for a run without a real loop, e.g. in-process)."""

    latency_p99_ms: float | None
    overruns: int


@dataclass(frozen=True)
class RunMetrics:
    """The paper's metrics over the metric window, plus settling figures (see `Metrics`)."""

    rms_x_m: float | None
    rms_phi_paper_deg: float | None
    rms_phi_dev_deg: float | None
    rms_theta_deg: float | None
    ce_deg_s: float | None
    window_start_s: float | None
    window_end_s: float | None
    max_abs_x_m: float | None
    max_abs_phi_deg: float | None
    max_abs_theta_deg: float | None
    settle_5deg_s: float | None
    final_abs_phi_deg: float | None
    final_abs_x_m: float | None
    rms_xy_m: float | None = None
    max_swing_deg: float | None = None
    swing_settle_s: float | None = None


@dataclass(frozen=True)
class SolverStats:
    calls: int
    median_ms: float | None
    p99_ms: float | None
    max_ms: float | None
    failures: int


@dataclass(frozen=True)
class RunSummary:
    """What one run achieved: the same record for the offboard process and the in-process
    simulator. `to_json()` / `from_json()` are the file format (`--summary FILE.json`)."""

    scenario: str
    controller: str
    duration_s: float
    metrics: RunMetrics
    solver: SolverStats
    loop: LoopStats

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> RunSummary:
        """Rebuild a summary; ValueError naming the first section or key that does not fit."""
        try:
            return RunSummary(
                scenario=str(data["scenario"]),
                controller=str(data["controller"]),
                duration_s=float(data["duration_s"]),
                metrics=_section(RunMetrics, data, "metrics", optional=METRICS3_KEYS),
                solver=_section(SolverStats, data, "solver"),
                loop=_section(LoopStats, data, "loop"),
            )
        except KeyError as exc:
            raise ValueError(f"summary lacks {exc}") from None

    @staticmethod
    def from_json(text: str) -> RunSummary:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"summary is not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError("summary is not a JSON object")
        return RunSummary.from_dict(data)

    @staticmethod
    def read(path: str | Path) -> RunSummary:
        return RunSummary.from_json(Path(path).read_text())

    def write(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(self.to_json())
        return p


_T = TypeVar("_T")
DEFAULT_WINDOW = MetricWindow(0.0, 6.0)


METRICS3_KEYS = frozenset({"rms_xy_m", "max_swing_deg", "swing_settle_s"})


def _section(
    cls: type[_T], data: Mapping[str, Any], name: str, optional: frozenset[str] = frozenset()
) -> _T:
    section = data.get(name)
    if not isinstance(section, dict):
        raise ValueError(f"summary[{name!r}] is missing or not an object")
    expected = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    if not set(section) <= expected or not expected - optional <= set(section):
        raise ValueError(f"summary[{name!r}] keys {sorted(section)} != {sorted(expected)}")
    return cls(**section)


def _finite_or_none(value: float | None) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def solver_stats(solve_times_s: Sequence[float] | SampleReservoir, failures: int) -> SolverStats:
    """Count, median, p99 and max of the solve times. From a `SampleReservoir` (the offboard's
    bounded record) they are exact for up to its capacity of solves; the max always is."""
    if isinstance(solve_times_s, SampleReservoir):
        return _reservoir_solver_stats(solve_times_s, failures)
    ms = np.asarray(solve_times_s, dtype=float) * 1e3
    ms = ms[np.isfinite(ms)]
    if ms.size == 0:
        return SolverStats(0, None, None, None, int(failures))
    return SolverStats(
        calls=len(solve_times_s),
        median_ms=float(np.median(ms)),
        p99_ms=float(np.percentile(ms, 99)),
        max_ms=float(np.max(ms)),
        failures=int(failures),
    )


def _reservoir_solver_stats(times: SampleReservoir, failures: int) -> SolverStats:
    ms = times.finite_values() * 1e3
    if ms.size == 0:
        return SolverStats(0, None, None, None, int(failures))
    return SolverStats(
        calls=times.count,
        median_ms=float(np.median(ms)),
        p99_ms=float(np.percentile(ms, 99)),
        max_ms=times.max * 1e3,
        failures=int(failures),
    )


def build_summary(
    scenario: str,
    controller_name: str,
    duration_s: float,
    t_s: ArrayLike,
    states: ArrayLike,
    theta_cmd_rad: ArrayLike,
    x_ref_m: ArrayLike,
    solve_times_s: Sequence[float] | SampleReservoir,
    failures: int,
    loop_stats: LoopStats | None,
    window: MetricWindow | None = None,
) -> RunSummary:
    """The summary of one run.

    `t_s`, `states` (n, 6, model frame), `theta_cmd_rad` and `x_ref_m` are the samples the
    metrics are computed from; `window` defaults to the first 6 s.
    """
    t = np.asarray(t_s, dtype=float)
    m = None
    if t.size:
        m = compute_metrics(t, states, theta_cmd_rad, x_ref_m, window or DEFAULT_WINDOW)
    return _summary(scenario, controller_name, duration_s, m, solve_times_s, failures, loop_stats)


def build_summary3(
    scenario: str,
    controller_name: str,
    duration_s: float,
    t_s: ArrayLike,
    states3: ArrayLike,
    theta_cmd_rad: ArrayLike,
    p_ref_m: ArrayLike,
    solve_times_s: Sequence[float] | SampleReservoir,
    failures: int,
    loop_stats: LoopStats | None,
    window: MetricWindow | None = None,
) -> RunSummary:
    """The summary of one 3-D run: `states3` (n, 12) exact states (`layout3d.S3`, model frame
    NWU), `theta_cmd_rad` the commanded pitch (heading frame), `p_ref_m` (n, 3) the reference
    positions at `t_s` (`Scenario.reference3`); `window` defaults to the first 6 s."""
    t = np.asarray(t_s, dtype=float)
    m = None
    if t.size:
        m = compute_metrics3(t, states3, theta_cmd_rad, p_ref_m, window or DEFAULT_WINDOW)
    return _summary(scenario, controller_name, duration_s, m, solve_times_s, failures, loop_stats)


def _summary(
    scenario: str,
    controller_name: str,
    duration_s: float,
    m: Metrics | None,
    solve_times_s: Sequence[float] | SampleReservoir,
    failures: int,
    loop_stats: LoopStats | None,
) -> RunSummary:
    names = [f.name for f in dataclasses.fields(RunMetrics)]
    if m is None:
        metrics = RunMetrics(**dict.fromkeys(names))
    else:
        values = m.as_dict()
        metrics = RunMetrics(**{k: _finite_or_none(values[k]) for k in names})
    loop = loop_stats or LoopStats(latency_p99_ms=None, overruns=0)
    return RunSummary(
        scenario=scenario,
        controller=controller_name,
        duration_s=float(duration_s),
        metrics=metrics,
        solver=solver_stats(solve_times_s, failures),
        loop=LoopStats(_finite_or_none(loop.latency_p99_ms), int(loop.overruns)),
    )


def format_summary(summary: RunSummary) -> str:
    """A few human-readable lines."""

    def f(v: Any, spec: str = ".3f") -> str:
        return "n/a" if v is None else format(v, spec)

    m, s, lp = summary.metrics, summary.solver, summary.loop
    return "\n".join(
        [
            f"summary: {summary.scenario} / {summary.controller}, {f(summary.duration_s, '.2f')} s",
            f"  over {f(m.window_start_s, '.1f')}-{f(m.window_end_s, '.1f')} s: RMS x "
            f"{f(m.rms_x_m)} m | RMS phi (paper) {f(m.rms_phi_paper_deg, '.1f')} deg"
            f" | RMS phi dev {f(m.rms_phi_dev_deg, '.2f')} deg | RMS theta "
            f"{f(m.rms_theta_deg, '.2f')} deg | CE {f(m.ce_deg_s, '.2f')} deg s",
            f"  settle (5 deg) {f(m.settle_5deg_s, '.2f')} s after t = "
            f"{f(m.window_start_s, '.1f')} s",
            f"  3-D over the window: RMS xy {f(m.rms_xy_m)} m | max swing "
            f"{f(m.max_swing_deg, '.2f')} deg | swing settle (5 deg) "
            f"{f(m.swing_settle_s, '.2f')} s",
            f"  whole run: max |x| {f(m.max_abs_x_m)} m | max |phi| "
            f"{f(m.max_abs_phi_deg, '.1f')} deg | max |theta cmd| "
            f"{f(m.max_abs_theta_deg, '.1f')} deg",
            f"  last 2 s: |phi| <= {f(m.final_abs_phi_deg, '.2f')} deg | |x error| <= "
            f"{f(m.final_abs_x_m)} m",
            f"  solver: {s.calls} calls, median {f(s.median_ms)} ms, p99 "
            f"{f(s.p99_ms)} ms, max {f(s.max_ms)} ms, {s.failures} failures",
            f"  loop: latency p99 {f(lp.latency_p99_ms)} ms, {lp.overruns} overruns",
        ]
    )
