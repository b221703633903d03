"""`slung-replay foxglove`: the Foxglove 3-D channels, read back with the official `mcap` reader
(and its protobuf decoder) and validated against Foxglove's own JSON Schemas.

The logs are written by the project's FlightLogWriter as a lockstep run writes them: the
vehicle's boot clock (ATTITUDE time_boot_ms, /sim/truth boot_s) runs 2.5 times faster than the
wall-clock log times, so the conversion must stretch the copy onto the simulation clock.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from foxglove_check import Decoded, read_foxglove
from mcap.reader import make_reader

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.foxglove import ConvertResult, convert
from mavlink_bridge.replay.__main__ import EXIT_FILE, EXIT_OK, main
from slung_load_model.params import DEFAULT_PARAMS_FILE
from slung_load_model.scenario import resolve_scenario_path

ROOT = Path(__file__).resolve().parents[2]
WALL0_NS = 1_700_000_000_000_000_000
BOOT_AT_ENGAGEMENT_S = 1.0
SPEEDUP = 2.5  # lockstep: 2.5 s of flight per wall second
STEP_HZ = 50
FLIGHT_S = 8.0
CABLE_M = 1.5  # packaged params.toml
PHI0_RAD = math.radians(75.0)
POS0 = (0.3, 5.0)  # where the vehicle is at engagement (plant frame)
HORIZON = 15


def _phi(t_s: float) -> float:
    return PHI0_RAD * math.cos(2 * math.pi * t_s / 2.46) * math.exp(-0.1 * t_s)


def _theta(t_s: float) -> float:
    return 0.15 * math.sin(2 * math.pi * t_s / 2.46)


def _wall_ns(boot_s: float) -> int:
    return WALL0_NS + round((boot_s - BOOT_AT_ENGAGEMENT_S) / SPEEDUP * 1e9)


class _Vehicle:
    """Encodes ATTITUDE as the vehicle (1/1) sends it; `decoded` as a receiver parses it."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)

    def attitude(self, boot_ms: int, theta: float) -> tuple[bytes, Any]:
        msg = mavlink.MAVLink_attitude_message(boot_ms, 0.0, -theta, 0.0, 0.0, 0.0, 0.0)
        data = bytes(msg.pack(self.mav))
        return data, self.parser.decode(bytearray(data))


def _steps() -> Iterator[tuple[int, float, float]]:
    """(k, scenario t, boot s) of each lockstep step."""
    for k in range(round(FLIGHT_S * STEP_HZ) + 1):
        t = k / STEP_HZ
        yield k, t, BOOT_AT_ENGAGEMENT_S + t


def _attachments(*, scenario_name: str) -> dict[str, bytes]:
    return {
        "params.toml": DEFAULT_PARAMS_FILE.read_bytes(),
        scenario_name: resolve_scenario_path("damping").read_bytes(),
    }


@pytest.fixture(scope="module")
def plant_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fox") / "plant.mcap"
    vehicle = _Vehicle()
    with FlightLogWriter(
        path,
        process="plant_sim",
        link_name="udpout:127.0.0.1:14540",
        attachments=_attachments(scenario_name="scenario.toml"),
    ) as log:
        log.register_channel("/sim/truth", "plant_sim.Truth", {"type": "object"})
        log.register_channel("/sim/events", "plant_sim.Event", {"type": "object"})
        engaged = {"t_s": 0.0, "boot_ms": 1000, "kind": "engaged", "text": "OFFBOARD at t = 0"}
        log.write("/sim/events", engaged, _wall_ns(BOOT_AT_ENGAGEMENT_S))
        for k, t, boot in _steps():
            data, msg = vehicle.attitude(round(boot * 1000), _theta(t))
            log.packet("tx", data, _wall_ns(boot), msg)
            x, z, phi = POS0[0] + 0.1 * t, POS0[1], _phi(t)
            record = {
                "t_s": t,
                "boot_s": boot,
                "x_m": x,
                "z_m": z,
                "theta_rad": _theta(t),
                "phi_rad": phi,
                "load_x_m": x + CABLE_M * math.sin(phi),
                "load_z_m": z - CABLE_M * math.cos(phi),
                "contact": "taut",
                "rotor_speeds_rad_s": [600.0, 600.0, 610.0, 610.0],
            }
            log.write("/sim/truth", record, _wall_ns(boot) + 200_000)
            del k
    return path


def _predicted(t: float) -> list[list[float]]:
    dt = 1 / 3
    return [[0.1 * (t + i * dt), 0.0, 0.1, 0.0, _phi(t + i * dt), 0.0] for i in range(HORIZON + 1)]


