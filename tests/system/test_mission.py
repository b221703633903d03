"""Whole missions with real processes (`tools/mission.py`): the plant in its ArduCopter flavour
(TCP server, streams only on request, the EKF wait, GUIDED take-off, terrain requests, the
payload as its own MAVLink system 2 with a line that is slack until lift-off) and in its PX4
flavour, the offboard process flying them, real MAVLink bytes over loopback.

Figures (swing settling times, latency) are printed by the tool, not asserted; the asserts
are about what happened: the streams were asked for and came, the pre-arm wait was waited
out, the payload was heard as its own system and turned into a load angle, the slack line
before lift-off was seen, terrain was answered, the hover throttle was measured, the vehicle
was handed back or landed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from processes import REPO

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log

pytestmark = pytest.mark.slow
MISSION_TIMEOUT_S = 600.0
EKF_WAIT_S = 12.0  # simulated seconds: long enough to be waited for, short for a test


def mission(tmp_path: Path, *args: str) -> tuple[int, str, dict[str, object] | None]:
    summary = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "tools/mission.py", "--out", str(tmp_path), "--summary", str(summary),
         "--plant-ekf-wait", str(EKF_WAIT_S), *args],
        cwd=REPO, capture_output=True, text=True, timeout=MISSION_TIMEOUT_S,
    )  # fmt: skip
    data = json.loads(summary.read_text()) if summary.exists() else None
    return proc.returncode, proc.stdout + proc.stderr, data


def payload_phi_against_truth(out_dir: Path, stem: str) -> tuple[np.ndarray, int]:
    """|phi from the payload source - the plant's true phi| at each bundle the controller
    flew on with a valid load (diagnostics stamp = the bundle's boot time; the truth
    interpolated there, only where its line was taut), and how many bundles were compared."""
    diag = [m.json() for m in open_flight_log(out_dir / f"{stem}offboard.mcap").messages(
        ["/offboard/diagnostics"])]  # fmt: skip
    truth = [m.json() for m in open_flight_log(out_dir / f"{stem}plant.mcap").messages(
        ["/sim/truth"])]  # fmt: skip
    t_truth = np.array([r["boot_s"] for r in truth])
    phi_truth = np.array([r["phi_rad"] for r in truth])
    taut = np.array([r["contact"] == "taut" for r in truth])
    errors = []
    for r in diag:
        if r["hold_reason"] or not r["fresh"]:
            continue
        t = r["stamp_ms"] / 1e3
        i = int(np.searchsorted(t_truth, t))
        if not 0 < i < len(t_truth) or not (taut[i - 1] and taut[i]):
            continue
        errors.append(abs(r["state"][4] - float(np.interp(t, t_truth, phi_truth))))
    return np.degrees(np.array(errors)), len(errors)


def test_ardupilot_swing_with_the_payload_as_its_own_system_then_land(tmp_path: Path) -> None:
    """The whole ArduCopter path with the payload source, then the payload source's angle
    against the plant's truth. The NMPC with Table I's weights (a light solve) flies it; how
    well it flies is the tool's figure, not asserted here."""
    rc, out, s = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "swing",
                         "--controller", "nmpc", "--params", "paper", "--land")  # fmt: skip
    assert rc == ExitCode.OK, out
    assert s is not None
    assert s["load_source"] == "payload"
    vehicle = s["vehicle"]
    assert isinstance(vehicle, dict)
    # the streams were asked for (ArduCopter sends nothing unasked) and came
    streams = {r["message"]: r for r in vehicle["streams"]}
    assert streams["ATTITUDE"]["got_hz"] > 0 and streams["LOCAL_POSITION_NED"]["got_hz"] > 0
    assert streams["GLOBAL_POSITION_INT"]["got_hz"] > 0
    assert "streams (measured): ATTITUDE" in out
    # the pre-arm (EKF) wait, said in plain words, then the GUIDED take-off; on a loaded
    # machine the offboard process may only start after the plant's EKF is ready, and then
    # there is nothing to wait for (as with a real SITL joined late)
    ekf_ready_first = out.index("EKF3 IMU0 is using GPS") < out.index("vehicle found")
    if not ekf_ready_first:
        assert "waiting for the vehicle to be ready to arm" in out, out
        assert "its EKF has no position yet" in out
    assert vehicle["took_off"] is True
    # the payload as its own system: heard, aligned, the slack line before lift-off seen
    payload = vehicle["payload"]
    assert payload["system_id"] == 2 and payload["payload_samples"] > 50
    assert payload["clock"] == "shared"
    assert payload["slack_episodes"] >= 1 and "payload: slack line" in out
    assert "line taut again" in out
    # the measured line matches the cable within ArduPilot's 10 cm tension ramp
    assert abs(payload["line_length_mean_m"] - 1.5) < 0.1
    # terrain requests answered; the hover throttle measured, not read
    assert vehicle["terrain"]["requests"] >= 1 and vehicle["terrain"]["blocks_sent"] >= 1
    assert vehicle["hover"]["source"] == "measured"
    assert "measured in flight" in out
    # the excitation left the load swinging, the swing figures were printed, it landed
    mission_figures = s["mission"]
    assert isinstance(mission_figures, dict) and mission_figures["swing_at_takeover_deg"] > 20
    assert "landed and disarmed" in out
    assert "figures:" in out and "swing under 5 deg for good" in out
    # the payload's angle is the plant's: GLOBAL_POSITION_INT's 1e-7 deg (1.1 cm) on a
    # 1.5 m line is 0.4 deg per axis; the line's 10 cm spring and the 10 Hz prediction add a
    # little in a 30+ deg swing
    errors, n = payload_phi_against_truth(tmp_path, "nmpc_")
    assert n > 100
    assert float(np.median(errors)) < 1.0
    assert float(np.percentile(errors, 95)) < 3.0


