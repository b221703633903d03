"""The estimate against the plant's truth, from the two flight logs of one flight.

    slung-estimate-check --offboard runs/offboard.mcap --plant runs/plant.mcap [--from 1.0]

An offboard process flown with `--load-source estimate` logs what its estimator said every
cycle (`/offboard/diagnostics`, field `estimate`, stamped with the telemetry's autopilot
time); the plant process logs its truth (`/sim/truth`, with its boot time). This tool pairs
each estimate with the truth sample of the same autopilot millisecond and prints the RMS
errors of the swing angle and rate (targets 2 deg and 5 deg/s, docs/estimation.md) and of
the horizontal force on the vehicle, from `--from` seconds of the flight on:

- planar: phi and omega (the x-z plane's swing angle and its rate);
- 3-D: the angle between the estimated and the true cable directions, and the norm of the
  difference of their rates [1/s, shown as deg/s].

Exit codes (`mavlink_bridge.exit_codes`): 0 the errors were printed, 2 a bad command line, 4
a log cannot be read or has nothing to pair (no estimates: not flown with `--load-source
estimate`; no truth at the estimates' times).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavlink_bridge.errors import FlightLogError
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log
from slung_load_model import FloatArray
from slung_load_model.layout3d import angles_to_exact

SETTLED_DEG = 5.0  # the summary's settle threshold (offboard/summary.py)
DIAGNOSTICS_TOPIC = "/offboard/diagnostics"
TRUTH_TOPIC = "/sim/truth"


@dataclass(frozen=True)
class EstimateErrors:
    """RMS errors of the estimate against the truth over the paired samples."""

    samples: int  # estimates paired with a truth sample (from `from_s` on)
    unpaired: int  # estimates without a truth sample at their millisecond
    three_d: bool
    from_s: float
    swing_rms_deg: float
    swing_max_deg: float
    rate_rms_deg_s: float
    force_rms_n: float  # horizontal force on the vehicle (planar: Fx; 3-D: |(Fx, Fy)|)
    # the flight judged on the truth, from `from_s` on: the true swing (from hanging)
    true_swing_start_deg: float  # largest in the first second
    true_swing_settle_s: float | None  # after from_s, |swing| under 5 deg for good
    true_swing_last_s_deg: float  # largest over the last 2 s

    def describe(self) -> str:
        kind = "3-D cable direction" if self.three_d else "planar swing angle"
        settle = (
            f"not under {SETTLED_DEG:g} deg for good"
            if self.true_swing_settle_s is None
            else f"under {SETTLED_DEG:g} deg for good after {self.true_swing_settle_s:.2f} s"
        )
        return (
            f"estimate against the truth ({kind}), {self.samples} samples from "
            f"t = {self.from_s:g} s ({self.unpaired} without truth): swing angle RMS "
            f"{self.swing_rms_deg:.2f} deg (max {self.swing_max_deg:.2f}), rate RMS "
            f"{self.rate_rms_deg_s:.2f} deg/s, horizontal force RMS {self.force_rms_n:.2f} N\n"
            f"the true swing from t = {self.from_s:g} s: {self.true_swing_start_deg:.1f} deg "
            f"in the first second, {settle}, at most "
            f"{self.true_swing_last_s_deg:.1f} deg over the last 2 s"
        )


class CheckError(Exception):
    """A log that cannot be paired (the message says why)."""


def estimates_of(path: Path) -> list[dict[str, Any]]:
    """The offboard log's diagnostics records that carry an estimate."""
    log = open_flight_log(path)
    rows = [m.json() for m in log.messages([DIAGNOSTICS_TOPIC])]
    return [r for r in rows if isinstance(r.get("estimate"), dict) and r["estimate"]["valid"]]


class Truth:
    """The plant log's truth records, looked up at any autopilot time inside them."""

    FIELDS = ("phi_rad", "omega_rad_s", "fx_n", "fy_n", "qx", "qy", "qz",
              "qdx_1_s", "qdy_1_s", "qdz_1_s")  # fmt: skip

    def __init__(self, records: list[dict[str, Any]]) -> None:
        records = sorted(records, key=lambda r: float(r["boot_s"]))
        self.boot_s = np.array([float(r["boot_s"]) for r in records])
        self.values = {f: np.array([_number(r.get(f)) for r in records]) for f in self.FIELDS}
        self.max_gap_s = 0.05  # no truth within this of a time: not paired

    def at(self, boot_s: float) -> dict[str, float] | None:
        """The truth at `boot_s` (exact sample or linear interpolation), None outside."""
        b = self.boot_s
        i = int(np.searchsorted(b, boot_s - 1e-7))
        if i < b.size and abs(b[i] - boot_s) < 1e-6:
            return {f: float(v[i]) for f, v in self.values.items()}
        if i == 0 or i >= b.size or b[i] - b[i - 1] > self.max_gap_s:
            return None
        w = (boot_s - b[i - 1]) / (b[i] - b[i - 1])
        return {f: float((1.0 - w) * v[i - 1] + w * v[i]) for f, v in self.values.items()}


def _number(v: object) -> float:
    return float(v) if isinstance(v, int | float) else math.nan


def truth_of(path: Path) -> Truth:
    """The plant log's truth."""
    log = open_flight_log(path)
    return Truth([m.json() for m in log.messages([TRUTH_TOPIC])])


