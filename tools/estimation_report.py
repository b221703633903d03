"""The estimator's figures (issue 12, docs/estimation.md): the NMPC flown on the estimate,
without a load sensor and with sensor noise, against the same NMPC fed the plant's truth.

    python tools/estimation_report.py [--noise realistic] [--seeds 3] [--json out.json]

Prints, in process (`tools/closed_loop.py`, `load_source="estimate"`):

1. damping, step, disturbance: settle time and RMS x of the estimate-fed controller against
   the truth-fed one (target: within 6 %), and the estimate's swing-angle and swing-rate RMS
   errors over the metric window (targets 2 deg, 5 deg/s);
2. steady wind 3.5 N and 7 N (`wind_steady`, `wind_steady_7n`): the steady position offset,
   the mean |x| over the last 5 s (target 0.02 m; the truth-fed NMPC without the estimate's
   force shows today's offset), with the sensors' noise and without it (the noise includes
   the position fix's own slow wander, which no controller can see);
3. the load's mass +30 % at 5 s (`mass_step`): how long the hover-thrust estimate takes to
   come, and stay, within 2 % of the new hover thrust (target 3 s), and the largest height
   error after the step (target 0.1 m);
4. in 3-D (`--only wind3d`, not in the default set: nmpc3d compiles for minutes on a first
   run): a steady 3.5 N wind from an unknown direction (`wind_steady_3d`, compass 200 deg,
   heading 30 deg) flown by nmpc3d on the 3-D estimate, the horizontal offset against the
   truth-fed nmpc3d's;
5. in 3-D (`--only comparison3d`, not in the default set either): damping_3d and step_3d,
   nmpc3d on the 3-D estimate (`SpatialEkf`) against the truth-fed nmpc3d, as in 1: settle
   time and RMS position error (the 3-D metrics, `offboard.summary.build_summary3`), and
   the estimate's swing errors over the metric window: the angle between the estimated and
   the true cable direction, and the cable direction's rate error |dq_est - dq_true|;
6. the estimator's time per update (median and p99; target median 0.2 ms), the wall time
   around the load source's update as the loop measures it, with the CPU time of the same
   calls beside it and the load average the machine had during the run.

With `--seeds N` every estimate-fed flight is flown with N noise seeds and the figures are
the median over them (with the worst beside it). Exit codes: 0 when every figure was
computed (met or not: the table marks each), 1 when a flight failed, 2 for a bad command
line, 3 for a bad parameter file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.output_paths import OutputPathError, check_output_file
from offboard.controller_api import Controller
from offboard.controllers import CONTROLLER_NAMES, make_controller, make_controller3d
from plant_sim.sensors import NOISE_LEVELS
from slung_load_model import ModelError, Params, load_params, load_scenario
from slung_load_model.layout3d import S3, angles_to_exact

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop import ClosedLoopResult, run_closed_loop
    from .closed_loop3d import ClosedLoop3dResult, run_closed_loop3d
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop import ClosedLoopResult, run_closed_loop
    from closed_loop3d import ClosedLoop3dResult, run_closed_loop3d

COMPARED_SCENARIOS = ("damping", "step", "disturbance")
COMPARED_SCENARIOS_3D = ("damping_3d", "step_3d")
WIND_SCENARIOS = (("wind_steady", 3.5), ("wind_steady_7n", 7.0))
MASS_SCENARIO = "mass_step"
WIND3D_SCENARIO = "wind_steady_3d"
TARGETS = {
    "ratio_pct": 6.0,
    "phi_rms_deg": 2.0,
    "omega_rms_deg_s": 5.0,
    "offset_m": 0.02,
    "hover_within_s": 3.0,
    "hover_pct": 2.0,
    "height_error_m": 0.1,
    "median_ms": 0.2,
}
STEADY_TAIL_S = 5.0


@dataclass(frozen=True)
class ComparisonRow:
    scenario: str
    truth_settle_s: float | None
    estimate_settle_s: float | None  # median over seeds
    truth_rms_x_m: float
    estimate_rms_x_m: float
    phi_rms_error_deg: float
    omega_rms_error_deg_s: float
    phi_rms_error_worst_deg: float
    omega_rms_error_worst_deg_s: float


@dataclass(frozen=True)
class WindRow:
    scenario: str
    force_n: float
    truth_offset_m: float  # the truth-fed NMPC, no disturbance in its prediction (today)
    estimate_offset_m: float  # on the estimate, sensors without noise
    estimate_noisy_offset_m: float  # on the estimate, with the sensors' noise (median)


@dataclass(frozen=True)
class MassRow:
    true_hover_n: float
    hover_within_s: float | None  # after the step; None: never within 2 % to the end
    height_error_m: float  # max |z - z_ref| after the step, on the estimate
    truth_height_error_m: float  # the truth-fed NMPC with the nominal hover (today)


@dataclass(frozen=True)
class Wind3dRow:
    scenario: str
    truth_offset_m: float  # horizontal, the truth-fed nmpc3d (no disturbance in its prediction)
    estimate_offset_m: float  # horizontal, nmpc3d on the 3-D estimate with noise (median)
    estimate_vertical_m: float


@dataclass(frozen=True)
class Comparison3dRow:
    scenario: str
    truth_settle_s: float | None
    estimate_settle_s: float | None  # median over seeds
    truth_rms_m: float
    estimate_rms_m: float
    angle_rms_error_deg: float  # between the estimated and the true cable direction
    rate_rms_error_deg_s: float  # |dq_est - dq_true|, the cable direction's rate
    angle_rms_error_worst_deg: float
    rate_rms_error_worst_deg_s: float


@dataclass(frozen=True)
class Report:
    controller: str
    noise: str
    seeds: int
    comparison: list[ComparisonRow]
    wind: list[WindRow]
    mass: MassRow | None
    wind3d: Wind3dRow | None
    median_update_ms: float
    p99_update_ms: float
    comparison3d: list[Comparison3dRow] = field(default_factory=list)
    median_update_cpu_ms: float = math.nan
    load_average: tuple[float, float] = (math.nan, math.nan)  # 1-min at the start and the end


def _window(r: ClosedLoopResult) -> Any:
    w = r.scenario.metric_window
    return (r.t_s >= w.start_s) & (r.t_s <= w.end_s)


def swing_errors(r: ClosedLoopResult) -> tuple[float, float]:
    """RMS of the estimate's swing angle and rate errors over the metric window [deg, deg/s]."""
    assert r.est_states is not None
    w = _window(r)
    dphi = np.remainder(r.est_states[w, 4] - r.states[w, 4] + math.pi, 2 * math.pi) - math.pi
    dom = r.est_states[w, 5] - r.states[w, 5]
    return (
        math.degrees(float(np.sqrt(np.mean(dphi**2)))),
        math.degrees(float(np.sqrt(np.mean(dom**2)))),
    )


