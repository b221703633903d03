"""`slung-replay animate`: a short GIF from a plant log (with an offboard log's predictions) and
from an offboard log alone, written by the project's FlightLogWriter; frames and size read back
with Pillow."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
from PIL import Image

from mavlink_bridge.flight_log import FlightLogWriter
from mavlink_bridge.replay.__main__ import EXIT_OK, EXIT_USAGE, main
from slung_load_model.params import DEFAULT_PARAMS_FILE
from slung_load_model.scenario import resolve_scenario_path

WALL0_NS = 1_700_000_000_000_000_000
STEP_HZ = 50
FLIGHT_S = 1.0
BOOT0_S = 2.0  # boot clock at engagement
CABLE_M = 1.5


def _phi(t: float) -> float:
    return math.radians(60.0) * math.cos(2 * math.pi * t / 2.46)


def _attachments(name: str) -> dict[str, bytes]:
    return {
        "params.toml": DEFAULT_PARAMS_FILE.read_bytes(),
        name: resolve_scenario_path("damping").read_bytes(),
    }


def _steps() -> list[tuple[float, float]]:
    return [(k / STEP_HZ, BOOT0_S + k / STEP_HZ) for k in range(round(FLIGHT_S * STEP_HZ) + 1)]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("anim")
    plant, offboard = d / "plant.mcap", d / "offboard.mcap"
    with FlightLogWriter(plant, process="plant_sim", link_name="x",
                         attachments=_attachments("scenario.toml")) as log:  # fmt: skip
        log.register_channel("/sim/truth", "plant_sim.Truth", {"type": "object"})
        log.register_channel("/sim/events", "plant_sim.Event", {"type": "object"})
        # 0.5 s of hover before the engagement (shown at t < 0)
        log.write("/sim/events", {"t_s": 0.0, "boot_ms": round(BOOT0_S * 1000),
                                  "kind": "engaged", "text": "OFFBOARD"}, WALL0_NS)  # fmt: skip
        for t, boot in [(-0.5 + k / STEP_HZ, BOOT0_S - 0.5 + k / STEP_HZ) for k in range(25)]:
            log.write("/sim/truth", {"t_s": t, "boot_s": boot, "x_m": 0.0, "z_m": 5.0,
                                     "theta_rad": 0.0, "phi_rad": 0.0}, WALL0_NS)  # fmt: skip
        for t, boot in _steps():
            x, phi = 0.2 * t, _phi(t)
            record = {"t_s": t, "boot_s": boot, "x_m": x, "z_m": 5.0, "theta_rad": 0.1 * phi,
                      "phi_rad": phi, "load_x_m": x + CABLE_M * math.sin(phi),
                      "load_z_m": 5.0 - CABLE_M * math.cos(phi), "contact": "taut"}  # fmt: skip
            log.write("/sim/truth", record, WALL0_NS + round(t * 4e8))
    with FlightLogWriter(offboard, process="offboard", link_name="x",
                         records={"mission": {"kind": "scenario", "scenario": "damping"}},
                         attachments=_attachments("damping.toml")) as log:  # fmt: skip
        log.register_channel("/offboard/diagnostics", "slung_load.Diag", {"type": "object"})
        for k, (t, boot) in enumerate(_steps()):
            predicted = [[0.2 * (t + i / 3), 0.0, 0.2, 0.0, _phi(t + i / 3), 0.0]
                         for i in range(16)]  # fmt: skip
            record = {"t_s": t, "stamp_ms": round(boot * 1000), "theta_meas_rad": 0.0,
                      "state": [0.2 * t, 0.0, 0.2, 0.0, _phi(t), 0.0], "solved": k % 2 == 0,
                      "predicted_states": predicted if k % 2 == 0 else None}  # fmt: skip
            log.write("/offboard/diagnostics", record, WALL0_NS + round(t * 4e8))
    return plant, offboard


def _frames(path: Path) -> tuple[int, tuple[int, int]]:
    with Image.open(path) as im:
        return im.n_frames, im.size


def test_a_plant_log_with_predictions_animates_from_engagement_at_the_asked_rate(
    logs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plant, offboard = logs
    out = tmp_path / "flight.gif"
    args = ["animate", str(plant), "--offboard", str(offboard), "--out", str(out), "--fps", "10"]
    assert main(args) == EXIT_OK
    # 0.5 s of hover before the engagement and 1 s after it, 10 fps; 800 x 360 pixels
    assert _frames(out) == (16, (800, 360))
    assert "16 frames, 1.5 s of flight" in capsys.readouterr().err


def test_an_offboard_log_animates_alone_and_speed_shortens_it(
    logs: tuple[Path, Path], tmp_path: Path
) -> None:
    out = tmp_path / "offboard.gif"
    assert main(["animate", str(logs[1]), "--out", str(out), "--fps", "10", "--speed", "2"]) == 0
    assert _frames(out)[0] == 6


def test_unknown_formats_and_mp4_without_ffmpeg_are_usage_errors(
    logs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    assert main(["animate", str(logs[0]), "--out", str(tmp_path / "f.avi")]) == EXIT_USAGE
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert main(["animate", str(logs[0]), "--out", str(tmp_path / "f.mp4")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert ".gif" in err and "install ffmpeg" in err
    assert not (tmp_path / "f.mp4").exists()


def _conical_truth(t: float) -> dict[str, float | str]:
    """A 3-D plant's truth record: the vehicle flying east, the load on a 20-deg cone."""
    swing, az = math.radians(20.0), 2 * math.pi * t / 2.4
    y = -0.3 * t  # y is West: east at 0.3 m/s
    q = (math.sin(swing) * math.cos(az), math.sin(swing) * math.sin(az), -math.cos(swing))
    return {"t_s": t, "boot_s": BOOT0_S + t, "x_m": 0.0, "y_m": y, "z_m": 5.0,
            "theta_rad": 0.05, "roll_rad": 0.05, "yaw_rad": 0.0, "phi_rad": math.atan2(q[0], -q[2]),
            "load_x_m": CABLE_M * q[0], "load_y_m": y + CABLE_M * q[1],
            "load_z_m": 5.0 + CABLE_M * q[2], "contact": "taut"}  # fmt: skip


