"""The replay on a 3-D log: `plot` and `info` read y, roll, the 3-D load (LOAD3: swing magnitude
and azimuth) and draw the top view; a planar log stays planar (`is_3d` False).

The log is written by the flight-log writer from real MAVLink 2 packets of the vehicle-side
encoder, for a synthetic 3-D flight (a load swinging around the vertical, the vehicle on a
circle). Tolerances: float32 on the wire (1e-5 on degrees and metres of order one)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mavlink_bridge.autopilot_side import VehicleEncoder
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.flight_log import FlightLogWriter, open_flight_log
from mavlink_bridge.flight_log.traffic import offboard_traffic
from mavlink_bridge.modes import Flavour, FlightMode
from mavlink_bridge.replay.__main__ import EXIT_OK, main
from mavlink_bridge.replay.flight_series import extract_flight
from mavlink_bridge.vehicle_events import BUNDLE3
from mavlink_bridge.vehicle_state import VehicleStatus
from plant_sim.plant3d import Plant3d, Truth3dView
from slung_load_model import default_params, frames, load_scenario
from slung_load_model.layout3d import cable_from_swing, state3

RATE_HZ = 50
N = 100
SWING_DEG = 20.0
STATUS = VehicleStatus(Flavour.PX4, FlightMode.OFFBOARD, True, True, False, False)


def point(k: int) -> Truth3dView:
    """Sample k: the vehicle on a 1 m circle, rolled, the load at 20 deg swinging around."""
    a = 2.0 * math.pi * k / N
    base = Plant3d(default_params(), load_scenario("hover")).truth()
    x3 = state3((math.cos(a), math.sin(a), 2.0), q=cable_from_swing(math.radians(SWING_DEG), a))
    roll = math.radians(5.0) * math.sin(a)
    q = frames.attitude3_to_quaternion(roll, 0.0, 0.0)
    return dataclasses.replace(
        base, exact_state=x3, roll_angle_rad=roll,
        attitude_q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
    )  # fmt: skip


@pytest.fixture(scope="module")
def log3d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay3d") / "flight3d.mcap"
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    enc = VehicleEncoder(mav, Flavour.PX4)
    parse = mavlink.MAVLink(None)
    with FlightLogWriter(path, process="plant_sim", link_name="udpout:127.0.0.1:1") as log:
        for k in range(N):
            truth = point(k)
            boot_ms = 1000 + k * 1000 // RATE_HZ
            for stream in BUNDLE3:
                data = bytes(enc.stream(stream, truth, STATUS, boot_ms).pack(mav))
                log.packet("tx", data, boot_ms * 1_000_000, parse.decode(bytearray(data)))
    return path


def test_the_3d_series_come_from_the_wire(log3d: Path) -> None:
    flight = extract_flight(open_flight_log(log3d))
    assert flight.is_3d and len(flight.swing_deg) == N and len(flight.y_m) == N
    for k in (0, 13, 40, 77):
        a = 2.0 * math.pi * k / N
        assert flight.y_m.values[k] == pytest.approx(math.sin(a), abs=1e-5)  # West = -East
        assert flight.roll_deg.values[k] == pytest.approx(5.0 * math.sin(a), abs=1e-4)
        assert flight.swing_deg.values[k] == pytest.approx(SWING_DEG, abs=1e-4)
        # the load toward model azimuth a (North toward West) = compass -a (North toward East)
        compass = math.degrees(-a) % 360.0
        assert flight.swing_azimuth_deg.values[k] == pytest.approx(compass, abs=1e-3)


def test_plot_and_info_read_a_3d_log(log3d: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    png = tmp_path / "flight3d.png"
    assert main(["plot", str(log3d), "-o", str(png)]) == EXIT_OK
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    capsys.readouterr()
    assert main(["info", "--json", str(log3d)]) == EXIT_OK
    info = json.loads(capsys.readouterr().out)
    assert info["types"]["DEBUG_FLOAT_ARRAY"]["tx"] == N


def test_a_planar_log_stays_planar(tmp_path: Path) -> None:
    path = tmp_path / "planar.mcap"
    with FlightLogWriter(path, process="offboard", link_name="x") as log:
        for p in offboard_traffic(1.0):
            log.packet(p.direction, p.data, p.t_ns, p.msg)
    flight = extract_flight(open_flight_log(path))
    assert not flight.is_3d and len(flight.swing_deg) == 0
    assert len(flight.x_m) > 0 and np.all(np.array(flight.y_m.values) == 0.0)