def test_ardupilot_swing_on_the_estimate_fusing_the_payload(tmp_path: Path) -> None:
    """`--load-source estimate` with the payload's own position also there (`--fuse-payload
    yes`: the offboard gets `--payload-sysid 2`): the estimator fuses each new payload sample
    (10 Hz, not every 50 Hz bundle), says so in the summary and marks the cycles in the log;
    the estimate is valid on every fresh cycle (it never waits for the payload)."""
    rc, out, s = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "swing",
                         "--controller", "nmpc", "--params", "paper", "--load-source",
                         "estimate", "--fuse-payload", "yes")  # fmt: skip
    assert rc == ExitCode.OK, out
    assert s is not None and s["load_source"] == "estimate"
    vehicle = s["vehicle"]
    assert isinstance(vehicle, dict)
    estimate = vehicle["estimate"]
    assert estimate["payload"] == "system 2"
    assert "position of payload system 2 fused" in out and "samples fused" in out
    diag = [m.json() for m in open_flight_log(tmp_path / "nmpc_offboard.mcap").messages(
        ["/offboard/diagnostics"])]  # fmt: skip
    cycles = [r["estimate"] for r in diag if r.get("fresh") and r.get("estimate")]
    fused = sum(1 for e in cycles if e["load_fused"])
    assert fused == estimate["payload_fused"]
    # about one bundle in five (10 Hz samples, a 50 Hz loop): far from all, far from none
    assert 0.1 * len(cycles) < fused < 0.35 * len(cycles), (fused, len(cycles))
    assert all(e["valid"] for e in cycles[5:])
    # the tool's figures say what was fused
    assert f"payload system 2: {fused} samples fused" in out


def payload_cable_against_truth3(out_dir: Path, stem: str) -> tuple[np.ndarray, int]:
    """The angle between the payload source's 3-D cable direction and the plant's true one at
    each bundle the 3-D controller flew on (taut line only), and how many were compared."""
    diag = [m.json() for m in open_flight_log(out_dir / f"{stem}offboard.mcap").messages(
        ["/offboard/diagnostics"])]  # fmt: skip
    truth = [m.json() for m in open_flight_log(out_dir / f"{stem}plant.mcap").messages(
        ["/sim/truth"])]  # fmt: skip
    t_truth = np.array([r["boot_s"] for r in truth])
    q_truth = np.array([[r["qx"], r["qy"], r["qz"]] for r in truth])
    taut = np.array([r["contact"] == "taut" for r in truth])
    errors = []
    for r in diag:
        if r["hold_reason"] or not r["fresh"] or "state3" not in r:
            continue
        t = r["stamp_ms"] / 1e3
        i = int(np.searchsorted(t_truth, t))
        if not 0 < i < len(t_truth) or not (taut[i - 1] and taut[i]):
            continue
        q_true = np.array([np.interp(t, t_truth, q_truth[:, k]) for k in range(3)])
        q = np.array(r["state3"][6:9])
        cos = float(q @ q_true) / float(np.linalg.norm(q) * np.linalg.norm(q_true))
        errors.append(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.degrees(np.array(errors)), len(errors)


def test_ardupilot_3d_step_with_the_payload_as_its_own_system(tmp_path: Path) -> None:
    """step_3d (2 m North and 2 m East) flown by mpc3d (a light solve) on the plant's 3-D
    physics, the load from the payload's own GLOBAL_POSITION_INT turned into the 3-D cable;
    then that cable against the plant's truth."""
    rc, out, s = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "step_3d",
                         "--controller", "mpc3d", "--params", "paper")  # fmt: skip
    assert rc == ExitCode.OK, out
    assert s is not None and s["load_source"] == "payload" and s["controller"] == "mpc3d"
    vehicle = s["vehicle"]
    assert isinstance(vehicle, dict)
    payload = vehicle["payload"]
    assert payload["system_id"] == 2 and payload["payload_samples"] > 50
    assert abs(payload["line_length_mean_m"] - 1.5) < 0.1
    metrics = s["metrics"]
    assert isinstance(metrics, dict) and metrics["max_swing_deg"] is not None
    assert s["solver"]["calls"] > 100  # type: ignore[index]
    # the vehicle went both North and East: the 3-D reference was flown, not its plane
    diag = [m.json() for m in open_flight_log(tmp_path / "mpc3d_offboard.mcap").messages(
        ["/offboard/diagnostics"])]  # fmt: skip
    final = [r["state3"] for r in diag if "state3" in r and not r["hold_reason"]][-1]
    assert abs(final[0] - 2.0) < 0.3 and abs(final[1] + 2.0) < 0.3  # model y is West
    assert "overshoot" in out and "swing under 5 deg for good" in out
    # the payload's 3-D direction is the plant's: 1.1 cm GPS steps on 1.5 m are 0.4 deg per
    # axis; the 10 cm spring and the 10 Hz prediction add a little while the load swings
    errors, n = payload_cable_against_truth3(tmp_path, "mpc3d_")
    assert n > 100
    assert float(np.median(errors)) < 1.0
    assert float(np.percentile(errors, 95)) < 3.0