def test_a_3d_plant_log_gains_the_top_view_and_the_swing_magnitude(tmp_path: Path) -> None:
    from mavlink_bridge.flight_log import open_flight_log
    from mavlink_bridge.foxglove.sources import scene_inputs
    from mavlink_bridge.replay.animate import is_3d_log, swing_deg

    plant = tmp_path / "plant3d.mcap"
    attachments = {"params.toml": DEFAULT_PARAMS_FILE.read_bytes(),
                   "scenario.toml": resolve_scenario_path("damping_3d").read_bytes()}  # fmt: skip
    with FlightLogWriter(plant, process="plant_sim", link_name="x",
                         attachments=attachments) as log:  # fmt: skip
        log.register_channel("/sim/truth", "plant_sim.Truth", {"type": "object"})
        log.register_channel("/sim/events", "plant_sim.Event", {"type": "object"})
        log.write("/sim/events", {"t_s": 0.0, "boot_ms": round(BOOT0_S * 1000),
                                  "kind": "engaged", "text": "OFFBOARD"}, WALL0_NS)  # fmt: skip
        for t, _boot in _steps():
            log.write("/sim/truth", _conical_truth(t), WALL0_NS + round(t * 4e8))
    opened = open_flight_log(plant)
    assert is_3d_log(opened)
    inputs = scene_inputs(opened)
    # the swing magnitude is the cone's angle at every sample, whatever the azimuth
    for v in inputs.vehicle:
        assert swing_deg(v, CABLE_M) == pytest.approx(20.0, abs=1e-9)
    out = tmp_path / "flight3d.gif"
    assert main(["animate", str(plant), "--out", str(out), "--fps", "10"]) == EXIT_OK
    # three panels (side, top, swing): 1100 x 360 pixels; the planar logs stay 800 x 360
    assert _frames(out) == (11, (1100, 360))


def test_a_planar_log_is_not_3d(logs: tuple[Path, Path]) -> None:
    from mavlink_bridge.flight_log import open_flight_log
    from mavlink_bridge.replay.animate import is_3d_log

    assert not is_3d_log(open_flight_log(logs[0]))
    assert not is_3d_log(open_flight_log(logs[1]))
