"""The demo's flight in Foxglove: fly the damping scenario as the demo does (plant + offboard
NMPC, two processes, lockstep), convert the logs with `slung-replay foxglove`, and read the
3-D channels back with the official `mcap` reader, each message validated against Foxglove's
JSON Schemas. Stands in for opening the file in Foxglove's 3-D panel: the vehicle hovers at
the engagement point, the load swings from 75 deg and is damped, the NMPC's predicted path
follows the vehicle, all on the simulation clock (the flight's own pace, not lockstep's)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest
from two_process import fly

from mavlink_bridge.flight_log import open_flight_log
from mavlink_bridge.replay.__main__ import EXIT_OK, main
from slung_load_model.params import DEFAULT_PARAMS_FILE

ROOT = Path(__file__).resolve().parents[2]
FLIGHT_S = 6.0
pytestmark = pytest.mark.slow


def _foxglove_check() -> ModuleType:
    path = ROOT / "tests" / "bridge" / "foxglove_check.py"
    spec = importlib.util.spec_from_file_location("foxglove_check", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("foxglove_check", module)
    spec.loader.exec_module(module)
    return module


def test_the_demo_flight_converts_to_a_valid_swinging_3d_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flight = fly("damping", "nmpc", tmp_path, duration_s=FLIGHT_S)
    assert flight.returncode == 0
    plant = open_flight_log(flight.plant_log)  # the parameters and scenario, to draw from
    assert plant.attachments["params.toml"] == DEFAULT_PARAMS_FILE.read_bytes()
    assert b'name = "damping"' in plant.attachments["scenario.toml"]
    out = tmp_path / "flight.foxglove.mcap"
    args = ["foxglove", str(flight.plant_log), "--offboard", str(flight.offboard_log)]
    assert main([*args, "--out", str(out)]) == EXIT_OK
    assert "warning" not in capsys.readouterr().err
    got = _foxglove_check().read_foxglove(out)
    assert {len(got[t]) > 0 for t in got} == {True} and len(got) == 5
    tf = got["/foxglove/tf"]
    # on the simulation clock: the flight's 6 s (and the plant's real-time hold after the
    # hand-back), though lockstep flew the 6 s in a few wall seconds
    span_s = (tf[-1][0] - tf[0][0]) / 1e9
    wall_s = (tf[-1][1] - tf[0][1]) / 1e9
    assert FLIGHT_S <= span_s < FLIGHT_S + 3.0 and wall_s < 0.9 * span_s
    swing = []
    for _, _, frame in tf:
        body, load = frame["transforms"]
        dx = load["translation"]["x"] - body["translation"]["x"]
        dz = load["translation"]["z"] - body["translation"]["z"]
        assert math.hypot(dx, dz) == pytest.approx(1.5, abs=1e-6)  # params.toml's cable
        swing.append(math.degrees(math.atan2(dx, -dz)))
    assert swing[0] == pytest.approx(75.0, abs=1.0)  # released at 75 deg
    assert min(swing[: len(swing) // 3]) < -20.0  # swings through to the other side
    assert max(abs(a) for a in swing[-50:]) < 5.0  # and is damped by the NMPC
    predictions = got["/foxglove/prediction"]
    assert len(predictions) >= FLIGHT_S * 50 * 0.9
    _, _, last = predictions[-1]
    path = next(e for e in last["entities"] if e["id"] == "predicted_vehicle")["lines"][0]
    assert len(path["points"]) == 16  # N + 1 of the NMPC's horizon
    body = tf[-1][2]["transforms"][0]["translation"]
    assert math.dist((path["points"][0]["x"], path["points"][0]["z"]), (body["x"], body["z"])) < 0.1
