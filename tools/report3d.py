"""The 3-D figures of issue 11, flown in process and printed (`paper_report.py --3d`).

    python tools/paper_report.py --3d --out report3d/ [--params tuned] [--rate 50]

Two tables (`three_d.md`, numbers in `results3d.json`):

1. **The 3-D scenarios** (damping_3d, figure8, step_3d, wind_3d) flown by nmpc3d, mpc3d and
   lqr3d on the 3-D plant (`closed_loop3d.py`: rigid body, rotors, inner loops at 1 kHz), with
   the issue's figures checked against the numbers: damping_3d, nmpc3d: the swing under 5 deg
   for good within 3.0 s, mpc3d at least twice as long; figure8, nmpc3d: RMS horizontal
   error <= 0.10 m and swing <= 5 deg over the metric window (the second and later laps).
2. **The planar system as the special case**: each planar scenario flown by the planar nmpc
   on the planar plant and by nmpc3d on the 3-D plant in the x-z plane, their metrics side
   by side and the relative difference (the issue: within 1 %).

Both loops run in float64 (no wire rounding), at one control rate, with one parameter preset
for every cell (the report says which). Figures: one PNG per 3-D scenario (top view and swing
magnitude of every controller). Performance figures are printed, never asserted.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mavlink_bridge.exit_codes import ExitCode
from offboard.summary import RunSummary
from slung_load_model import Params, Scenario, load_scenario

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop import run_closed_loop
    from .closed_loop3d import ClosedLoop3dResult, IdentityWire3d, run_closed_loop3d
    from .plot3d import swing_deg
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop import run_closed_loop
    from closed_loop3d import ClosedLoop3dResult, IdentityWire3d, run_closed_loop3d
    from plot3d import swing_deg

SCENARIOS3D = ("damping_3d", "figure8", "step_3d", "wind_3d")
CONTROLLERS3D = ("nmpc3d", "mpc3d", "lqr3d")
PLANAR_SCENARIOS = ("disturbance", "step", "damping")
PLANAR_PAIR = ("nmpc", "nmpc3d")
# the planar metrics compared between the planar nmpc and nmpc3d in the plane
COMPARED = (
    "rms_x_m", "rms_phi_dev_deg", "rms_theta_deg", "ce_deg_s", "settle_5deg_s",
    "max_abs_x_m", "max_abs_phi_deg",
)  # fmt: skip
# nmpc3d on a 3-D plant without the rotors' reaction torque: the planar plant exactly
NO_TORQUE = "nmpc3d_k0"
NO_TORQUE_REL = 1e-6  # the solvers' tolerance
REL_TOLERANCE = 0.01  # the issue's 1 %
ON_OWN_SCALE = ("ce_deg_s", "settle_5deg_s")  # compared with their own tolerances (_floor)
ABS_FLOOR = 1e-6  # metrics that are ~0 in both (e.g. no swing): compared absolutely
DAMPING_SETTLE_TARGET_S = 3.0
MPC_SETTLE_RATIO = 2.0
FIGURE8_RMS_XY_TARGET_M = 0.10
FIGURE8_SWING_TARGET_DEG = 5.0
TOP_MARGIN_M = 2.0  # the top view: the reference's extent and this much around it


@dataclass(frozen=True)
class Cell:
    scenario: str
    controller: str
    summary: RunSummary
    wall_s: float
    trace: ClosedLoop3dResult | None  # the 3-D flights, for the figures


def fly_cells(
    params: Params, rate_hz: float, say: Callable[[str], None], duration_s: float | None = None
) -> list[Cell]:
    """Every cell of both tables, in process."""
    cells: list[Cell] = []
    jobs = [(s, c) for s in SCENARIOS3D for c in CONTROLLERS3D]
    jobs += [(s, c) for s in PLANAR_SCENARIOS for c in (*PLANAR_PAIR, NO_TORQUE)]
    no_torque = params.replace(airframe={"rotor_torque_coeff_n_m_s2": 0.0})
    for k, (name, controller) in enumerate(jobs, start=1):
        scenario = load_scenario(name)
        wall0 = time.perf_counter()
        trace: ClosedLoop3dResult | None = None
        if controller == NO_TORQUE:
            summary = run_closed_loop3d(
                params, scenario, "nmpc3d", duration_s=duration_s, rate_hz=rate_hz,
                plant_params=no_torque, wire=IdentityWire3d(),
            ).summary()  # fmt: skip
        elif controller in CONTROLLERS3D:
            trace = run_closed_loop3d(
                params, scenario, controller, duration_s=duration_s, rate_hz=rate_hz,
                wire=IdentityWire3d(),
            )  # fmt: skip
            summary = trace.summary()
        else:
            summary = run_closed_loop(
                params, scenario, controller, duration_s=duration_s, rate_hz=rate_hz,
                wire=False,
            ).summary()  # fmt: skip
        wall = time.perf_counter() - wall0
        m = summary.metrics
        say(
            f"  [{k}/{len(jobs)}] {name}/{controller}: RMS xy {_fmt(m.rms_xy_m, '.3f')} m, "
            f"max xy error {_fmt(max_xy_error_m(trace, summary), '.3f')} m, "
            f"max swing {_fmt(m.max_swing_deg)} deg, swing settle {_fmt(m.swing_settle_s)} s, "
            f"failures {summary.solver.failures}, solve median {_fmt(summary.solver.median_ms)}"
            f" ms ({wall:.0f} s)"
        )
        cells.append(Cell(name, controller, summary, wall, trace))
    return cells


def max_xy_error_m(trace: ClosedLoop3dResult | None, summary: RunSummary) -> float | None:
    """The largest horizontal distance from the reference over the metric window (the summary
    holds its RMS only); None without a trace or a window."""
    m = summary.metrics
    if trace is None or m.window_start_s is None or m.window_end_s is None:
        return None
    inside = (trace.t_s >= m.window_start_s - 1e-9) & (trace.t_s <= m.window_end_s + 1e-9)
    if not np.any(inside):
        return None
    error = trace.states3[inside, :2] - trace.p_ref_m[inside, :2]
    return float(np.max(np.linalg.norm(error, axis=1)))


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def _find(cells: Sequence[Cell], scenario: str, controller: str) -> Cell | None:
    return next((c for c in cells if (c.scenario, c.controller) == (scenario, controller)), None)


def _agree(a: float | None, b: float | None, floor: float) -> tuple[bool, float | None]:
    """(within the tolerance, relative difference) of two metrics."""
    if a is None or b is None:
        return a is None and b is None, None
    diff = abs(b - a)
    rel = diff / abs(a) if a else (0.0 if diff == 0.0 else math.inf)
    return diff <= REL_TOLERANCE * abs(a) + floor, rel


def _floor(key: str, cell: Cell, rate_hz: float) -> float:
    """The absolute part of a metric's tolerance: a settle time is a sample time (one control
    period apart is the same); CE is a signed integral that nearly cancels, compared within
    1 % of its integrand's scale (RMS theta x the window flown)."""
    if key == "settle_5deg_s":
        return ABS_FLOOR + 1.0 / rate_hz
    m = cell.summary.metrics
    if key == "ce_deg_s" and m.rms_theta_deg is not None and m.window_start_s is not None:
        span = min(m.window_end_s or 0.0, cell.summary.duration_s) - m.window_start_s
        return ABS_FLOOR + REL_TOLERANCE * m.rms_theta_deg * max(span, 0.0)
    return ABS_FLOOR