def swing_errors3(r: ClosedLoop3dResult) -> tuple[float, float]:
    """RMS over the metric window of the angle between the estimated and the true cable
    direction [deg] and of the cable direction's rate error |dq_est - dq_true| [deg/s]."""
    assert r.est_states is not None
    w = r.scenario.metric_window
    inside = np.nonzero((r.t_s >= w.start_s) & (r.t_s <= w.end_s))[0]
    est = np.array([angles_to_exact(r.est_states[k]) for k in inside])
    q_true = r.states3[inside][:, S3.QX : S3.QZ + 1]
    q_true = q_true / np.linalg.norm(q_true, axis=1)[:, None]
    q_est = est[:, S3.QX : S3.QZ + 1]
    cos = np.clip(np.sum(q_est * q_true, axis=1), -1.0, 1.0)
    angle = np.arccos(cos)
    rate = np.linalg.norm(
        est[:, S3.QDX : S3.QDZ + 1] - r.states3[inside][:, S3.QDX : S3.QDZ + 1], axis=1
    )
    return (
        math.degrees(float(np.sqrt(np.mean(angle**2)))),
        math.degrees(float(np.sqrt(np.mean(rate**2)))),
    )


def steady_offset_m(r: ClosedLoopResult) -> float:
    """|mean x - x_ref| over the last STEADY_TAIL_S of the flight (the plant's truth)."""
    tail = r.t_s >= r.t_s[-1] - STEADY_TAIL_S
    return abs(float(np.mean(r.states[tail, 0] - r.x_ref_m[tail])))


