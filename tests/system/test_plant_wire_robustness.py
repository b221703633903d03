"""Bad input over the wire (garbage, bad CRC, MAVLink 1, unknown messages, floods) and the
ArduCopter flavour of the plant simulator, each against a real process."""

from __future__ import annotations

import json
import math
import random
import struct
from pathlib import Path

import pytest
from plant_harness import Client, mavlink, plant

pytestmark = pytest.mark.timeout(120)

ARDU_ALT_HOLD, ARDU_GUIDED_NOGPS = 2, 20


def mavlink1_heartbeat(seq: int) -> bytes:
    """A valid MAVLink 1 HEARTBEAT from system 255 (built by hand: the dialect packs v2)."""
    payload = struct.pack(
        "<IBBBBB", 0, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 3
    )
    header = struct.pack("<BBBBBB", 0xFE, len(payload), seq & 0xFF, 255, 190, 0)
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(struct.pack("B", mavlink.MAVLink_heartbeat_message.crc_extra))
    return header + payload + struct.pack("<H", crc.crc)


def bad_crc_packet(c: Client) -> bytes:
    raw = bytearray(c.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(c.mav))
    raw[-1] ^= 0xFF
    return bytes(raw)


def exit_summary(stderr: str) -> dict[str, object]:
    line = next(x for x in stderr.splitlines() if x.startswith("plant_sim: exit: "))
    return json.loads(line.removeprefix("plant_sim: exit: "))  # type: ignore[no-any-return]


@pytest.mark.slow
def test_garbage_bad_crc_mavlink1_unknown_and_floods_do_not_stop_the_vehicle(
    tmp_path: Path,
) -> None:
    rng = random.Random(4)
    with plant(["--scenario", "hover"], tmp_path) as (proc, c):
        c.engage_px4()
        c.stream(0.0, 0.5, 0.2)
        named = c.mav.named_value_float_encode(0, b"junk", 1.0)
        t_before = c.wait_for("DEBUG_VECT").time_usec
        for k in range(3000):  # a flood, with setpoints still among it
            kind = k % 6
            if kind == 0:
                c.conn.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
            elif kind == 1:
                c.conn.write(bad_crc_packet(c))
            elif kind == 2:
                c.conn.write(mavlink1_heartbeat(k))
            elif kind == 3:
                c.mav.send(named)
            elif kind == 4:
                c.conn.write(b"\xfd\xff" + bytes(8))  # a stray v2 header claiming 255 bytes
            else:
                c.setpoint(0.0, 0.5)
        c.stream(0.0, 0.5, 1.5)
        # still flying on time: bundles keep coming, the setpoint stream was never lost
        t_after = c.wait_for("DEBUG_VECT").time_usec
        assert t_after - t_before > 1.2e6
        assert proc.proc.poll() is None
        proc.stop()
        summary = exit_summary(proc.stderr())
    # Counted and ignored. How many of the 3000 datagrams the kernel delivered depends on how
    # busy the machine is (a UDP flood overflows the socket buffer), so no count is asserted.
    assert summary["rx_bad"] > 0  # type: ignore[operator]
    assert summary["rx_mavlink1"] > 0  # type: ignore[operator]
    assert summary["ignored_messages"]["NAMED_VALUE_FLOAT"] > 0  # type: ignore[index]
    assert summary["failsafes"] == 0 and summary["handler_errors"] == 0
    assert summary["mode"] == "OFFBOARD"  # still under offboard control at the end


@pytest.mark.slow
def test_invalid_setpoints_over_the_wire_are_rejected_with_a_warning(tmp_path: Path) -> None:
    with plant(["--scenario", "hover"], tmp_path) as (proc, c):
        c.engage_px4(thrust=0.5)
        for _ in range(20):
            c.setpoint(0.0, math.nan)
            c.setpoint(0.0, 0.5, q=[0.9, 0.0, 0.0, 0.0])
            c.setpoint(0.0, 0.7, target=(7, 1))
            c.setpoint(0.0, 0.5)
            c.recv(0.02)
        c.expect_text("Setpoint rejected")
        pos = c.wait_for("LOCAL_POSITION_NED")
        assert abs(pos.vz) < 0.01  # the 0.7 thrust to system 7 was not applied
        proc.stop()
        summary = exit_summary(proc.stderr())
    assert summary["rejected_reasons"] == {"thrust": 20, "quaternion": 20, "target": 20}
    texts = [m for m in c.seen if m.get_type() == "STATUSTEXT" and "rejected" in m.text]
    assert 1 <= len(texts) <= 3  # rate-limited: at most one a second


@pytest.mark.slow
def test_ardupilot_flavour_guided_nogps_guid_options_and_timeout(tmp_path: Path) -> None:
    with plant(["--scenario", "hover", "--autopilot", "ardupilot"], tmp_path) as (_, c):
        hb = c.wait_for("HEARTBEAT")
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.custom_mode == ARDU_ALT_HOLD
        assert c.param_get("MOT_THST_HOVER").param_value == pytest.approx(0.35)
        options = c.param_get("GUID_OPTIONS")
        assert options.param_type == mavlink.MAV_PARAM_TYPE_INT32 and options.param_value == 0
        assert c.param_set("GUID_OPTIONS", 8, integer=True).param_value == 8.0  # C cast
        assert c.param_set("GUID_TIMEOUT", 0.5).param_value == pytest.approx(0.5)
        # no streaming needed before GUIDED_NOGPS
        assert c.arm().result == mavlink.MAV_RESULT_ACCEPTED
        assert c.set_ardu_mode(ARDU_GUIDED_NOGPS).result == mavlink.MAV_RESULT_ACCEPTED
        c.wait_for("HEARTBEAT", lambda m: m.custom_mode == ARDU_GUIDED_NOGPS)
        # thrust as thrust: 0.35 = MOT_THST_HOVER holds, 0.45 climbs
        c.seen.clear()
        c.stream(0.0, 0.35, 0.5)
        vz = [m.vz for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
        assert max(abs(v) for v in vz) < 0.01
        c.seen.clear()
        c.stream(0.0, 0.45, 0.8)
        pos = [m for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
        assert pos[-1].vz < -0.5
        # climb-rate reading (bit 3 clear): 0.5 = hold the climb rate at zero
        c.param_set("GUID_OPTIONS", 0, integer=True)
        c.seen.clear()
        c.stream(0.0, 0.5, 2.5)
        vz = [m.vz for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
        assert vz[0] < -0.5 and abs(vz[-1]) < 0.05  # the climb stops (speed loop, 0.5 s)
        # GUID_TIMEOUT: level, zero climb, still GUIDED_NOGPS
        c.seen.clear()
        c.expect_text("timeout", timeout_s=3.0)
        hb = c.wait_for("HEARTBEAT", timeout_s=2.0)
        assert hb.custom_mode == ARDU_GUIDED_NOGPS