def test_ardupilot_autopilot_baseline_flies_the_step_by_position_targets(tmp_path: Path) -> None:
    rc, out, s = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "step",
                         "--controller", "autopilot")  # fmt: skip
    assert rc == ExitCode.OK, out
    assert s is not None and s["controller"] == "autopilot"
    assert s["solver"]["calls"] == 0  # type: ignore[index]
    assert "position baseline: the autopilot's position controller (GUIDED)" in out
    assert s["metrics"]["final_abs_x_m"] < 0.5  # type: ignore[index]
    assert "handed back: GUIDED" in out


def test_px4_step_mission_with_the_load_message(tmp_path: Path) -> None:
    rc, out, s = mission(tmp_path, "--autopilot", "px4", "--scenario", "step",
                         "--controller", "nmpc", "--params", "paper")  # fmt: skip
    assert rc == ExitCode.OK, out
    assert s is not None and s["load_source"] == "message"
    assert s["vehicle"]["took_off"] is True  # type: ignore[index]
    assert "streams" not in s["vehicle"]  # type: ignore[operator]  # PX4 streams unasked
    assert "handed back: AUTO.LOITER" in out


def test_px4_3d_step_with_load3_and_the_position_baseline_beside_it(tmp_path: Path) -> None:
    """PX4: step_3d by mpc3d on the vehicle's 3-D load message (LOAD3), then the baseline:
    PX4's OFFBOARD position control flying the 3-D reference (North and East) by
    SET_POSITION_TARGET_LOCAL_NED, judged by the heartbeats after the switch."""
    rc, out, s = mission(tmp_path, "--autopilot", "px4", "--scenario", "step_3d",
                         "--controller", "mpc3d", "--params", "paper",
                         "--compare-with", "autopilot")  # fmt: skip
    assert rc == ExitCode.OK, out
    assert s is not None and s["load_source"] == "message" and s["controller"] == "mpc3d"
    assert "position baseline: the autopilot's position controller (OFFBOARD)" in out
    baseline = json.loads((tmp_path / "autopilot_summary.json").read_text())
    assert baseline["controller"] == "autopilot" and baseline["solver"]["calls"] == 0
    truth = [m.json() for m in open_flight_log(tmp_path / "autopilot_plant.mcap").messages(
        ["/sim/truth"])]  # fmt: skip
    start, end = truth[0], truth[-1]
    # the plant's gentle position hold: well on its way toward 2 m North, 2 m East (y West)
    assert end["x_m"] - start["x_m"] > 1.0 and end["y_m"] - start["y_m"] < -1.0
    assert "| swing < 5 deg for good [s]" in out


def test_misfits_and_bad_input_are_refused_before_anything_starts(tmp_path: Path) -> None:
    rc, out, _ = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "figure8",
                         "--controller", "nmpc")  # fmt: skip
    assert rc == ExitCode.CONFIG and "3-D" in out and "nmpc3d" in out
    rc, out, _ = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "step",
                         "--controller", "nmpc", "--compare-with", "nmpc3d")  # fmt: skip
    assert rc == ExitCode.CONFIG and "planar" in out
    rc, out, _ = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "step",
                         "--controller", "nmpc", "--connect", "tcp:127.0.0.1:99999")  # fmt: skip
    assert rc == ExitCode.LINK and "99999" in out
    rc, out, _ = mission(tmp_path, "--autopilot", "ardupilot", "--scenario", "nope",
                         "--controller", "nmpc")  # fmt: skip
    assert rc == ExitCode.USAGE
    rc, out, _ = mission(tmp_path, "--autopilot", "px4", "--scenario", "step",
                         "--controller", "nmpc", "--load-source", "estimate",
                         "--fuse-payload", "yes")  # fmt: skip
    assert rc == ExitCode.CONFIG and "--fuse-payload yes needs" in out
