"""3-D over MAVLink with two real processes on loopback UDP (issue 11).

- Lockstep equals in-process: the plant process on the 3-D physics and the offboard process
  flying a 3-D controller give, bit for bit, the metrics of `tools/closed_loop3d.py` (whose
  default wire is the same MAVLink encoders and decoders), for the figure-eight (nmpc3d,
  shortened) and for a held heading of 45 deg in wind (lqr3d).
- The plant process flies a 3-D scenario in real time, sends the 3-D load (DEBUG_FLOAT_ARRAY
  LOAD3) and logs its 3-D truth; `slung-replay foxglove` draws it in 3-D (valid against
  Foxglove's schemas: tests/bridge/foxglove_check.py), `plot` draws the 3-D panels.

Every process is bounded in time and stopped in `finally` (tests/support/processes.py).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest
from processes import fly

from mavlink_bridge.flight_log import decoded_topic, open_flight_log
from mavlink_bridge.replay.__main__ import EXIT_OK, main
from plant_sim.truth_log import TRUTH_TOPIC
from slung_load_model import default_params, load_scenario
from slung_load_model.scenario import resolve_scenario_path

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]

SHORT_S = 3.0


def short_figure8(tmp: Path) -> Path:
    """figure8 flown for 3 s, its metrics over 1-3 s (the packaged one measures 15-45 s)."""
    text = resolve_scenario_path("figure8").read_text()
    head, _, _ = text.partition("[metrics]")
    path = tmp / "figure8_short.toml"
    path.write_text(
        head.replace('name = "figure8"', 'name = "figure8_short"').replace(
            "duration_s = 45.0", f"duration_s = {SHORT_S}"
        )
        + "[metrics]\nstart_s = 1.0\nend_s = 3.0\n"
    )
    return path


def in_process(scenario: str, controller: str) -> dict[str, object]:
    from closed_loop3d import run_closed_loop3d

    result = run_closed_loop3d(default_params(), load_scenario(scenario), controller,
                               duration_s=SHORT_S)  # fmt: skip
    return result.summary().to_dict()


@pytest.mark.parametrize(
    ("scenario", "controller"), [("figure8_short", "nmpc3d"), ("wind_3d", "lqr3d")]
)
def test_lockstep_3d_equals_in_process(tmp_path: Path, scenario: str, controller: str) -> None:
    name = str(short_figure8(tmp_path)) if scenario == "figure8_short" else scenario
    rc, summary, plant, offboard = fly(
        tmp_path, name, controller, offboard_extra=("--duration", str(SHORT_S)), timeout_s=240.0
    )
    assert rc == 0, offboard.text
    ex = plant.exit_summary()
    assert ex["physics"] == "3d" and ex["setpoints_rejected"] == 0 and ex["failsafes"] == 0
    ref = in_process(name, controller)
    assert summary["metrics"]["rms_xy_m"] is not None
    assert summary["metrics"] == ref["metrics"]  # bit for bit
    assert summary["solver"]["calls"] == ref["solver"]["calls"] == SHORT_S * 50 + 1  # type: ignore[index]


def test_plant_process_flies_3d_in_real_time_and_logs_3d_truth(tmp_path: Path) -> None:
    plant_log, offboard_log = tmp_path / "plant.mcap", tmp_path / "offboard.mcap"
    rc, summary, plant, offboard = fly(
        tmp_path, "damping_3d", "lqr3d",
        plant_extra=("--log", str(plant_log)),
        # lqr3d saturates at 45 deg roll and pitch on this 60-deg swing (in process it
        # diverges): the delay guard, in 3-D too, sees the vehicle leave the model within
        # 1 s (load rate error ~0.14 rad/s) and hands back; this test is about the plant
        offboard_extra=("--duration", "3", "--log", str(offboard_log), "--no-delay-guard"),
    )  # fmt: skip
    assert rc == 0, offboard.text
    ex = plant.exit_summary()
    assert ex["physics"] == "3d" and ex["failsafes"] == 0 and ex["engagements"] == 1
    assert summary["metrics"]["max_swing_deg"] is not None
    # the offboard received the 3-D load on the wire
    rx = open_flight_log(offboard_log)
    load3 = [m.json() for m in rx.messages([decoded_topic("rx", "DEBUG_FLOAT_ARRAY")])]
    assert len(load3) > 50 and all(r["name"] == "LOAD3" for r in load3)
    # the plant's truth is 3-D: the swing leaves the x-z plane (released toward North-East)
    truth = [m.json() for m in open_flight_log(plant_log).messages([TRUTH_TOPIC])]
    assert truth and all("qy" in r and "y_m" in r for r in truth)
    assert max(abs(r["qy"]) for r in truth) > 0.3
    # the replay draws it in 3-D
    fox = tmp_path / "plant.foxglove.mcap"
    assert main(["foxglove", str(plant_log), "--out", str(fox)]) == EXIT_OK
    cable = default_params().physics.cable_length_m
    sideways = 0.0
    for _, _, tf in _foxglove_check().read_foxglove(fox)["/foxglove/tf"]:
        body, load = tf["transforms"]
        b = [body["translation"][a] for a in "xyz"]
        lo = [load["translation"][a] for a in "xyz"]
        assert math.dist(b, lo) == pytest.approx(cable, rel=1e-6)  # the taut line, in 3-D
        q = body["rotation"]
        assert math.hypot(q["x"], q["y"], q["z"], q["w"]) == pytest.approx(1.0, abs=1e-9)
        sideways = max(sideways, abs(lo[1] - b[1]))
    assert sideways > 0.3  # the load swings off the x-z plane (toward North-East)
    png = tmp_path / "plant.png"
    assert main(["plot", str(plant_log), "-o", str(png)]) == EXIT_OK and png.stat().st_size


def _foxglove_check() -> ModuleType:
    """tests/bridge/foxglove_check.py (the Foxglove schema validation), loaded by path."""
    path = ROOT / "tests" / "bridge" / "foxglove_check.py"
    spec = importlib.util.spec_from_file_location("foxglove_check", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("foxglove_check", module)
    spec.loader.exec_module(module)
    return module


def test_a_planar_scenario_by_a_3d_controller_through_the_tools_fly(tmp_path: Path) -> None:
    """`two_process.fly` gives a 3-D controller the plant's 3-D physics (a planar scenario
    too), as the in-process 3-D loop flies it: the same metrics."""
    from two_process import fly as fly_tool

    flight = fly_tool("damping", "lqr3d", tmp_path, duration_s=SHORT_S)
    assert flight.returncode == 0, flight.offboard_output
    assert '"physics": "3d"' in flight.plant_output
    assert flight.summary is not None
    ref = in_process("damping", "lqr3d")
    assert flight.summary.to_dict()["metrics"] == ref["metrics"]


def test_a_3d_flight_from_the_ground_takes_off_lifts_the_load_and_lands(tmp_path: Path) -> None:
    """PX4 from the ground on the 3-D plant: take-off with the line slack, the jerk that lifts
    the load, the push at engagement damped by nmpc3d in lockstep, the landing."""
    plant_log = tmp_path / "plant.mcap"
    rc, summary, plant, offboard = fly(
        tmp_path, "damping_3d", "nmpc3d",
        plant_extra=("--start", "ground", "--lockstep", "--log", str(plant_log)),
        offboard_extra=("--duration", "4", "--land"), timeout_s=240.0,
    )  # fmt: skip
    assert rc == 0, offboard.text
    assert "landed and disarmed" in offboard.text
    ex = plant.exit_summary()
    # engagements: 1, or more if a lockstep answer came later than COM_OF_LOSS_T of wall time
    # on a busy machine (a failsafe, then back to OFFBOARD: by design, docs/plant-sim.md)
    assert ex["physics"] == "3d" and ex["engagements"] >= 1 and not ex["armed"], plant.text
    assert ex["engagements"] == 1 + ex["failsafes"], plant.text
    contacts = [m.json()["contact"] for m in open_flight_log(plant_log).messages([TRUTH_TOPIC])]
    changes = [c for k, c in enumerate(contacts) if k == 0 or c != contacts[k - 1]]
    assert changes[:3] == ["landed", "slack", "taut"] and changes[-1] == "landed"
    assert summary["metrics"]["max_swing_deg"] == pytest.approx(60.0, abs=0.5)  # the push


def test_the_ardupilot_flavour_flies_3d(tmp_path: Path) -> None:
    """ArduCopter (GUIDED_NOGPS, GUID_OPTIONS bit 3: thrust is thrust) on the 3-D plant: the
    swing released at 60 deg toward the North-East is damped by nmpc3d as on PX4 (in-process
    swing settle 2.96 s over the whole 20 s run; 4 s here)."""
    rc, summary, plant, offboard = fly(
        tmp_path, "damping_3d", "nmpc3d",
        plant_extra=("--lockstep", "--autopilot", "ardupilot", "--param", "GUID_OPTIONS=8"),
        offboard_extra=("--autopilot", "ardupilot", "--duration", "4"), timeout_s=240.0,
    )  # fmt: skip
    assert rc == 0, offboard.text
    assert "engaged: GUIDED_NOGPS, armed" in offboard.text
    ex = plant.exit_summary()
    assert ex["physics"] == "3d" and ex["setpoints_rejected"] == 0
    m = summary["metrics"]
    assert m["swing_settle_s"] is not None and m["swing_settle_s"] <= 3.5
