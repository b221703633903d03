"""Monte-Carlo campaigns on Dask: many flights of one scenario and controller on drawn plants.

    python tools/campaign.py --scenario damping --controller nmpc --samples 200 \\
        --spread load_mass=0.3,cable_length=0.3,vehicle_mass=0.2 --seed 1

Each sample's plant is drawn from its own seeded generator (`campaign_sample`), the controller
keeps the nominal `--params`, and every flight is the in-process closed loop of
`tools/simulate.py`. The flights run on Dask: a LocalCluster on this machine by default (one
single-threaded worker process per core), or the cluster of an existing scheduler
(`--scheduler tcp://HOST:PORT`; its workers need this project importable). Each finished flight
is appended to the JSON-lines file (`--json`) at once, so an interrupted campaign keeps what it
finished and `--resume` flies only the rest. At the end: p50 / p95 / max of every metric,
failures, unstable runs and the worst samples with the command that replays one
(`--replay I`). See docs/campaigns.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import fields
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np

from mavlink_bridge.exit_codes import ExitCode
from offboard.controllers import CONTROLLER_NAMES, ControllerOptionError
from offboard.summary import RunMetrics
from slung_load_model import ModelError, scenario_names

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .campaign_profile import format_profile, profile_flights
    from .campaign_sample import (
        SPREADS,
        CampaignConfig,
        fly_sample,
        parse_spreads,
        worker_controller,
    )
    from .plant_params import add_plant_arguments
    from .two_process import work_dir
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from campaign_profile import format_profile, profile_flights
    from campaign_sample import (
        SPREADS,
        CampaignConfig,
        fly_sample,
        parse_spreads,
        worker_controller,
    )
    from plant_params import add_plant_arguments
    from two_process import work_dir

# every metric of the summary but the window bounds (those are the same in every sample)
METRICS = tuple(f.name for f in fields(RunMetrics) if not f.name.startswith("window_"))
HEADER_KEY = "campaign"


class Terminated(BaseException):
    """SIGTERM: stop like Ctrl-C (what finished is already in the file)."""


class SchedulerUnreachable(Exception):
    """--scheduler names no scheduler that answers."""


class CampaignFileError(Exception):
    """The results file cannot be used (unreadable, or another campaign's)."""


def build_parser() -> argparse.ArgumentParser:
    spread_help = "; ".join(f"{s.name}: {s.meaning}" for s in SPREADS.values())
    p = argparse.ArgumentParser(
        description="Fly one scenario with one controller on N plants drawn around the nominal "
        "one, on a Dask cluster, and report p50 / p95 / max of every metric, failures, "
        "unstable runs and the worst samples. Exit codes: 0 done, 1 a flight raised, 2 bad "
        "command line, 3 bad configuration or unreachable --scheduler, 4 results file "
        "unusable, 130 interrupted (finished flights are kept: rerun with --resume).",
        epilog=f"Spreads (u ~ U(-FRACTION, FRACTION), drawn per sample): {spread_help}. "
        "Unstable = in the last 2 s the swing is still >= 5 deg or the vehicle > 1 m from its "
        "reference, or it got > 20 m away at any time.",
    )
    p.add_argument(
        "--scenario",
        required=True,
        help=f"scenario name ({', '.join(scenario_names())}) or a .toml file",
    )
    p.add_argument("--controller", required=True, choices=CONTROLLER_NAMES)
    p.add_argument("--samples", type=int, required=True, help="number of flights")
    p.add_argument(
        "--spread",
        default="",
        help="comma-separated NAME=FRACTION, e.g. load_mass=0.3,cable_length=0.3 (names "
        "below; default: none, every sample flies the nominal plant)",
    )
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument(
        "--json",
        type=Path,
        help="JSON-lines results file: a header line, then one line per finished flight "
        "(default runs/campaign/SCENARIO_CONTROLLER_seedK.jsonl)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the flights already in --json (same campaign) and fly only the rest "
        "(without it an existing file is replaced)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="use an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: start a "
        "LocalCluster here)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="LocalCluster worker processes, one thread each (default: the cores, "
        f"{os.cpu_count()})",
    )
    p.add_argument("--duration", type=float, help="seconds per flight (default: the scenario's)")
    p.add_argument("--rate", type=float, default=50.0, help="control rate [Hz] (default 50)")
    p.add_argument("--params", help="the controller's parameter file (default: Table I)")
    add_plant_arguments(p)
    p.add_argument("--solver", help="NMPC/MPC solver name (default: the measured fastest)")
    p.add_argument(
        "--adapt-cable",
        action="store_true",
        help="nmpc only: estimate the cable length in flight from the swing and predict with "
        "it (the controller still starts from the nominal --params; docs/campaigns.md)",
    )
    p.add_argument("--worst", type=int, default=5, help="worst samples to list (default 5)")
    p.add_argument("--report", type=Path, help="also write the report as JSON here")
    p.add_argument(
        "--replay",
        type=int,
        metavar="INDEX",
        help="fly sample INDEX alone, in this process, and print its record",
    )
    p.add_argument(
        "--profile",
        type=int,
        metavar="N",
        help="no campaign: fly samples 1..N here (no Dask; sample 0 first, as a warm-up) and "
        "print where a flight's CPU time goes (controller step, plant physics, wire, setup, "
        "metrics, the loop)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return p


# --- the results file ------------------------------------------------------------------------
def default_results_path(config: CampaignConfig) -> Path:
    name = Path(config.scenario).stem
    return work_dir() / "runs" / "campaign" / f"{name}_{config.controller}_seed{config.seed}.jsonl"


def read_results(path: Path, config: CampaignConfig) -> dict[int, dict[str, Any]]:
    """The finished flights in `path` (index -> record); CampaignFileError if the file is
    another campaign's. A torn last line (an interrupted write) is ignored."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignFileError(f"{path}: cannot be read: {exc}") from None
    if not lines:
        return {}
    try:
        header = json.loads(lines[0])[HEADER_KEY]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise CampaignFileError(f"{path}: not a campaign results file") from None
    if header != config.to_dict():
        raise CampaignFileError(
            f"{path}: holds another campaign ({header}); give another --json or drop --resume"
        )
    records: dict[int, dict[str, Any]] = {}
    for line in lines[1:]:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("index"), int):
            records[rec["index"]] = rec
    return records


def start_results(path: Path, config: CampaignConfig) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({HEADER_KEY: config.to_dict()}) + "\n")


def append_result(path: Path, record: dict[str, Any]) -> None:
    with path.open("a") as f:
        f.write(json.dumps(record, allow_nan=False, default=_json_default) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"{type(v).__name__} is not JSON")


class LoadSampler:
    """The machine's 1-minute load average, sampled every `period_s` in a daemon thread while
    a campaign runs: a wall time means little without the other work beside it."""

    def __init__(self, period_s: float = 5.0) -> None:
        self.period_s = period_s
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="load-sampler", daemon=True)

    def _run(self) -> None:
        while True:
            try:
                self.samples.append(os.getloadavg()[0])
            except OSError:  # not on this platform
                return
            if self._stop.wait(self.period_s):
                return

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        with suppress(OSError):
            self.samples.append(os.getloadavg()[0])

    def summary(self) -> dict[str, float] | None:
        """mean / min / max of the samples (None: none taken)."""
        if not self.samples:
            return None
        v = self.samples
        return {"mean": sum(v) / len(v), "min": min(v), "max": max(v)}


# --- running on Dask -------------------------------------------------------------------------
@contextmanager
def dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """A distributed Client: on `scheduler`, or on a LocalCluster of `workers` processes."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            msg = f"cannot reach the Dask scheduler at {scheduler}: {exc}"
            raise SchedulerUnreachable(msg) from None
        try:
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: never collide with another cluster
        silence_logs=logging.ERROR,
    )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run_flights(
    config: CampaignConfig,
    todo: Sequence[int],
    path: Path,
    scheduler: str | None,
    workers: int,
    quiet: bool,
) -> int:
    """Fly `todo` on Dask, appending each record to `path` as it finishes; the count flown."""
    from distributed import as_completed
    from tqdm import tqdm

    done = 0
    with (
        dask_client(scheduler, workers) as client,
        tqdm(total=len(todo), file=sys.stderr, disable=quiet, unit="flight") as bar,
    ):
        futures = [
            client.submit(fly_sample, config, i, pure=False, key=f"flight-{config.seed}-{i}")
            for i in todo
        ]
        index = {f.key: i for f, i in zip(futures, todo, strict=True)}
        try:
            for fut in as_completed(futures):
                try:
                    record = fut.result()
                except Exception as exc:  # the worker died (e.g. KilledWorker)
                    record = {"index": index[fut.key], "status": "exception",
                              "error": f"{type(exc).__name__}: {exc}"}  # fmt: skip
                append_result(path, record)
                done += 1
                bar.update(1)
        finally:
            client.cancel([f for f in futures if not f.done()])
    return done


# --- the report ------------------------------------------------------------------------------
def _stats(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    # empirical quantiles (a sample's value, no interpolation: a never-settled flight is inf)
    v = np.asarray(values, dtype=float)
    return {
        "p50": float(np.percentile(v, 50, method="inverted_cdf")),
        "p95": float(np.percentile(v, 95, method="inverted_cdf")),
        "max": float(np.max(v)),
    }


def _settle_key(rec: dict[str, Any]) -> tuple[float, float]:
    if rec.get("status") != "ok":
        return (math.inf, math.inf)
    m = rec["metrics"]
    settle = math.inf if m["settle_5deg_s"] is None else m["settle_5deg_s"]
    return (settle, m["final_abs_phi_deg"] or 0.0)


def build_report(records: Sequence[dict[str, Any]], worst: int) -> dict[str, Any]:
    """p50 / p95 / max of every metric over the flights that ran (a settle time that never
    came counts as infinite), failure counts and the worst samples."""
    ok = [r for r in records if r.get("status") == "ok"]
    metrics: dict[str, Any] = {}
    for name in METRICS:
        if name == "settle_5deg_s":
            vals = [math.inf if r["metrics"][name] is None else r["metrics"][name] for r in ok]
        else:
            vals = [r["metrics"][name] for r in ok if r["metrics"][name] is not None]
        metrics[name] = _stats(vals)
    ranked = sorted(records, key=_settle_key, reverse=True)[:worst]
    return {
        "flights": len(records),
        "ok": len(ok),
        "exceptions": len(records) - len(ok),
        "solver_failures": sum(r["solver_failures"] for r in ok),
        "flights_with_solver_failures": sum(1 for r in ok if r["solver_failures"]),
        "unstable": sum(1 for r in ok if r["unstable"]),
        "never_settled": sum(1 for r in ok if r["metrics"]["settle_5deg_s"] is None),
        "metrics": metrics,
        "worst": [r["index"] for r in ranked],
    }


def replay_command(args: argparse.Namespace, index: int) -> str:
    parts = ["python", "tools/campaign.py", "--scenario", args.scenario, "--controller",
             args.controller, "--samples", str(args.samples), "--seed", str(args.seed)]  # fmt: skip
    if args.spread:
        parts += ["--spread", args.spread]
    for flag, value in (
        ("--duration", args.duration),
        ("--params", args.params),
        ("--plant-params", args.plant_params),
        ("--solver", args.solver),
    ):
        if value is not None:
            parts += [flag, str(value)]
    if args.rate != 50.0:
        parts += ["--rate", str(args.rate)]
    for s in args.plant_set:
        parts += ["--plant-set", s]
    if args.uncalibrated_hover:
        parts.append("--uncalibrated-hover")
    if args.adapt_cable:
        parts.append("--adapt-cable")
    return shlex.join([*parts, "--replay", str(index)])


def _fmt(v: float | None, spec: str = ".3f") -> str:
    if v is None:
        return "n/a"
    return "never" if math.isinf(v) else format(v, spec)


def _settle_text(settle_s: float | None) -> str:
    return "never settled" if settle_s is None else f"settle {settle_s:.2f} s"


def format_report(
    report: dict[str, Any], records: dict[int, dict[str, Any]], args: argparse.Namespace
) -> str:
    lines = [
        f"campaign: {args.scenario} / {args.controller}, {report['flights']} flights, "
        f"spread {args.spread or 'none'}, seed {args.seed}",
        f"  failures: {report['exceptions']} exceptions, {report['solver_failures']} failed "
        f"solves in {report['flights_with_solver_failures']} flights; unstable: "
        f"{report['unstable']}; never settled: {report['never_settled']}",
        f"  {'metric':22s} {'p50':>9s} {'p95':>9s} {'max':>9s}",
    ]
    for name, st in report["metrics"].items():
        if st is not None:
            lines.append(
                f"  {name:22s} {_fmt(st['p50']):>9s} {_fmt(st['p95']):>9s} {_fmt(st['max']):>9s}"
            )
    lines.append("  worst samples (by settle time):")
    for i in report["worst"]:
        r = records[i]
        draws = ", ".join(f"{k} {v:+.3f}" for k, v in r.get("draws", {}).items()) or "nominal"
        if r.get("status") == "ok":
            m = r["metrics"]
            what = (
                f"{_settle_text(m['settle_5deg_s'])}, final |phi| "
                f"{m['final_abs_phi_deg']:.2f} deg, max |x| {m['max_abs_x_m']:.2f} m"
                + (", UNSTABLE" if r["unstable"] else "")
            )
        else:
            what = f"EXCEPTION {r.get('error', '')[:200]}"
        lines.append(f"    #{i}: {what} ({draws})")
        lines.append(f"      replay: {replay_command(args, i)}")
    return "\n".join(lines)


# --- the command line ------------------------------------------------------------------------
def _config(args: argparse.Namespace) -> CampaignConfig:
    return CampaignConfig(
        scenario=args.scenario,
        controller=args.controller,
        spreads=parse_spreads(args.spread),
        seed=args.seed,
        params_file=args.params,
        plant_params_file=args.plant_params,
        plant_sets=tuple(args.plant_set),
        duration_s=args.duration,
        rate_hz=args.rate,
        hover_calibrated=not args.uncalibrated_hover,
        solver=args.solver,
        adapt_cable=args.adapt_cable,
    )


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.samples < 1 or args.workers < 1 or args.worst < 0 or args.rate <= 0:
        print("campaign.py: --samples, --workers and --rate must be positive", file=sys.stderr)
        return ExitCode.USAGE
    if args.duration is not None and args.duration <= 0:
        print("campaign.py: --duration must be positive", file=sys.stderr)
        return ExitCode.USAGE
    if args.replay is not None and not 0 <= args.replay < args.samples:
        print(f"campaign.py: --replay must be in [0, {args.samples})", file=sys.stderr)
        return ExitCode.USAGE
    if args.profile is not None and not 1 <= args.profile < args.samples:
        print(f"campaign.py: --profile must be in [1, {args.samples})", file=sys.stderr)
        return ExitCode.USAGE
    try:
        config = _config(args)
        # loads and checks everything once here, and compiles (or loads) the solver, so the
        # workers find it in the on-disk cache
        worker_controller(config)
    except (ModelError, ControllerOptionError) as exc:
        print(f"campaign.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG

    if args.profile is not None:
        try:
            profile = profile_flights(config, range(1, args.profile + 1))
        except RuntimeError as exc:  # a profiled flight raised
            print(f"campaign.py: --profile: {exc}", file=sys.stderr)
            return ExitCode.FAILED
        print(format_profile(profile, args.workers, args.samples))
        return ExitCode.OK

    if args.replay is not None:
        record = fly_sample(config, args.replay)
        print(json.dumps(record, indent=2, default=_json_default))
        return ExitCode.OK if record["status"] == "ok" else ExitCode.FAILED

    path: Path = args.json or default_results_path(config)
    try:
        records = read_results(path, config) if args.resume and path.exists() else {}
        if not records:
            start_results(path, config)
    except (CampaignFileError, OSError) as exc:
        print(f"campaign.py: {exc}", file=sys.stderr)
        return ExitCode.FILE
    todo = [i for i in range(args.samples) if i not in records]
    where = args.scheduler or f"a LocalCluster of {args.workers} worker process(es)"
    print(
        f"campaign: {len(todo)} flights to fly ({len(records)} already in {path}) on {where}",
        file=sys.stderr,
    )
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    wall0 = time.perf_counter()
    try:
        with LoadSampler() as load:
            flown = (
                run_flights(config, todo, path, args.scheduler, args.workers, args.quiet)
                if todo
                else 0
            )
    except SchedulerUnreachable as exc:
        print(f"campaign.py: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    except OSError as exc:  # the results file, or the cluster's connection lost mid-campaign
        print(f"campaign.py: {type(exc).__name__}: {exc} (finished flights are in {path}; "
              "rerun with --resume)", file=sys.stderr)  # fmt: skip
        return ExitCode.FILE
    except (KeyboardInterrupt, Terminated):
        kept = len(read_results(path, config))
        print(
            f"\ncampaign: interrupted; {kept} of {args.samples} flights are in {path} "
            "(rerun with --resume to fly the rest)",
            file=sys.stderr,
        )
        return ExitCode.INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall = time.perf_counter() - wall0
    records = {i: r for i, r in read_results(path, config).items() if i < args.samples}
    report = build_report([records[i] for i in sorted(records)], args.worst)
    report["wall_s"] = wall
    report["flown"] = flown
    cpu = [r["cpu_s"] for r in records.values() if "cpu_s" in r]
    report["cpu_s"] = float(sum(cpu))
    report["cpu_per_flight_p50_s"] = float(np.median(cpu)) if cpu else None
    report["load_average"] = load.summary()
    print(format_report(report, records, args))
    print(
        f"campaign: {flown} flights in {wall:.1f} s wall "
        f"({wall / max(flown, 1):.2f} s per flight); results: {path}"
    )
    if cpu:
        print(
            f"  flights' own CPU: {sum(cpu):.1f} s ({sum(cpu) / len(cpu):.2f} s per flight, "
            f"p50 {np.median(cpu):.2f} s; {sum(cpu) / args.workers:.1f} s over "
            f"{args.workers} idle cores)"
        )
    if report["load_average"] is not None:
        la = report["load_average"]
        print(
            f"  machine load average (1 min) over the run: mean {la['mean']:.1f} "
            f"({la['min']:.1f}-{la['max']:.1f}; the campaign's own workers are part of it)"
        )
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    return ExitCode.FAILED if report["exceptions"] else ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
