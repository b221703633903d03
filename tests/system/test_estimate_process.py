"""`--load-source estimate` with two real processes on loopback UDP (issue 12).

- Lockstep equals in-process: the plant process with `--no-load-sensor --sensor-noise
  realistic` (its lockstep bundle: ATTITUDE, ATTITUDE_QUATERNION, HIGHRES_IMU, LOCAL_NED) and
  the offboard process with `--load-source estimate` fly, bit for bit, what
  `tools/closed_loop.py` (`closed_loop3d.py` in 3-D) flies with `load_source="estimate"`
  and the same seed: every cycle's estimate (from the offboard's log) and every command. The
  estimate's errors against the plant's truth, from the two logs (`slung-estimate-check`),
  are the in-process errors against its truth.
- The summary says the source and what the estimator did (acceleration from HIGHRES_IMU).

Short flights (3 s of the step scenario); every process is bounded in time and stopped in
`finally` (tests/support/processes.py).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from processes import fly

from mavlink_bridge.flight_log import open_flight_log
from slung_load_model import default_params, load_scenario
from slung_load_model.layout3d import angles_to_exact

pytestmark = pytest.mark.slow

SHORT_S = 3.0
RATE_HZ = 50
NOISE = ("--no-load-sensor", "--sensor-noise", "realistic", "--sensor-seed", "0")


def _logged(offboard_log: Path) -> tuple[np.ndarray, np.ndarray]:
    """(estimate states, commands: roll, theta, thrust) of every fresh cycle."""
    rows = [m.json() for m in open_flight_log(offboard_log).messages(["/offboard/diagnostics"])]
    rows = [r for r in rows if r.get("estimate") is not None]
    est = np.array([r["estimate"]["state"] for r in rows], dtype=float)
    cmd = np.array(
        [[r.get("roll_cmd_rad", 0.0), r["theta_cmd_rad"], r["thrust_cmd_n"]] for r in rows]
    )
    return est, cmd


def _fly_estimate(tmp: Path, controller: str) -> tuple[dict[str, object], Path, Path]:
    plant_log, offboard_log = tmp / "plant.mcap", tmp / "offboard.mcap"
    physics = ("--physics", "3d") if controller.endswith("3d") else ()
    rc, summary, plant, offboard = fly(
        tmp, "step", controller,
        plant_extra=("--lockstep", *NOISE, *physics, "--log", str(plant_log)),
        offboard_extra=("--load-source", "estimate", "--duration", str(SHORT_S),
                        "--log", str(offboard_log)),
        timeout_s=240.0,
    )  # fmt: skip
    assert rc == 0, offboard.text
    ex = plant.exit_summary()
    assert ex["setpoints_rejected"] == 0 and ex["failsafes"] == 0
    return summary, plant_log, offboard_log


def _errors_deg(phi_err_rad: np.ndarray, rate_err_rad_s: np.ndarray) -> tuple[float, float]:
    return (
        math.degrees(float(np.sqrt(np.mean(phi_err_rad**2)))),
        math.degrees(float(np.sqrt(np.mean(rate_err_rad_s**2)))),
    )


def test_planar_lockstep_on_the_estimate_equals_in_process(tmp_path: Path) -> None:
    from closed_loop import run_closed_loop
    from estimate_check import check_logs

    summary, plant_log, offboard_log = _fly_estimate(tmp_path, "nmpc")
    assert summary["load_source"] == "estimate"
    facts = summary["vehicle"]["estimate"]  # type: ignore[index]
    assert facts["acceleration_from"] == "HIGHRES_IMU" and facts["samples_without_accel"] == 0
    ref = run_closed_loop(default_params(), load_scenario("step"), "nmpc", duration_s=SHORT_S,
                          load_source="estimate", sensor_noise="realistic", seed=0)  # fmt: skip
    est, cmd = _logged(offboard_log)
    n = round(SHORT_S * RATE_HZ) + 1
    assert ref.est_states is not None and est.shape == (n, 6)
    np.testing.assert_array_equal(est, ref.est_states)  # bit for bit
    np.testing.assert_array_equal(cmd[:, 1], ref.theta_cmd_rad)
    np.testing.assert_array_equal(cmd[:, 2], ref.thrust_cmd_n)
    # The errors against the truth, from the two logs, are the in-process ones (the plant's
    # truth log starts one step in: the first estimate has no truth sample to pair with).
    errors = check_logs(offboard_log, plant_log)
    assert errors.samples == n - 1 and not errors.three_d
    d_phi = np.remainder(ref.est_states[1:, 4] - ref.states[1:, 4] + math.pi, 2 * math.pi) - math.pi
    phi_deg, rate_deg_s = _errors_deg(d_phi, ref.est_states[1:, 5] - ref.states[1:, 5])
    assert errors.swing_rms_deg == pytest.approx(phi_deg, rel=1e-9)
    assert errors.rate_rms_deg_s == pytest.approx(rate_deg_s, rel=1e-9)


def test_3d_lockstep_on_the_estimate_equals_in_process(tmp_path: Path) -> None:
    from closed_loop3d import run_closed_loop3d
    from estimate_check import check_logs

    summary, plant_log, offboard_log = _fly_estimate(tmp_path, "nmpc3d")
    assert summary["load_source"] == "estimate"
    assert summary["vehicle"]["estimate"]["estimator"] == "ekf3d"  # type: ignore[index]
    ref = run_closed_loop3d(default_params(), load_scenario("step"), "nmpc3d",
                            duration_s=SHORT_S, load_source="estimate",
                            sensor_noise="realistic", seed=0)  # fmt: skip
    est, cmd = _logged(offboard_log)
    n = round(SHORT_S * RATE_HZ) + 1
    assert ref.est_states is not None and est.shape == (n, 10)
    np.testing.assert_array_equal(est, ref.est_states)
    np.testing.assert_array_equal(cmd, ref.command[:, [0, 1, 3]])
    errors = check_logs(offboard_log, plant_log)
    assert errors.samples == n - 1 and errors.three_d
    exact = np.array([angles_to_exact(x) for x in ref.est_states[1:]])
    truth = ref.states3[1:]
    cos = np.sum(exact[:, 6:9] * truth[:, 6:9], axis=1) / (
        np.linalg.norm(exact[:, 6:9], axis=1) * np.linalg.norm(truth[:, 6:9], axis=1)
    )
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    rate = np.linalg.norm(exact[:, 9:12] - truth[:, 9:12], axis=1)
    swing_deg, rate_deg_s = _errors_deg(angle, rate)
    assert errors.swing_rms_deg == pytest.approx(swing_deg, rel=1e-9)
    assert errors.rate_rms_deg_s == pytest.approx(rate_deg_s, rel=1e-9)
