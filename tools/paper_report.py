"""Regenerate the paper's results section: 3 scenarios x 3 controllers, Tables II-IV, Figs 5-7.

    python tools/paper_report.py --out report/ [--via mavlink] [--jobs 2]

Writes `results.json`, `tables.md`, `fig5_disturbance.png`, `fig6_step.png`,
`fig7_damping.png` and `traces/*.npz` (the sampled trajectories) into --out.
`--via mavlink` flies each cell through the plant simulator and offboard processes in
lockstep over loopback UDP instead of in process. `--plant-params` / `--plant-set` fly a plant
that differs from the controllers' `--params` (docs/campaigns.md). For a scenario that starts
unsettled (damping) the tables show the physical limit (`tools/min_time.py`, on the plant's
parameters, x free and |x| <= `--limit-max-x-m`) and the settle time's ratio to it.

`--load-source estimate` also flies every cell on the state estimate (no load sensor, the
plant's `realistic` sensor noise, seed 0: `closed_loop.run_closed_loop(load_source=
"estimate")`, the offboard process's `--load-source estimate` path), in process, and adds
the table "On the estimate" to tables.md (and prints it): RMS x and settle time beside the
truth-fed cell's, and the estimate's swing-angle and rate RMS errors; results.json holds
those runs under "<scenario>/<controller>/estimate". The figures stay the truth-fed ones.

`--3d` writes the 3-D figures of issue 11 instead (`report3d.py`: the 3-D scenarios flown by
nmpc3d, mpc3d and lqr3d, the planar scenarios flown by nmpc and by nmpc3d in the x-z plane,
the issue's figures checked against the numbers): `three_d.md`, `results3d.json` and one
figure per 3-D scenario, in process, each scenario for its own duration unless --duration.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.output_paths import OutputPathError, check_output_dir
from offboard.summary import RunSummary
from slung_load_model import ModelError, Params, load_params, load_scenario

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop import run_closed_loop
    from .estimation_report import swing_errors
    from .min_time import already_settled, minimum_time_s
    from .paper_values import FIGURES, PAPER_TABLES, TABLE_TITLES
    from .plant_params import add_plant_arguments, differences, plant_params, write_params
    from .report3d import run_report3d
    from .two_process import fly
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop import run_closed_loop
    from estimation_report import swing_errors
    from min_time import already_settled, minimum_time_s
    from paper_values import FIGURES, PAPER_TABLES, TABLE_TITLES
    from plant_params import add_plant_arguments, differences, plant_params, write_params
    from report3d import run_report3d
    from two_process import fly

SCENARIOS = ("disturbance", "step", "damping")
CONTROLLERS = ("nmpc", "mpc", "lqr")
LABELS = {"nmpc": "NMPC (load model)", "mpc": "MPC (no load model)", "lqr": "LQR (hover)"}


@dataclass(frozen=True)
class CellSpec:
    scenario: str
    controller: str
    duration_s: float
    rate_hz: float
    paper_timing: bool
    params_file: str | None
    via: str
    out_dir: str
    plant_params_file: str | None = None  # None: the plant flies the controller's params
    hover_calibrated: bool = True
    load_source: str = "truth"  # "estimate": no load sensor, realistic noise (in process)

    @property
    def key(self) -> str:
        base = f"{self.scenario}/{self.controller}"
        return base if self.load_source == "truth" else f"{base}/{self.load_source}"


@dataclass(frozen=True)
class CellResult:
    spec: CellSpec
    summary: RunSummary
    trace_file: str
    wall_s: float
    # load_source "estimate": the estimate's RMS swing-angle and rate errors over the window
    estimate_errors: tuple[float, float] | None = None


ESTIMATE_NOISE = "realistic"


def _save_trace(spec: CellSpec, t: Any, x: Any, x_ref: Any, phi: Any, theta_cmd: Any) -> str:
    suffix = "" if spec.load_source == "truth" else f"_{spec.load_source}"
    path = Path(spec.out_dir) / "traces" / f"{spec.scenario}_{spec.controller}{suffix}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, t_s=t, x_m=x, x_ref_m=x_ref, phi_rad=phi, theta_cmd_rad=theta_cmd)
    return str(path)


def run_cell(spec: CellSpec) -> CellResult:
    """One cell of the grid (runs in a worker process with --jobs)."""
    wall0 = time.perf_counter()
    errors: tuple[float, float] | None = None
    if spec.via == "mavlink":
        summary, trace = _fly_via_mavlink(spec)
        trace_file = _save_trace(spec, *trace)
    else:
        params = load_params(spec.params_file)
        plant = None if spec.plant_params_file is None else load_params(spec.plant_params_file)
        result = run_closed_loop(
            params,
            load_scenario(spec.scenario),
            spec.controller,
            duration_s=spec.duration_s,
            rate_hz=spec.rate_hz,
            paper_timing=spec.paper_timing,
            plant_params=plant,
            hover_calibrated=spec.hover_calibrated,
            load_source=spec.load_source,
            sensor_noise=ESTIMATE_NOISE,
            seed=0,
        )
        summary = result.summary()
        if spec.load_source == "estimate":
            errors = swing_errors(result)
        trace_file = _save_trace(
            spec,
            result.t_s,
            result.states[:, 0],
            result.x_ref_m,
            result.states[:, 4],
            result.theta_cmd_rad,
        )
    return CellResult(spec, summary, trace_file, time.perf_counter() - wall0, errors)


def _fly_via_mavlink(spec: CellSpec) -> tuple[RunSummary, tuple[np.ndarray, ...]]:
    """The cell through the plant simulator and the offboard process, in lockstep; the trace
    is what the offboard process logged on its diagnostics channel."""
    from mavlink_bridge.flight_log import open_flight_log

    cell = f"{spec.scenario}_{spec.controller}"
    flight = fly(spec.scenario, spec.controller, Path(spec.out_dir) / "logs", name=cell,
                 lockstep=True, paper_timing=spec.paper_timing, rate_hz=spec.rate_hz,
                 duration_s=spec.duration_s, params_file=spec.params_file,
                 plant_params_file=spec.plant_params_file)  # fmt: skip
    if flight.returncode != 0 or flight.summary is None:
        raise RuntimeError(
            f"{cell} via MAVLink failed (offboard exit {flight.returncode}):\n"
            f"{flight.offboard_output[-2000:]}\nplant:\n{flight.plant_output[-1000:]}"
        )
    scenario = load_scenario(spec.scenario)
    rows = [
        m.json() for m in open_flight_log(flight.offboard_log).messages(["/offboard/diagnostics"])
    ]
    t = np.array([r["t_s"] for r in rows], dtype=float)
    x = np.array([r["state"][0] for r in rows], dtype=float)
    phi = np.array([r["state"][4] for r in rows], dtype=float)
    theta_cmd = np.array([r["theta_cmd_rad"] for r in rows], dtype=float)
    x_ref = np.array([scenario.reference_at(float(ti))[0] for ti in t])
    return flight.summary, (t, x, x_ref, phi, theta_cmd)


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "n/a" if v is None else format(v, spec)


def _limit_cells(metrics: dict[str, Any], limit: dict[str, float] | None) -> str:
    """'limit [s]' and 'settle / limit' cells: x free, then with the |x| bound."""
    if not limit:
        return " - | - |"
    free, bounded = limit["x_free_s"], limit["x_bounded_s"]
    settle = metrics["settle_5deg_s"]
    ratios = "n/a" if settle is None else f"{settle / free:.2f} / {settle / bounded:.2f}"
    return f" {free:.2f} / {bounded:.2f} | {ratios} |"


def tables_markdown(
    runs: dict[str, dict[str, Any]],
    scenarios: Sequence[str],
    controllers: Sequence[str],
    note: str,
    limits: dict[str, dict[str, float]] | None = None,
    limit_max_x_m: float = 0.5,
) -> str:
    lines = [
        "# Paper reproduction: Tables II-IV",
        "",
        note,
        "",
        "Each cell: **this project** / paper. phi_p is the paper's angle (pi - phi, "
        "hanging = 180 deg); 'phi dev' is the RMS deviation from hanging. CE is the signed "
        "integral of the pitch command. RMS and CE over the table's window; settle = time "
        "from the window start (the step, the release) after which |phi| stays under 5 deg; "
        "max |x|, max |phi| = largest position error and (wrapped) swing over the whole run. "
        "Limit = the minimum time to a settled swing (tools/min_time.py: exact model, ideal "
        "pitch, the controllers' input bounds; x free / |x| <= "
        f"{limit_max_x_m:g} m) and settle / limit "
        "for both; '-' where the swing starts settled.",
        "",
    ]
    for s in scenarios:
        lines += [
            f"## {TABLE_TITLES[s]}",
            "",
            "| controller | RMS x [m] | RMS phi_p [deg] | RMS phi dev [deg] | "
            "RMS theta [deg] | CE [deg s] | settle 5 deg [s] | max abs x [m] | "
            "max abs phi [deg] | limit [s] | settle / limit | failures |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in controllers:
            key = f"{s}/{c}"
            if key not in runs:
                continue
            m, sv = runs[key]["metrics"], runs[key]["solver"]
            px, pphi, pth, pce = PAPER_TABLES[s][c]
            lines.append(
                f"| {LABELS[c]} | **{_fmt(m['rms_x_m'])}** / {px} | "
                f"**{_fmt(m['rms_phi_paper_deg'], '.1f')}** / {pphi} | "
                f"**{_fmt(m['rms_phi_dev_deg'], '.1f')}** | **{_fmt(m['rms_theta_deg'], '.1f')}**"
                f" / {pth} | **{_fmt(m['ce_deg_s'])}** / {pce} | {_fmt(m['settle_5deg_s'])} | "
                f"{_fmt(m['max_abs_x_m'])} | {_fmt(m['max_abs_phi_deg'], '.1f')} |"
                f"{_limit_cells(m, (limits or {}).get(s))} {sv['failures']} |"
            )
        lines.append("")
    return "\n".join(lines)


def estimate_table(
    runs: dict[str, dict[str, Any]],
    errors: dict[str, tuple[float, float]],
    scenarios: Sequence[str],
    controllers: Sequence[str],
) -> str:
    """The "On the estimate" table: each cell on the estimate beside the truth-fed one."""

    def ratio(est: float | None, truth: float | None) -> str:
        if est is None or truth is None or truth == 0.0:
            return "-"
        return f"{100.0 * (est - truth) / truth:+.1f} %"

    lines = [
        "## On the estimate (no load sensor)",
        "",
        f"Each cell flown twice in process: on the plant's truth (the tables above) and on "
        f"the state estimate (offboard/estimation: no load sensor, the plant's "
        f"`{ESTIMATE_NOISE}` sensor noise, seed 0, the estimate's wind and hover thrust in "
        "the prediction). phi err / omega err: RMS of the estimate's swing angle and rate "
        "errors over the table's window (targets 2 deg, 5 deg/s; settle and RMS x within "
        "6 %: docs/estimation.md).",
        "",
        "| scenario | controller | RMS x truth / est [m] | change | settle truth / est [s] "
        "| change | phi err [deg] | omega err [deg/s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in scenarios:
        for c in controllers:
            truth, est = runs.get(f"{s}/{c}"), runs.get(f"{s}/{c}/estimate")
            if truth is None or est is None:
                continue
            mt, me = truth["metrics"], est["metrics"]
            phi_err, omega_err = errors.get(f"{s}/{c}/estimate", (None, None))
            lines.append(
                f"| {s} | {LABELS[c]} | {_fmt(mt['rms_x_m'], '.3f')} / "
                f"{_fmt(me['rms_x_m'], '.3f')} | {ratio(me['rms_x_m'], mt['rms_x_m'])} | "
                f"{_fmt(mt['settle_5deg_s'])} / {_fmt(me['settle_5deg_s'])} | "
                f"{ratio(me['settle_5deg_s'], mt['settle_5deg_s'])} | {_fmt(phi_err)} | "
                f"{_fmt(omega_err)} |"
            )
    return "\n".join(lines)


def plot_scenario(scenario: str, traces: dict[str, dict[str, np.ndarray]], path: Path) -> Path:
    """The paper's figure in the project's style (`mavlink_bridge.replay.style`): one colour per
    controller, reference dotted, t = 0 the engagement."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavlink_bridge.replay import style

    with style.figure_style():
        fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex="col")
        for col, t_max in enumerate((6.0, None)):
            for c, tr in traces.items():
                t = tr["t_s"]
                keep = t <= t_max + 1e-9 if t_max else np.ones_like(t, dtype=bool)
                line = {"color": style.CONTROLLERS.get(c), "linewidth": 1.4}
                axes[0, col].plot(t[keep], tr["x_m"][keep], label=LABELS[c], **line)
                axes[1, col].plot(t[keep], np.degrees(tr["phi_rad"][keep]), label=LABELS[c], **line)
                axes[2, col].plot(t[keep], np.degrees(tr["theta_cmd_rad"][keep]), label=LABELS[c],
                                  **line)  # fmt: skip
            any_tr = next(iter(traces.values()))
            keep = any_tr["t_s"] <= t_max + 1e-9 if t_max else np.ones_like(any_tr["t_s"], bool)
            axes[0, col].plot(any_tr["t_s"][keep], any_tr["x_ref_m"][keep], label="x reference",
                              **style.REFERENCE_LINE)  # fmt: skip
            axes[1, col].axhline(0.0, label="reference (hanging)", **style.REFERENCE_LINE)
            axes[0, col].set_title("first 6 s (as in the paper)" if t_max else "whole run")
            axes[1, col].axhspan(-5, 5, color=style.APPLIED, alpha=0.08)
            # a diverging LQR loops the load over the top: clip so the others stay readable
            peak = max(np.max(np.abs(np.degrees(tr["phi_rad"]))) for tr in traces.values())
            lim = max(90.0, min(200.0, 1.1 * peak))
            axes[1, col].set_ylim(-lim, lim)
            axes[2, col].set_xlabel("t since engagement [s]")
            for row in range(3):
                style.mark_engagement(axes[row, col])
        axes[0, 0].set_ylabel("x [m]")
        axes[1, 0].set_ylabel("load angle phi [deg]\n(0 = hanging; paper: 180 - phi)")
        axes[2, 0].set_ylabel("pitch command theta [deg]")
        axes[0, 1].legend(loc="best")
        title = TABLE_TITLES[scenario].split(":")[1].strip()
        fig.suptitle(f"{title}: x, load angle, pitch command")
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="Run the paper's 3 x 3 grid (disturbance, step, damping x NMPC, MPC, LQR) "
        "and write results.json, tables.md (Tables II-IV beside the paper's values) and "
        "Figures 5-7.",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--via",
        choices=("process", "mavlink"),
        default="process",
        help="'process': plant + controller in one process (default); 'mavlink': "
        "the plant simulator and offboard processes in lockstep over loopback UDP",
    )
    p.add_argument("--jobs", type=int, default=1, help="cells run in parallel processes")
    p.add_argument(
        "--duration",
        type=float,
        help="seconds per cell (default 30, as the paper; with --3d each scenario's own)",
    )
    p.add_argument(
        "--3d",
        dest="three_d",
        action="store_true",
        help="the 3-D figures of issue 11 instead of the paper's grid (in process; "
        "three_d.md, results3d.json, fig_<scenario>.png)",
    )
    p.add_argument("--rate", type=float, default=50.0, help="control rate [Hz]")
    p.add_argument(
        "--paper-timing",
        action="store_true",
        help="re-solve every 1/3 s (the paper's step) instead of every period",
    )
    p.add_argument(
        "--scenarios",
        default=",".join(SCENARIOS),
        help="comma-separated subset of " + ",".join(SCENARIOS),
    )
    p.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help="comma-separated subset of " + ",".join(CONTROLLERS),
    )
    p.add_argument(
        "--params",
        help="the controllers' parameter file (default: Table I); the plant flies the same "
        "unless --plant-params / --plant-set say otherwise",
    )
    add_plant_arguments(p)
    p.add_argument(
        "--load-source",
        choices=("truth", "estimate"),
        default="truth",
        help="'estimate': also fly every cell on the state estimate (no load sensor, "
        f"{ESTIMATE_NOISE} sensor noise; in process) and add its table beside the "
        "truth-fed one (default 'truth': the paper's grid only)",
    )
    p.add_argument(
        "--limit-max-x-m",
        type=float,
        default=0.5,
        help="the |x| bound of the limit column's second figure [m] (default 0.5)",
    )
    return p