def hover_settle_s(r: ClosedLoopResult, t_change_s: float, true_hover_n: float) -> float | None:
    """Seconds after `t_change_s` from which the hover estimate stays within 2 % of the truth
    (None: it is outside at the end)."""
    assert r.est_hover_thrust_n is not None
    after = np.nonzero(r.t_s >= t_change_s)[0]
    bad = np.abs(r.est_hover_thrust_n[after] - true_hover_n) > 0.01 * TARGETS["hover_pct"] * (
        true_hover_n
    )
    if not bad.any():
        return 0.0
    last_bad = int(after[np.nonzero(bad)[0][-1]])
    if last_bad + 1 >= r.t_s.size:
        return None
    return float(r.t_s[last_bad + 1] - t_change_s)


def _median(values: Sequence[float | None]) -> float | None:
    finite = [v for v in values if v is not None]
    if len(values) - len(finite) > len(values) // 2:  # most never settled: neither does it
        return None
    return float(np.median(finite)) if finite else None


ComparisonFigures = tuple[float | None, float | None, float, float, float, float, float, float]


def _comparison_figures(
    truth: ClosedLoopResult | ClosedLoop3dResult,
    estimates: Sequence[ClosedLoopResult | ClosedLoop3dResult],
    errors: Sequence[tuple[float, float]],
) -> ComparisonFigures:
    """A comparison row's figures, in the rows' field order: settle truth / estimate, RMS
    truth / estimate, angle and rate errors (medians over the seeds), then their worst."""
    summaries = [r.summary().metrics for r in estimates]
    tm = truth.summary().metrics
    return (
        tm.settle_5deg_s,
        _median([m.settle_5deg_s for m in summaries]),
        float(tm.rms_x_m or math.nan),
        float(np.median([m.rms_x_m or math.nan for m in summaries])),
        float(np.median([e[0] for e in errors])),
        float(np.median([e[1] for e in errors])),
        max(e[0] for e in errors),
        max(e[1] for e in errors),
    )