def swing_on_the_curve_deg(scenario: Scenario, params: Params, samples: int = 4096) -> float:
    """The largest swing of the load when the vehicle follows a periodic trajectory exactly:
    the steady periodic response of the linear pendulum (swing damping included) to the
    pivot's acceleration, per horizontal axis, phi'' + alpha phi' + (g / l) phi = -a / l. No
    controller that tracks the curve closely can swing less (docs/three-d.md)."""
    if scenario.trajectory is None:
        return math.nan
    ph = params.physics
    period = scenario.trajectory.period_s
    t = np.arange(samples) * period / samples
    p, _ = scenario.trajectory(t)
    omega = 2.0 * math.pi / period * np.arange(samples // 2 + 1)
    angles = []
    for axis in (0, 1):
        acc = -(omega**2) * np.fft.rfft(p[:, axis])
        gain = -1.0 / (ph.cable_length_m * (ph.gravity_m_s2 / ph.cable_length_m - omega**2
                                            + 1j * ph.swing_damping_per_s * omega))  # fmt: skip
        angles.append(np.fft.irfft(gain * acc, n=samples))
    return float(np.degrees(np.max(np.hypot(*angles))))


@dataclass(frozen=True)
class Figure8TradeOff:
    """Why figure8's two targets (RMS xy <= 0.10 m, swing <= 5 deg) cannot both hold: the
    linear pendulum's swing is linear in the vehicle's path, so following the curve exactly
    swings the load `on_curve_deg`; the curve scaled about its centre by
    `scale = 5 deg / on_curve_deg` swings exactly 5 deg but is `scaled_rms_m` (RMS) from the
    curve; an error of 0.10 m RMS at the lap's first / second harmonic (the curve's own
    frequencies) moves the swing by at most `per_harmonic_deg`, less than the
    `on_curve_deg - 5` needed."""

    on_curve_deg: float
    quasi_static_deg: float  # atan(max |a| / g): the vehicle's peak acceleration alone
    scale: float
    scaled_rms_m: float
    per_harmonic_deg: tuple[float, float]


def figure8_trade_off(scenario: Scenario, params: Params, samples: int = 4096) -> Figure8TradeOff:
    """The numbers of `Figure8TradeOff` for a periodic trajectory scenario."""
    ph = params.physics
    on_curve = swing_on_the_curve_deg(scenario, params, samples)
    assert scenario.trajectory is not None
    period = scenario.trajectory.period_s
    t = np.arange(samples) * period / samples
    p, _ = scenario.trajectory(t)
    xy = p[:, 0:2] - p[:, 0:2].mean(axis=0)
    omega = 2.0 * math.pi / period * np.arange(samples // 2 + 1)
    acc = np.stack([np.fft.irfft(-(omega**2) * np.fft.rfft(xy[:, k]), n=samples)
                    for k in (0, 1)], axis=1)  # fmt: skip
    quasi = math.degrees(math.atan(float(np.max(np.hypot(acc[:, 0], acc[:, 1]))) / ph.gravity_m_s2))
    scale = FIGURE8_SWING_TARGET_DEG / on_curve
    scaled_rms = (1.0 - scale) * float(np.sqrt(np.mean(np.sum(xy**2, axis=1))))
    gains = []
    for k in (1, 2):
        w = 2.0 * math.pi * k / period
        g = w**2 / abs(ph.cable_length_m * complex(ph.gravity_m_s2 / ph.cable_length_m - w**2,
                                                    ph.swing_damping_per_s * w))  # fmt: skip
        gains.append(math.degrees(g * FIGURE8_RMS_XY_TARGET_M * math.sqrt(2.0)))
    return Figure8TradeOff(on_curve, quasi, scale, scaled_rms, (gains[0], gains[1]))


def trade_off_lines(tr: Figure8TradeOff) -> list[str]:
    """The physics argument, in words and numbers (printed and in three_d.md)."""
    need = tr.on_curve_deg - FIGURE8_SWING_TARGET_DEG
    return [
        f"figure8: a vehicle that follows the curve exactly swings its load up to "
        f"**{tr.on_curve_deg:.2f} deg** (the steady periodic response of the linear pendulum "
        f"to the curve's acceleration, `report3d.swing_on_the_curve_deg`; the quasi-static "
        f"tilt of the peak acceleration alone, atan(max |a| / g), is "
        f"{tr.quasi_static_deg:.2f} deg), against the 5 deg target.",
        f"The swing is linear in the vehicle's path: the curve scaled by {tr.scale:.3f} about "
        f"its centre swings 5 deg, and is {tr.scaled_rms_m:.3f} m RMS from the curve "
        f"(the RMS target: {FIGURE8_RMS_XY_TARGET_M:.2f} m). An error of "
        f"{FIGURE8_RMS_XY_TARGET_M:.2f} m RMS at the lap's first or second harmonic moves "
        f"the swing by at most {tr.per_harmonic_deg[0]:.2f} / {tr.per_harmonic_deg[1]:.2f} "
        f"deg, less than the {need:.2f} deg needed: the two targets (RMS <= 0.10 m, swing <= "
        "5 deg) cannot both hold on this curve.",
    ]


def figure_checks(cells: Sequence[Cell], rate_hz: float) -> dict[str, dict[str, Any]]:
    """The issue's figures, each with its measured value and whether it is reached."""
    out: dict[str, dict[str, Any]] = {}
    nd, md = _find(cells, "damping_3d", "nmpc3d"), _find(cells, "damping_3d", "mpc3d")
    if nd is not None:
        s = nd.summary.metrics.swing_settle_s
        out["damping_3d nmpc3d swing < 5 deg for good within 3.0 s"] = {
            "value": s, "met": s is not None and s <= DAMPING_SETTLE_TARGET_S,
        }  # fmt: skip
        if md is not None and s is not None:
            sm = md.summary.metrics.swing_settle_s
            # never settled within the run: at least as long as the run after the event
            lower = sm if sm is not None else md.summary.duration_s
            out["damping_3d mpc3d settles at least 2x later than nmpc3d"] = {
                "value": lower, "never_settled": sm is None,
                "met": lower >= MPC_SETTLE_RATIO * s,
            }  # fmt: skip
    nf = _find(cells, "figure8", "nmpc3d")
    if nf is not None:
        m = nf.summary.metrics
        out["figure8 nmpc3d RMS xy <= 0.10 m"] = {
            "value": m.rms_xy_m,
            "met": m.rms_xy_m is not None and m.rms_xy_m <= FIGURE8_RMS_XY_TARGET_M,
        }
        out["figure8 nmpc3d swing <= 5 deg"] = {
            "value": m.max_swing_deg,
            "met": m.max_swing_deg is not None and m.max_swing_deg <= FIGURE8_SWING_TARGET_DEG,
        }
    for name in PLANAR_SCENARIOS:
        a, b = _find(cells, name, PLANAR_PAIR[0]), _find(cells, name, PLANAR_PAIR[1])
        if a is None or b is None:
            continue
        ma, mb = a.summary.metrics, b.summary.metrics
        worst, outside = 0.0, []
        for key in COMPARED:
            va, vb = getattr(ma, key), getattr(mb, key)
            good, rel = _agree(va, vb, _floor(key, a, rate_hz))
            if not good:
                outside.append(f"{key} {_fmt(va, '.4g')} vs {_fmt(vb, '.4g')}")
            if rel is not None and key not in ON_OWN_SCALE:
                worst = max(worst, rel)
        out[f"{name}: nmpc3d in the plane = planar nmpc within 1 %"] = {
            "value": worst, "met": not outside, "outside": outside,
        }  # fmt: skip
        c0 = _find(cells, name, NO_TORQUE)
        if c0 is not None:
            rels = [
                _agree(getattr(ma, k), getattr(c0.summary.metrics, k), 0.0)[1] for k in COMPARED
            ]
            worst0 = max((r for r in rels if r is not None), default=0.0)
            out[f"{name}: nmpc3d, plant without rotor torque (k = 0) = planar nmpc within 1e-6"] = {
                "value": worst0, "met": worst0 <= NO_TORQUE_REL,
            }  # fmt: skip
    return out


def tables_markdown(
    cells: Sequence[Cell], note: str, rate_hz: float, trade_off: Figure8TradeOff | None = None
) -> str:
    lines = [
        "# 3-D figures (issue 11)",
        "",
        note,
        "",
        "## The 3-D scenarios",
        "",
        "RMS xy = RMS horizontal distance from the reference, max xy error = its largest "
        "value and max swing = largest swing "
        "magnitude, all over the scenario's metric window; swing settle = seconds from the "
        "window start until the swing magnitude stays under 5 deg ('n/a': not within the "
        "run). Solve times as the solver reports them (this machine, loaded).",
        "",
        "| scenario | controller | window [s] | RMS xy [m] | max xy error [m] | "
        "max swing [deg] | swing settle [s] | max abs x [m] | failures | "
        "solve median / p99 [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        if c.scenario not in SCENARIOS3D:
            continue
        m, sv = c.summary.metrics, c.summary.solver
        lines.append(
            f"| {c.scenario} | {c.controller} | {_fmt(m.window_start_s, '.0f')}-"
            f"{_fmt(m.window_end_s, '.0f')} | {_fmt(m.rms_xy_m, '.3f')} | "
            f"{_fmt(max_xy_error_m(c.trace, c.summary), '.3f')} | "
            f"{_fmt(m.max_swing_deg)} | {_fmt(m.swing_settle_s)} | {_fmt(m.max_abs_x_m, '.3f')}"
            f" | {sv.failures} | {_fmt(sv.median_ms)} / {_fmt(sv.p99_ms)} |"
        )
    lines += [
        "",
        "## The planar system as the special case",
        "",
        "Each planar scenario flown by the planar nmpc (planar plant) and by nmpc3d (3-D "
        "plant, in the x-z plane), and by nmpc3d on a 3-D plant without the rotors' reaction "
        "torque (k = 0; the planar plant has none). Cells: planar / 3-D (relative "
        "difference). The issue's "
        "1 % applies to each; a settle time within one control period; CE, a signed integral "
        "that nearly cancels, within 1 % of RMS theta x the window.",
        "",
        "| scenario | " + " | ".join(COMPARED) + " |",
        "|---|" + "---|" * len(COMPARED),
    ]
    for name in PLANAR_SCENARIOS:
        a = _find(cells, name, PLANAR_PAIR[0])
        for other, label in ((PLANAR_PAIR[1], "nmpc3d"), (NO_TORQUE, "nmpc3d, k = 0")):
            b = _find(cells, name, other)
            if a is None or b is None:
                continue
            row = []
            for key in COMPARED:
                va, vb = getattr(a.summary.metrics, key), getattr(b.summary.metrics, key)
                _, rel = _agree(va, vb, 0.0)
                shown = "n/a" if rel is None else f"{rel:.2%}" if rel >= 1e-4 else f"{rel:.1e}"
                row.append(f"{_fmt(va, '.4g')} / {_fmt(vb, '.4g')} ({shown})")
            lines.append(f"| {name} ({label}) | " + " | ".join(row) + " |")
    if trade_off is not None:
        for line in trade_off_lines(trade_off):
            lines += ["", line]
    lines += ["", "## The issue's figures", "", "| figure | measured | reached |", "|---|---|---|"]
    for label, check in figure_checks(cells, rate_hz).items():
        value = check["value"]
        if "within 1 %" in label:
            shown = f"worst {value:.2%} (CE, settle on their own scales)"
            if check["outside"]:
                shown += "; outside: " + ", ".join(check["outside"])
        elif "within 1e-6" in label:
            shown = f"worst {value:.1e}"
        else:
            shown = _fmt(value, ".3f")
        if check.get("never_settled"):
            shown = f"not within the run (>= {value:.1f} s)"
        lines.append(f"| {label} | {shown} | {'yes' if check['met'] else 'NO'} |")
    return "\n".join(lines) + "\n"


def planar_case_line(cells: Sequence[Cell]) -> str:
    """The planar special case in one line: the worst relative difference of the compared
    metrics (CE, settle times on their own scales) between the planar nmpc and nmpc3d in the
    plane, with the rotors' reaction torque and without it (k = 0)."""
    parts = []
    for other, label in ((PLANAR_PAIR[1], "with rotor torque"), (NO_TORQUE, "without (k = 0)")):
        worst = 0.0
        for name in PLANAR_SCENARIOS:
            a, b = _find(cells, name, PLANAR_PAIR[0]), _find(cells, name, other)
            if a is None or b is None:
                continue
            for key in COMPARED:
                if key in ON_OWN_SCALE:
                    continue
                rel = _agree(getattr(a.summary.metrics, key), getattr(b.summary.metrics, key),
                             0.0)[1]  # fmt: skip
                worst = max(worst, rel or 0.0)
        parts.append(f"{label}: worst {worst:.2e}")
    return "nmpc3d in the x-z plane vs the planar nmpc, " + "; ".join(parts)


def plot_scenarios(cells: Sequence[Cell], out: Path, cable_m: float) -> list[Path]:
    """One PNG per 3-D scenario: the top view (North up) and the swing magnitude of each
    controller, reference dotted (the project's figure style)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavlink_bridge.replay import style

    paths = []
    for name in SCENARIOS3D:
        traces = [c for c in cells if c.scenario == name and c.trace is not None]
        if not traces:
            continue
        with style.figure_style():
            fig, (top, ax) = plt.subplots(1, 2, figsize=(12, 5), width_ratios=(1.0, 1.4))
            first = traces[0].trace
            assert first is not None
            top.plot(-first.p_ref_m[:, 1], first.p_ref_m[:, 0], label="reference",
                     **style.REFERENCE_LINE)  # fmt: skip
            for c in traces:
                tr = c.trace
                assert tr is not None
                color = style.CONTROLLERS.get(c.controller)
                top.plot(-tr.states3[:, 1], tr.states3[:, 0], color=color, label=c.controller)
                ax.plot(tr.t_s, swing_deg(tr.states3)[0], color=color, label=c.controller)
            # the reference's extent and 2 m around it: a diverging loop leaves the plot
            east_ref, north_ref = -first.p_ref_m[:, 1], first.p_ref_m[:, 0]
            top.set_xlim(float(east_ref.min()) - TOP_MARGIN_M, float(east_ref.max()) + TOP_MARGIN_M)
            top.set_ylim(float(north_ref.min()) - TOP_MARGIN_M,
                         float(north_ref.max()) + TOP_MARGIN_M)  # fmt: skip
            top.set_xlabel("East [m]")
            top.set_ylabel("North [m]")
            top.set_aspect("equal", adjustable="box")
            top.set_title("top view (North up): the vehicle")
            top.legend(loc="upper right")
            w = first.scenario.metric_window
            ax.axvspan(w.start_s, min(w.end_s, float(first.t_s[-1])), color="0.9",
                       label="metric window")  # fmt: skip
            ax.axhspan(0.0, 5.0, color=style.APPLIED, alpha=0.08)
            ax.set_xlabel("t since engagement [s]")
            ax.set_ylabel("swing magnitude [deg]")
            ax.legend(loc="upper right")
            style.mark_engagement(ax)
            fig.suptitle(f"{name}: in-process 3-D flights (cable {cable_m:g} m)")
            fig.tight_layout()
            path = out / f"fig_{name}.png"
            fig.savefig(path)
            plt.close(fig)
            paths.append(path)
    return paths


def run_report3d(
    params: Params, preset: str, out: Path, rate_hz: float, duration_s: float | None = None
) -> int:
    """Fly both tables, write results3d.json, three_d.md and the figures into `out`."""

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    wall0 = time.perf_counter()
    say(f"paper_report --3d: parameters {preset}, {rate_hz:g} Hz, in process")
    cells = fly_cells(params, rate_hz, say, duration_s)
    checks = figure_checks(cells, rate_hz)
    doc = {
        "params": preset,
        "rate_hz": rate_hz,
        "runs": {f"{c.scenario}/{c.controller}": c.summary.to_dict() for c in cells},
        "figures": checks,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "results3d.json").write_text(json.dumps(doc, indent=2, allow_nan=False))
    duration = "each scenario's duration" if duration_s is None else f"{duration_s:g} s"
    note = (
        f"Generated by `python tools/paper_report.py --3d` in process, parameters "
        f"**{preset}**, control at {rate_hz:g} Hz, {duration} per cell, float64."
    )
    trade_off = figure8_trade_off(load_scenario("figure8"), params)
    doc["figure8_swing_on_the_curve_deg"] = trade_off.on_curve_deg
    doc["figure8_trade_off"] = dataclasses.asdict(trade_off)
    (out / "results3d.json").write_text(json.dumps(doc, indent=2, allow_nan=False))
    (out / "three_d.md").write_text(tables_markdown(cells, note, rate_hz, trade_off))
    for line in trade_off_lines(trade_off):
        say("  " + line.replace("**", ""))
    say("  the planar special case: " + planar_case_line(cells))
    for path in plot_scenarios(cells, out, params.physics.cable_length_m):
        say(f"  figure: {path}")
    for label, check in checks.items():
        say(f"  {'MET' if check['met'] else 'NOT MET':8s} {label}: {check['value']}")
    say(f"paper_report --3d: wrote {out / 'three_d.md'}, {out / 'results3d.json'} "
        f"({time.perf_counter() - wall0:.0f} s)")  # fmt: skip
    return ExitCode.OK