def _rms(a: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if a.size else math.nan


def compare(estimates: list[dict[str, Any]], truth: Truth, from_s: float = 0.0) -> EstimateErrors:
    """Pair and compare (see the module docstring); CheckError if nothing pairs."""
    if not estimates:
        raise CheckError(
            "the offboard log has no valid estimates (fly with --load-source estimate)"
        )
    swing, rate, force, t_rows, true_swing = [], [], [], [], []
    unpaired = 0
    three_d = len(estimates[0]["estimate"]["state"]) == 10
    for row in estimates:
        if float(row["t_s"]) < from_s - 1e-9:
            continue
        tr = truth.at(int(row["stamp_ms"]) / 1000.0)
        if tr is None:
            unpaired += 1
            continue
        e = row["estimate"]
        t_rows.append(float(row["t_s"]))
        x = np.asarray(e["state"], dtype=float)
        f = np.asarray(e["force_n"], dtype=float)
        if three_d:
            exact = angles_to_exact(x)
            q_e, qd_e = exact[6:9], exact[9:12]
            q_t = np.array([tr["qx"], tr["qy"], tr["qz"]], dtype=float)
            qd_t = np.array([tr["qdx_1_s"], tr["qdy_1_s"], tr["qdz_1_s"]], dtype=float)
            cos = float(np.dot(q_e, q_t) / (np.linalg.norm(q_e) * np.linalg.norm(q_t)))
            swing.append(math.acos(max(-1.0, min(1.0, cos))))
            qn = q_t / np.linalg.norm(q_t)
            true_swing.append(math.acos(max(-1.0, min(1.0, -float(qn[2])))))
            rate.append(float(np.linalg.norm(qd_e - qd_t)))
            force.append(float(np.hypot(f[0] - tr["fx_n"], f[1] - tr["fy_n"])))
        else:
            # (the interpolated angle: hanging is 0, so no wrap inside a 10 ms step)
            swing.append(math.remainder(float(x[4]) - float(tr["phi_rad"]), 2.0 * math.pi))
            true_swing.append(abs(math.remainder(float(tr["phi_rad"]), 2.0 * math.pi)))
            rate.append(float(x[5]) - float(tr["omega_rad_s"]))
            force.append(float(f[0]) - float(tr["fx_n"]))
    if not swing:
        raise CheckError(
            "no estimate pairs with a truth sample: are the two logs of the same flight "
            "(the plant logged with --log, its truth rate a multiple of the loop rate)?"
        )
    s, r = np.degrees(np.abs(swing)), np.degrees(np.asarray(rate))
    t, true_deg = np.asarray(t_rows), np.degrees(np.asarray(true_swing))
    above = np.nonzero(true_deg >= SETTLED_DEG)[0]
    settle: float | None = float(t[above[-1]] - from_s) if above.size else 0.0
    last_2s_deg = float(np.max(true_deg[t >= t[-1] - 2.0]))
    if last_2s_deg >= SETTLED_DEG:
        settle = None  # still swinging over the last 2 s: not settled for good
    return EstimateErrors(
        samples=len(swing),
        unpaired=unpaired,
        three_d=three_d,
        from_s=from_s,
        swing_rms_deg=_rms(s),
        swing_max_deg=float(np.max(s)),
        rate_rms_deg_s=_rms(r),
        force_rms_n=_rms(np.asarray(force)),
        true_swing_start_deg=float(np.max(true_deg[t <= t[0] + 1.0])),
        true_swing_settle_s=settle,
        true_swing_last_s_deg=last_2s_deg,
    )


def check_logs(offboard_log: Path, plant_log: Path, from_s: float = 0.0) -> EstimateErrors:
    return compare(estimates_of(offboard_log), truth_of(plant_log), from_s)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="slung-estimate-check",
        description=(
            "Compare what the offboard's estimator said (its flight log, --load-source "
            "estimate) with the plant's truth (the plant's flight log) at the same autopilot "
            "times: RMS errors of the swing angle, its rate and the wind force, and the true "
            "swing's settle."
        ),
        epilog="exit codes: 0 printed; 2 bad command line; 4 a log cannot be read or has "
        "nothing to pair (no estimates, no truth at their times)",
    )
    ap.add_argument("--offboard", required=True, help="the offboard process's flight log (MCAP)")
    ap.add_argument("--plant", required=True, help="the plant process's flight log (MCAP)")
    ap.add_argument(
        "--from",
        dest="from_s",
        type=float,
        default=0.0,
        help="compare from this flight time on [s] (default 0: the whole flight)",
    )
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not math.isfinite(args.from_s) or args.from_s < 0.0:
        print("slung-estimate-check: --from must be a time >= 0", file=sys.stderr)
        return ExitCode.USAGE
    try:
        errors = check_logs(Path(args.offboard), Path(args.plant), args.from_s)
    except (OSError, FlightLogError, CheckError, KeyError, ValueError) as exc:
        print(f"slung-estimate-check: error: {exc}", file=sys.stderr)
        return ExitCode.FILE
    print(json.dumps(asdict(errors)) if args.json else errors.describe())
    return ExitCode.OK


if __name__ == "__main__":
    sys.exit(main())