def build_report(
    params: Params,
    controller_name: str = "nmpc",
    *,
    noise: str = "realistic",
    seeds: int = 1,
    duration_s: float | None = None,
    scenarios: Sequence[str] = COMPARED_SCENARIOS,
    wind: bool = True,
    mass: bool = True,
    wind3d: bool = False,
    scenarios3d: Sequence[str] = (),
    progress: Callable[[str], None] | None = None,
) -> Report:
    """Fly every figure's flights (see the module docstring)."""
    load_start = os.getloadavg()[0]
    controller: Controller = make_controller(controller_name, params)
    say = progress or (lambda _text: None)
    update_s: list[float] = []
    update_cpu_s: list[float] = []

    def fly(scenario: str, source: str, seed: int = 0, **kw: Any) -> ClosedLoopResult:
        say(f"{scenario}: {source}" + (f" (seed {seed})" if source == "estimate" else ""))
        r = run_closed_loop(
            params,
            load_scenario(scenario),
            controller_name,
            duration_s=duration_s,
            controller=controller,
            load_source=source,
            sensor_noise=kw.pop("sensor_noise", noise),
            seed=seed,
            **kw,
        )
        update_s.extend(r.est_update_s)
        update_cpu_s.extend(r.est_update_cpu_s)
        return r

    rows = []
    for name in scenarios:
        truth = fly(name, "truth")
        estimates = [fly(name, "estimate", seed) for seed in range(seeds)]
        errors = [swing_errors(r) for r in estimates]
        rows.append(ComparisonRow(name, *_comparison_figures(truth, estimates, errors)))
    wind_rows = []
    if wind:
        for name, force in WIND_SCENARIOS:
            truth = fly(name, "truth")
            clean = fly(name, "estimate", sensor_noise="none")
            noisy = [fly(name, "estimate", seed) for seed in range(seeds)]
            wind_rows.append(
                WindRow(
                    scenario=name,
                    force_n=force,
                    truth_offset_m=steady_offset_m(truth),
                    estimate_offset_m=steady_offset_m(clean),
                    estimate_noisy_offset_m=float(np.median([steady_offset_m(r) for r in noisy])),
                )
            )
    mass_row = None
    if mass:
        scenario = load_scenario(MASS_SCENARIO)
        change = scenario.plant_changes[0]
        p = params.physics
        true_hover = (p.vehicle_mass_kg + change.load_mass_kg) * p.gravity_m_s2
        truth = fly(MASS_SCENARIO, "truth")
        noisy = [fly(MASS_SCENARIO, "estimate", seed) for seed in range(seeds)]

        def height_error(r: ClosedLoopResult) -> float:
            after = r.t_s >= change.t_s
            z_ref = np.array([scenario.reference_at(float(t))[1] for t in r.t_s[after]])
            return float(np.max(np.abs(r.states[after, 1] - z_ref)))

        mass_row = MassRow(
            true_hover_n=true_hover,
            hover_within_s=_median([hover_settle_s(r, change.t_s, true_hover) for r in noisy]),
            height_error_m=float(np.median([height_error(r) for r in noisy])),
            truth_height_error_m=height_error(truth),
        )
    wind3d_row = None
    rows3: list[Comparison3dRow] = []
    if wind3d or scenarios3d:
        controller3d = make_controller3d("nmpc3d", params)

        def fly3d(scenario: str, source: str, seed: int = 0) -> ClosedLoop3dResult:
            say(
                f"{scenario}: nmpc3d on the {source}"
                + (f" (seed {seed})" if source == "estimate" else "")
            )
            r = run_closed_loop3d(
                params,
                load_scenario(scenario),
                "nmpc3d",
                duration_s=duration_s,
                controller=controller3d,
                load_source=source,
                sensor_noise=noise,
                seed=seed,
            )
            update_s.extend(r.est_update_s)
            update_cpu_s.extend(r.est_update_cpu_s)
            return r

        for name in scenarios3d:
            truth3 = fly3d(name, "truth")
            estimates3 = [fly3d(name, "estimate", seed) for seed in range(seeds)]
            errors3 = [swing_errors3(r) for r in estimates3]
            rows3.append(Comparison3dRow(name, *_comparison_figures(truth3, estimates3, errors3)))

        def offset3(r: ClosedLoop3dResult) -> tuple[float, float]:
            tail = r.t_s >= r.t_s[-1] - STEADY_TAIL_S
            mean = np.mean(r.states3[tail, :3] - r.p_ref_m[tail], axis=0)
            return float(np.hypot(mean[0], mean[1])), abs(float(mean[2]))

        if wind3d:
            noisy3 = [offset3(fly3d(WIND3D_SCENARIO, "estimate", seed)) for seed in range(seeds)]
            wind3d_row = Wind3dRow(
                scenario=WIND3D_SCENARIO,
                truth_offset_m=offset3(fly3d(WIND3D_SCENARIO, "truth"))[0],
                estimate_offset_m=float(np.median([o[0] for o in noisy3])),
                estimate_vertical_m=float(np.median([o[1] for o in noisy3])),
            )
    times_ms = 1000.0 * np.asarray(update_s) if update_s else np.array([math.nan])
    cpu_ms = 1000.0 * np.asarray(update_cpu_s) if update_cpu_s else np.array([math.nan])
    return Report(
        controller=controller_name,
        noise=noise,
        seeds=seeds,
        comparison=rows,
        wind=wind_rows,
        mass=mass_row,
        wind3d=wind3d_row,
        median_update_ms=float(np.median(times_ms)),
        p99_update_ms=float(np.percentile(times_ms, 99)),
        comparison3d=rows3,
        median_update_cpu_ms=float(np.median(cpu_ms)),
        load_average=(load_start, os.getloadavg()[0]),
    )