@pytest.fixture(scope="module")
def offboard_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fox") / "offboard.mcap"
    vehicle = _Vehicle()
    with FlightLogWriter(
        path,
        process="offboard",
        link_name="udpin:127.0.0.1:14540",
        records={"mission": {"kind": "scenario", "scenario": "damping"}},
        attachments=_attachments(scenario_name="damping.toml"),
    ) as log:
        log.register_channel("/offboard/diagnostics", "slung_load.Diag", {"type": "object"})
        log.register_channel("/offboard/events", "slung_load.Events", {"type": "object"})
        for k, t, boot in _steps():
            data, msg = vehicle.attitude(round(boot * 1000), _theta(t))
            log.packet("rx", data, _wall_ns(boot) + 300_000, msg)
            solved = k % 2 == 0
            record = {
                "t_s": t,
                "stamp_ms": round(boot * 1000),
                "state": [0.1 * t, 0.0, 0.1, 0.0, _phi(t), 0.0],
                "theta_meas_rad": _theta(t),
                "solved": solved,
                "predicted_states": _predicted(t) if solved else None,
            }
            log.write("/offboard/diagnostics", record, _wall_ns(boot) + 2_000_000)
        event = {"source": "text", "severity": 4, "text": "Failsafe activated"}
        log.write("/offboard/events", event, _wall_ns(BOOT_AT_ENGAGEMENT_S + 4.0))
    return path