def scenario_limits(
    plant: Params, scenarios: Sequence[str], max_x_m: float
) -> dict[str, dict[str, float]]:
    """The physical limit of each scenario that starts unsettled, x free and |x| bounded."""
    out: dict[str, dict[str, float]] = {}
    for name in scenarios:
        sc = load_scenario(name)
        if already_settled(plant, sc):
            continue
        out[name] = {
            "x_free_s": minimum_time_s(plant, sc),
            "x_bounded_s": minimum_time_s(plant, sc, max_x_m=max_x_m),
            "max_x_m": max_x_m,
        }
    return out


def _subset(arg: str, allowed: Sequence[str], what: str) -> list[str]:
    items = [a.strip() for a in arg.split(",") if a.strip()]
    bad = [a for a in items if a not in allowed]
    if bad or not items:
        raise SystemExit(f"paper_report.py: unknown {what} {bad}; choose from {list(allowed)}")
    return items


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    scenarios = _subset(args.scenarios, SCENARIOS, "scenario")
    controllers = _subset(args.controllers, CONTROLLERS, "controller")
    duration_given = args.duration is not None
    if not duration_given:
        args.duration = 30.0
    if args.jobs < 1 or args.duration <= 0 or args.rate <= 0 or not args.limit_max_x_m > 0:
        print("paper_report.py: --jobs, --duration, --rate and --limit-max-x-m must be "
              "positive", file=sys.stderr)  # fmt: skip
        return ExitCode.USAGE
    if args.load_source == "estimate" and (args.via != "process" or args.three_d):
        print("paper_report.py: --load-source estimate flies the planar grid in process "
              "(no --via mavlink, no --3d)", file=sys.stderr)  # fmt: skip
        return ExitCode.USAGE
    if args.uncalibrated_hover and args.via == "mavlink":
        print("paper_report.py: --uncalibrated-hover is in process only (over MAVLink the "
              "plant's autopilot reads its own MPC_THR_HOVER)", file=sys.stderr)  # fmt: skip
        return ExitCode.USAGE
    try:
        params = load_params(args.params)
        plant = plant_params(params, args.plant_params, args.plant_set)
    except ModelError as exc:
        print(f"paper_report.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    out: Path = args.out
    try:
        check_output_dir(out, "--out")
    except OutputPathError as exc:
        print(f"paper_report.py: error: {exc}", file=sys.stderr)
        return ExitCode.FILE
    if args.three_d:
        if args.via != "process" or plant != params or args.paper_timing:
            print("paper_report.py: --3d runs in process on the controllers' parameters "
                  "(no --via mavlink, --plant-*, --paper-timing)", file=sys.stderr)  # fmt: skip
            return ExitCode.USAGE
        duration = args.duration if duration_given else None
        return run_report3d(params, args.params or "paper", out, args.rate, duration)
    plant_file = None
    if plant != params:
        plant_file = str(write_params(plant, out / "plant_params.toml"))
        for line in differences(params, plant):
            print(f"paper_report: plant differs: {line}", file=sys.stderr)
    specs = [
        CellSpec(
            s,
            c,
            args.duration,
            args.rate,
            args.paper_timing,
            args.params,
            args.via,
            str(out),
            plant_file,
            not args.uncalibrated_hover,
            source,
        )
        for source in (("truth", "estimate") if args.load_source == "estimate" else ("truth",))
        for s in scenarios
        for c in controllers
    ]
    wall0 = time.perf_counter()
    print(
        f"paper_report: {len(specs)} cells x {args.duration:g} s via {args.via}, "
        f"{args.jobs} job(s)",
        file=sys.stderr,
    )
    results: list[CellResult] = []

    def report(r: CellResult) -> None:
        results.append(r)
        m = r.summary.metrics
        print(
            f"  [{len(results)}/{len(specs)}] {r.spec.key}: "
            f"RMS x {_fmt(m.rms_x_m)} m, settle {_fmt(m.settle_5deg_s)} s, "
            f"failures {r.summary.solver.failures} ({r.wall_s:.1f} s)",
            file=sys.stderr,
            flush=True,
        )

    if args.jobs == 1:
        for spec in specs:
            report(run_cell(spec))
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for fut in as_completed([pool.submit(run_cell, s) for s in specs]):
                report(fut.result())

    runs = {
        r.spec.key: r.summary.to_dict() for r in sorted(results, key=lambda r: specs.index(r.spec))
    }
    errors = {r.spec.key: r.estimate_errors for r in results if r.estimate_errors is not None}
    limits = scenario_limits(plant, scenarios, args.limit_max_x_m)
    for name, lim in limits.items():
        print(f"  limit: {name}: {lim['x_free_s']:.3f} s (x free), {lim['x_bounded_s']:.3f} s "
              f"(|x| <= {lim['max_x_m']:g} m)", file=sys.stderr)  # fmt: skip
    (out / "results.json").write_text(
        json.dumps(
            {"runs": runs, "limits": limits, "estimate_errors_deg": errors},
            indent=2,
            allow_nan=False,
        )
    )
    timing = (
        "paper timing (re-solve every 1/3 s)"
        if args.paper_timing
        else f"re-solve at {args.rate:g} Hz"
    )
    note = (
        f"Generated by `python tools/paper_report.py` via {args.via}, {args.duration:g} s "
        f"per cell, {timing}."
    )
    if plant_file is not None:
        note += f" Plant parameters: {'; '.join(differences(params, plant))} (controllers: "
        note += f"{args.params or 'Table I'})."
    tables = tables_markdown(runs, scenarios, controllers, note, limits, args.limit_max_x_m)
    if errors:
        table = estimate_table(runs, errors, scenarios, controllers)
        print(table)
        tables += "\n" + table + "\n"
    (out / "tables.md").write_text(tables + "\n")
    for s in scenarios:
        traces = {}
        for r in results:
            if r.spec.scenario == s and r.spec.load_source == "truth":
                with np.load(r.trace_file) as z:
                    traces[r.spec.controller] = {k: z[k] for k in z.files}
        traces = {c: traces[c] for c in controllers if c in traces}
        print(f"  figure: {plot_scenario(s, traces, out / FIGURES[s])}", file=sys.stderr)
    wall = time.perf_counter() - wall0
    print(
        f"paper_report: wrote {out / 'results.json'}, {out / 'tables.md'}; "
        f"total wall time {wall:.1f} s",
        file=sys.stderr,
    )
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