def _mark(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def _ratio_pct(estimate: float | None, truth: float | None) -> float | None:
    """How much worse (+) or better (-) the estimate-fed figure is [%]; 0 when both are 0."""
    if estimate is None or truth is None:
        return None
    if truth == 0.0:
        return 0.0 if estimate == 0.0 else None
    return 100.0 * (estimate - truth) / truth


def within_target(estimate: float | None, truth: float | None) -> bool:
    """The estimate-fed figure is no more than TARGETS["ratio_pct"] worse than the truth-fed
    one (better counts: the estimate-fed NMPC is offset-free, the truth-fed one is not). A
    settle time that is None on both sides (never settled) does not pass."""
    diff = _ratio_pct(estimate, truth)
    return diff is not None and diff <= TARGETS["ratio_pct"]


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "n/a" if v is None or not math.isfinite(v) else format(v, spec)


def format_report(rep: Report) -> str:
    t = TARGETS
    lines = [
        f"Estimator report: {rep.controller} on the estimate (no load sensor, sensor noise "
        f"{rep.noise!r}, median of {rep.seeds} seed(s)) vs the same controller on the truth",
    ]
    if rep.comparison:
        lines += [
            "",
            "| scenario | settle truth / est [s] | worse by | RMS x truth / est [m] | worse by "
            "| phi err RMS [deg] | omega err RMS [deg/s] |",
            "|---|---|---|---|---|---|---|",
        ]
    for r in rep.comparison:
        ds = _ratio_pct(r.estimate_settle_s, r.truth_settle_s)
        dx = _ratio_pct(r.estimate_rms_x_m, r.truth_rms_x_m)
        settle_ok = within_target(r.estimate_settle_s, r.truth_settle_s)
        lines.append(
            f"| {r.scenario} | {_fmt(r.truth_settle_s, '.2f')} / "
            f"{_fmt(r.estimate_settle_s, '.2f')} | {_fmt(ds, '+.1f')} % {_mark(settle_ok)} | "
            f"{_fmt(r.truth_rms_x_m)} / {_fmt(r.estimate_rms_x_m)} | {_fmt(dx, '+.1f')} % "
            f"{_mark(within_target(r.estimate_rms_x_m, r.truth_rms_x_m))} | "
            f"{_fmt(r.phi_rms_error_deg, '.2f')} (worst {_fmt(r.phi_rms_error_worst_deg, '.2f')})"
            f" {_mark(r.phi_rms_error_deg <= t['phi_rms_deg'])} | "
            f"{_fmt(r.omega_rms_error_deg_s, '.2f')} (worst "
            f"{_fmt(r.omega_rms_error_worst_deg_s, '.2f')}) "
            f"{_mark(r.omega_rms_error_deg_s <= t['omega_rms_deg_s'])} |"
        )
    if rep.wind:
        lines += [
            "",
            "| steady wind | offset today (truth-fed, no estimate) [m] | on the estimate, "
            "no noise [m] | on the estimate, with noise [m] |",
            "|---|---|---|---|",
        ]
        for w in rep.wind:
            lines.append(
                f"| {w.force_n:.1f} N | {w.truth_offset_m:.3f} | {w.estimate_offset_m:.3f} "
                f"{_mark(w.estimate_offset_m <= t['offset_m'])} | "
                f"{w.estimate_noisy_offset_m:.3f} "
                f"{_mark(w.estimate_noisy_offset_m <= t['offset_m'])} |"
            )
    if rep.mass is not None:
        m = rep.mass
        within = m.hover_within_s
        lines += [
            "",
            f"payload mass +30 % at 5 s: hover thrust {m.true_hover_n:.2f} N; estimate within "
            f"2 % after {_fmt(within, '.2f')} s "
            f"{_mark(within is not None and within <= t['hover_within_s'])}; largest height "
            f"error {m.height_error_m:.3f} m {_mark(m.height_error_m <= t['height_error_m'])} "
            f"(truth-fed NMPC with the nominal hover thrust: {m.truth_height_error_m:.3f} m)",
        ]
    if rep.wind3d is not None:
        w3 = rep.wind3d
        lines += [
            "",
            f"3-D steady wind 3.5 N from an unknown direction ({w3.scenario}, nmpc3d): "
            f"horizontal offset on the estimate {w3.estimate_offset_m:.3f} m "
            f"{_mark(w3.estimate_offset_m <= t['offset_m'])} (vertical "
            f"{w3.estimate_vertical_m:.3f} m), truth-fed today {w3.truth_offset_m:.3f} m",
        ]
    if rep.comparison3d:
        lines += [
            "",
            "| 3-D scenario (nmpc3d) | settle truth / est [s] | worse by | RMS pos truth / est "
            "[m] | worse by | cable angle err RMS [deg] | cable rate err RMS [deg/s] |",
            "|---|---|---|---|---|---|---|",
        ]
    for r3 in rep.comparison3d:
        ds3 = _ratio_pct(r3.estimate_settle_s, r3.truth_settle_s)
        dx3 = _ratio_pct(r3.estimate_rms_m, r3.truth_rms_m)
        lines.append(
            f"| {r3.scenario} | {_fmt(r3.truth_settle_s, '.2f')} / "
            f"{_fmt(r3.estimate_settle_s, '.2f')} | {_fmt(ds3, '+.1f')} % "
            f"{_mark(within_target(r3.estimate_settle_s, r3.truth_settle_s))} | "
            f"{_fmt(r3.truth_rms_m)} / {_fmt(r3.estimate_rms_m)} | {_fmt(dx3, '+.1f')} % "
            f"{_mark(within_target(r3.estimate_rms_m, r3.truth_rms_m))} | "
            f"{_fmt(r3.angle_rms_error_deg, '.2f')} (worst "
            f"{_fmt(r3.angle_rms_error_worst_deg, '.2f')}) "
            f"{_mark(r3.angle_rms_error_deg <= t['phi_rms_deg'])} | "
            f"{_fmt(r3.rate_rms_error_deg_s, '.2f')} (worst "
            f"{_fmt(r3.rate_rms_error_worst_deg_s, '.2f')}) "
            f"{_mark(r3.rate_rms_error_deg_s <= t['omega_rms_deg_s'])} |"
        )
    lines += [
        "",
        f"estimator time per update: median {rep.median_update_ms:.3f} ms "
        f"{_mark(rep.median_update_ms <= t['median_ms'])}, p99 {rep.p99_update_ms:.3f} ms "
        f"(wall time around the load source's update in the loop; CPU time median "
        f"{rep.median_update_cpu_ms:.3f} ms; load average {rep.load_average[0]:.1f} at the "
        f"start, {rep.load_average[1]:.1f} at the end, {os.cpu_count()} CPUs)",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="slung-estimation-report",
        description=(
            "Fly the NMPC on the state estimate (no load sensor, sensor noise) against the "
            "same NMPC on the plant's truth, and print the estimator's figures: settle time "
            "and RMS x ratios, swing-angle and rate estimate errors, steady-wind offsets, the "
            "payload mass step, the estimator's time per update (docs/estimation.md)."
        ),
    )
    ap.add_argument("--controller", choices=CONTROLLER_NAMES, default="nmpc")
    ap.add_argument("--params", default=None, help="parameter file or preset (default paper)")
    ap.add_argument(
        "--noise",
        choices=tuple(NOISE_LEVELS),
        default="realistic",
        help="the sensors' noise level (plant_sim/sensors.py; default realistic)",
    )
    ap.add_argument("--seeds", type=int, default=1, help="noise seeds per flight (default 1)")
    ap.add_argument(
        "--duration", type=float, default=None, help="seconds per flight (default: scenario's)"
    )
    ap.add_argument(
        "--only",
        choices=("comparison", "wind", "mass", "wind3d", "comparison3d"),
        action="append",
        help="only these figures (repeatable; default comparison, wind and mass; wind3d "
        "and comparison3d (damping_3d, step_3d) fly nmpc3d, whose first compile takes "
        "minutes)",
    )
    ap.add_argument(
        "--scenario3d",
        choices=COMPARED_SCENARIOS_3D,
        action="append",
        help="with --only comparison3d: only these 3-D scenarios (repeatable; default both)",
    )
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.seeds < 1 or (args.duration is not None and args.duration <= 0):
        print("estimation_report.py: --seeds and --duration must be positive", file=sys.stderr)
        return ExitCode.USAGE
    try:
        params = load_params(args.params)
    except ModelError as exc:
        print(f"estimation_report.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    if args.json:
        try:
            check_output_file(Path(args.json), "--json")
        except OutputPathError as exc:
            print(f"estimation_report.py: error: {exc}", file=sys.stderr)
            return ExitCode.FILE
    only = set(args.only or ("comparison", "wind", "mass"))

    def progress(text: str) -> None:
        if not args.quiet:
            print(f"  flying {text}", file=sys.stderr, flush=True)

    try:
        rep = build_report(
            params,
            args.controller,
            noise=args.noise,
            seeds=args.seeds,
            duration_s=args.duration,
            scenarios=COMPARED_SCENARIOS if "comparison" in only else (),
            wind="wind" in only,
            mass="mass" in only,
            wind3d="wind3d" in only,
            scenarios3d=(args.scenario3d or COMPARED_SCENARIOS_3D)
            if "comparison3d" in only
            else (),
            progress=progress,
        )
    except (FloatingPointError, ArithmeticError) as exc:
        print(f"estimation_report.py: a flight failed: {exc}", file=sys.stderr)
        return ExitCode.FAILED
    print(format_report(rep))
    if args.json:
        Path(args.json).write_text(json.dumps(asdict(rep), indent=2) + "\n")
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