def read_times(path: Path, topic: str) -> list[int]:
    with path.open("rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(topics=[topic])]


Converted = tuple[Path, ConvertResult, Decoded]


@pytest.fixture(scope="module")
def plant_fox(plant_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Converted:
    out = tmp_path_factory.mktemp("fox") / "plant.foxglove.mcap"
    result = convert(plant_log, out)
    return out, result, read_foxglove(out)


# -- tests ---------------------------------------------------------------------------------------
def test_every_foxglove_message_of_a_plant_log_is_valid_and_the_original_is_copied(
    plant_log: Path, plant_fox: Converted
) -> None:
    out, result, got = plant_fox
    assert result.warnings == []
    steps = round(FLIGHT_S * STEP_HZ) + 1
    assert {t: len(v) for t, v in got.items()} == {
        "/foxglove/tf": steps,
        "/foxglove/vehicle": steps,
        "/foxglove/reference": len(got["/foxglove/reference"]),
        "/foxglove/log": 1,
    }
    assert 2 * FLIGHT_S - 1 <= len(got["/foxglove/reference"]) <= 2 * FLIGHT_S + 2  # 2 Hz
    original = open_flight_log(plant_log)
    copy = open_flight_log(out)
    assert copy.attachments == original.attachments
    for topic, n in original.counts.items():
        assert copy.counts[topic] == n, topic
    pairs = zip(original.messages(), copy.messages(list(original.counts)), strict=True)
    for a, b in pairs:
        assert (a.topic, a.data, a.sequence) == (b.topic, b.data, b.sequence)
        assert b.publish_time_ns == a.log_time_ns  # the wall-clock time, kept
    assert copy.metadata["foxglove"]["world_frame"].startswith("world: x North, y West, z up")


def test_the_scene_draws_the_vehicle_its_rotors_the_cable_and_the_swinging_load(
    plant_fox: Converted,
) -> None:
    got = plant_fox[2]
    load_x = []
    for k, ((_, _, tf), (_, _, update)) in enumerate(
        zip(got["/foxglove/tf"], got["/foxglove/vehicle"], strict=True)
    ):
        t = k / STEP_HZ
        body, load = tf["transforms"]
        assert (body["parent_frame_id"], body["child_frame_id"]) == ("world", "base_link")
        assert (load["parent_frame_id"], load["child_frame_id"]) == ("world", "load")
        x, z, phi = POS0[0] + 0.1 * t, POS0[1], _phi(t)
        assert [body["translation"][a] for a in "xyz"] == pytest.approx([x, 0.0, z])
        q = body["rotation"]  # pitch +theta (nose down) about +y
        half = _theta(t) / 2
        assert [q["x"], q["y"], q["z"], q["w"]] == pytest.approx(
            [0.0, math.sin(half), 0.0, math.cos(half)]
        )
        lx, ly, lz = (load["translation"][a] for a in "xyz")
        assert math.dist((lx, ly, lz), (x, 0.0, z)) == pytest.approx(CABLE_M)
        assert (lx, lz) == pytest.approx((x + CABLE_M * math.sin(phi), z - CABLE_M * math.cos(phi)))
        load_x.append(lx - x)
        entities = {e["id"]: e for e in update["entities"]}
        assert {"vehicle", "cable", "load"} <= set(entities)
        vehicle = entities["vehicle"]
        assert vehicle["frame_id"] == "base_link" and vehicle["frame_locked"]
        assert len(vehicle["cylinders"]) == 4 and len(vehicle["cubes"]) == 3
        hubs = sorted(
            (round(c["pose"]["position"]["x"], 3), round(c["pose"]["position"]["y"], 3))
            for c in vehicle["cylinders"]
        )
        assert hubs == [(-0.315, 0.0), (0.0, -0.315), (0.0, 0.315), (0.315, 0.0)]
        (cable,) = entities["cable"]["lines"]
        ends = [p[a] for p in cable["points"] for a in "xyz"]
        assert ends == pytest.approx([x, 0.0, z, lx, ly, lz])
        (sphere,) = entities["load"]["spheres"]
        assert entities["load"]["frame_id"] == "load" and sphere["size"]["x"] > 0.1
    # the load swings from 75 deg one side to nearly as far the other
    assert max(load_x) == pytest.approx(CABLE_M * math.sin(PHI0_RAD), abs=1e-6)
    assert min(load_x) < -0.8 * CABLE_M * math.sin(PHI0_RAD)


def test_the_reference_is_the_scenarios_moved_to_the_engagement_point(
    plant_fox: Converted,
) -> None:
    (_, _, first), *_ = plant_fox[2]["/foxglove/reference"]
    (marker,) = first["entities"]
    (sphere,) = marker["spheres"]
    # damping: reference (0, 0) = its initial position, i.e. where the vehicle was engaged
    position = sphere["pose"]["position"]
    assert (position["x"], position["y"], position["z"]) == pytest.approx((POS0[0], 0.0, POS0[1]))
    assert marker["texts"][0]["text"] == "reference"


def test_a_lockstep_log_is_stretched_onto_the_simulation_clock(
    plant_log: Path, tmp_path: Path
) -> None:
    sim, wall = tmp_path / "sim.mcap", tmp_path / "wall.mcap"
    result = convert(plant_log, sim, scene_hz=1000.0)  # every sample: spans comparable
    assert result.clock.startswith("sim (vehicle boot clock from /mavlink/tx/ATTITUDE")
    assert "2.50 s of flight per wall second" in result.clock
    convert(plant_log, wall, clock="wall", scene_hz=1000.0)
    for path, span in ((sim, FLIGHT_S), (wall, FLIGHT_S / SPEEDUP)):
        times = read_times(path, "/foxglove/tf")
        assert (times[-1] - times[0]) / 1e9 == pytest.approx(span, abs=1e-6)
        raw = read_times(path, "/mavlink/tx/raw")
        assert (raw[-1] - raw[0]) / 1e9 == pytest.approx(span, abs=1e-3)


def test_message_stamps_are_their_log_times(plant_fox: Converted) -> None:
    tf = plant_fox[2]["/foxglove/tf"]
    stamps = [e[2]["transforms"][0]["timestamp"] for e in tf]
    assert [s["sec"] * 10**9 + s["nsec"] for s in stamps] == [t for t, _, _ in tf]
    update = plant_fox[2]["/foxglove/vehicle"][5]
    stamp = update[2]["entities"][0]["timestamp"]
    assert stamp["sec"] * 10**9 + stamp["nsec"] == update[0]


def test_an_offboard_log_draws_the_predicted_path_and_the_reference(
    offboard_log: Path, tmp_path: Path
) -> None:
    out = tmp_path / "offboard.foxglove.mcap"
    result = convert(offboard_log, out, scene_hz=25.0)
    assert "mission frame" in result.frame
    got = read_foxglove(out)
    steps = round(FLIGHT_S * STEP_HZ) + 1
    assert len(got["/foxglove/tf"]) == (steps + 1) // 2  # 25 Hz of 50 Hz
    assert len(got["/foxglove/prediction"]) == (steps + 1) // 2  # every solved cycle
    _, _, update = got["/foxglove/prediction"][10]
    entities = {e["id"]: e for e in update["entities"]}
    (path,) = entities["predicted_vehicle"]["lines"]
    assert len(path["points"]) == HORIZON + 1 and path["type"] == 0  # LINE_STRIP
    t = 20 / STEP_HZ
    assert [p["x"] for p in path["points"]] == pytest.approx([r[0] for r in _predicted(t)])
    (load_path,) = entities["predicted_load"]["lines"]
    for p, row in zip(load_path["points"], _predicted(t), strict=True):
        assert (p["x"], p["z"]) == pytest.approx(
            (row[0] + CABLE_M * math.sin(row[4]), -CABLE_M * math.cos(row[4]))
        )
    _, _, ref = got["/foxglove/reference"][0]
    position = ref["entities"][0]["spheres"][0]["pose"]["position"]
    assert (position["x"], position["z"]) == (0.0, 0.0)  # damping's reference, mission frame
    ((_, _, log_line),) = got["/foxglove/log"]
    assert log_line["message"] == "Failsafe activated" and log_line["level"] == 3  # WARNING


def test_a_plant_log_with_the_offboard_log_gets_the_predictions_in_its_frame(
    plant_log: Path, offboard_log: Path, tmp_path: Path
) -> None:
    out = tmp_path / "merged.mcap"
    convert(plant_log, out, offboard_path=offboard_log)
    got = read_foxglove(out)
    assert len(got["/foxglove/prediction"]) == (round(FLIGHT_S * STEP_HZ) + 2) // 2
    t_ns, _, update = got["/foxglove/prediction"][10]
    (path,) = next(e for e in update["entities"] if e["id"] == "predicted_vehicle")["lines"]
    rows = _predicted(20 / STEP_HZ)
    # mission frame (damping starts at 0, 0) -> plant frame: + the engagement point
    assert [p[a] for p in path["points"] for a in "xz"] == pytest.approx(
        [v for r in rows for v in (r[0] + POS0[0], r[1] + POS0[1])]
    )
    tf_times = [t for t, _, _ in got["/foxglove/tf"]]
    assert t_ns == tf_times[20]  # placed by its boot stamp, on the plant's clock


def test_cli_writes_the_copy_and_refuses_what_it_cannot_draw(
    plant_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cli.mcap"
    assert main(["foxglove", str(plant_log), "--out", str(out)]) == EXIT_OK
    err = capsys.readouterr().err
    assert f"wrote {out}" in err and "/foxglove/vehicle 401" in err and "clock: sim" in err
    assert len(read_times(out, "/foxglove/tf")) == 401
    assert main(["foxglove", str(plant_log), "--out", str(plant_log)]) == EXIT_FILE
    assert "overwrite" in capsys.readouterr().err
    empty = tmp_path / "empty.mcap"
    with FlightLogWriter(empty, process="t", link_name="x"):
        pass
    assert main(["foxglove", str(empty)]) == EXIT_FILE
    assert "nothing to draw in 3-D" in capsys.readouterr().err
    assert main(["foxglove", str(plant_log), "--clock", "sim", "--hz", "0"]) == 2


def test_the_layout_file_shows_channels_the_logs_have(
    plant_log: Path, offboard_log: Path, tmp_path: Path
) -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    assert any(k.startswith("3D!") for k in panels) and any(k.startswith("Plot!") for k in panels)
    topics: set[str] = set()
    for path, name in ((plant_log, "p.mcap"), (offboard_log, "o.mcap")):
        convert(path, tmp_path / name)
        topics |= set(open_flight_log(tmp_path / name).counts)
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= topics and three_d["followTf"] == "base_link"
    for key, config in panels.items():
        for series in config.get("paths", []) if key.startswith("Plot!") else []:
            topic = series["value"].split(".")[0]
            assert topic in topics | {"/sim/truth", "/offboard/diagnostics"}, series["value"]

    def leaves(node: Any) -> Iterator[str]:
        if isinstance(node, str):
            yield node
        else:
            yield from leaves(node["first"])
            yield from leaves(node["second"])

    assert set(leaves(layout["layout"])) == set(panels)


def test_the_validation_catches_a_message_foxglove_would_not_read(plant_fox: Converted) -> None:
    import copy

    import jsonschema
    from foxglove_check import SCHEMA_DIR

    schema = json.loads((SCHEMA_DIR / "SceneUpdate.json").read_text())
    good = plant_fox[2]["/foxglove/vehicle"][0][2]
    jsonschema.validate(good, schema)
    missing = copy.deepcopy(good)
    del missing["entities"][0]["frame_id"]
    wrong = copy.deepcopy(good)
    wrong["entities"][0]["cubes"][0]["size"]["x"] = "big"
    for bad in (missing, wrong):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)
