"""The plant's ArduCopter flavour as ArduCopter SITL behaves, over its TCP server with real
processes and real MAVLink bytes: streams only on request, the EKF wait, GUIDED take-off and
position control, GUIDED_NOGPS with both thrust readings, the payload as its own system, the
slack line and terrain requests. Waits are bounded; what is asserted is what the protocol
and the physics fix, never how fast the machine is."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from sitl_client import GUIDED, GUIDED_NOGPS, LAND, SitlClient, free_tcp_port, sitl_plant

from mavlink_bridge.dialect import mavlink

pytestmark = pytest.mark.slow

CABLE_M = 1.5  # the packaged parameters' line
PAYLOAD_SYSID = 9
EARTH_RADIUS_M = 6_378_137.0
TRUE_HOVER = 0.424  # the plant's default true hover throttle (loaded)
VEHICLE_STREAMS = {
    "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
    "SYS_STATUS", "EXTENDED_SYS_STATE", "DEBUG_VECT",
}  # fmt: skip


def _stamps(c: SitlClient, kind: str, system: int = 1) -> list[int]:
    return [m.time_boot_ms for m in c.of(kind, system)]


def _not_faster_than(stamps_ms: list[int], interval_ms: float) -> bool:
    """A schedule of `interval_ms` on the vehicle's clock: message k is due at g0 + k I and
    goes out at the sender's first turn after it, or is skipped once it is an interval late;
    so however slow the turns (one up to an interval here), n messages span at least n - 3
    intervals of their stamps. Twice the rate would break this for any n > 6."""
    return len(stamps_ms) <= (stamps_ms[-1] - stamps_ms[0]) / interval_ms + 3


def test_nothing_but_heartbeat_until_asked_then_each_link_what_it_asked(tmp_path: Path) -> None:
    second = free_tcp_port()
    args = ["--scenario", "hover", "--ekf-wait-s", "0", "--link", f"tcpin:127.0.0.1:{second}"]
    with sitl_plant(args, tmp_path) as (_, c):
        other = SitlClient(second)
        try:
            c.recv(2.5)
            kinds = {m.get_type() for m in c.seen if m.get_srcSystem() == 1}
            assert "HEARTBEAT" in kinds and not kinds & VEHICLE_STREAMS, kinds
            assert c.param_get("SR0_EXTRA1").param_value == 0
            # REQUEST_DATA_STREAM (no ACK, as ArduPilot): sets SR0_EXTRA1 on this link only
            c.data_stream(mavlink.MAV_DATA_STREAM_EXTRA1, 10)
            c.wait_for("ATTITUDE", lambda m: m.get_srcSystem() == 1, timeout_s=5.0)
            assert c.param_get("SR0_EXTRA1").param_value == 10
            assert c.param_get("SR1_EXTRA1").param_value == 0
            # SET_MESSAGE_INTERVAL: one message, this link (ATTITUDE_QUATERNION is in no group)
            ack = c.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20_000)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            c.seen.clear()
            c.recv(1.5)
            att = _stamps(c, "ATTITUDE")
            quat = _stamps(c, "ATTITUDE_QUATERNION")
            assert len(att) >= 7 and len(quat) >= 7  # enough for the check below to bite
            # a rate is a schedule on the vehicle's clock: never faster than asked
            assert _not_faster_than(att, 100.0) and _not_faster_than(quat, 20.0)
            # SRn_* by PARAM_SET: the position group
            assert c.param_set("SR0_POSITION", 5).param_value == 5
            c.wait_for("LOCAL_POSITION_NED", timeout_s=5.0)
            c.wait_for("GLOBAL_POSITION_INT", lambda m: m.get_srcSystem() == 1, timeout_s=5.0)
            # the other link asked for nothing: heartbeats only
            other.recv(1.0)
            kinds2 = {m.get_type() for m in other.seen if m.get_srcSystem() == 1}
            assert "HEARTBEAT" in kinds2 and not kinds2 & VEHICLE_STREAMS, kinds2
            # stopping: start_stop 0 and interval -1
            c.data_stream(mavlink.MAV_DATA_STREAM_EXTRA1, 0, start=False)
            c.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, -1)
            c.recv(0.5)  # what was already on its way
            c.seen.clear()
            c.recv(1.0)
            assert not c.of("ATTITUDE") and not c.of("ATTITUDE_QUATERNION")
            assert c.of("LOCAL_POSITION_NED")  # the position group still runs
        finally:
            other.close()


def test_arming_refused_until_the_ekf_uses_gps_in_simulated_time(tmp_path: Path) -> None:
    # 8 s of simulated time at x4: 2 s of wall time
    args = ["--scenario", "hover", "--ekf-wait-s", "8", "--speed", "4"]
    with sitl_plant(args, tmp_path) as (_, c):
        c.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 100_000)
        ack = c.arm()
        refused_at = c.wait_for("ATTITUDE", timeout_s=3.0).time_boot_ms
        assert ack.result == mavlink.MAV_RESULT_FAILED
        said = c.text("Arm: ", timeout_s=2.0, at_start=True).text  # not "PreArm: ..."
        assert said in ("Arm: Gyros inconsistent", "Arm: AHRS: waiting for home",
                        "Arm: Need Position Estimate")  # fmt: skip
        assert refused_at < 8000
        c.text("EKF3 IMU0 is using GPS", timeout_s=10.0)
        after = c.wait_for("ATTITUDE", timeout_s=3.0).time_boot_ms
        assert after >= 8000  # the wait is simulated time
        assert c.arm().result == mavlink.MAV_RESULT_ACCEPTED
        prearm = [t for t in c.texts() if t.startswith("PreArm: ")]
        assert "PreArm: Need Position Estimate" in prearm, c.texts()


def _fly_up(c: SitlClient, height_m: float, timeout_s: float = 40.0) -> None:
    assert c.set_mode(GUIDED).result == mavlink.MAV_RESULT_ACCEPTED
    assert c.arm().result == mavlink.MAV_RESULT_ACCEPTED
    assert c.takeoff(height_m).result == mavlink.MAV_RESULT_ACCEPTED
    c.wait_for(
        "GLOBAL_POSITION_INT",
        lambda m: m.get_srcSystem() == 1 and m.relative_alt >= (height_m - 0.1) * 1000,
        timeout_s=timeout_s,
    )


def _line_m(vehicle: object, payload: object) -> float:
    v, p = vehicle, payload
    north = math.radians((p.lat - v.lat) * 1e-7) * EARTH_RADIUS_M  # type: ignore[attr-defined]
    up = (p.relative_alt - v.relative_alt) * 1e-3  # type: ignore[attr-defined]
    return math.hypot(north, up)


def test_guided_takeoff_payload_system_slack_line_terrain_position_target_and_land(
    tmp_path: Path,
) -> None:
    args = ["--scenario", "hover", "--ekf-wait-s", "0", "--speed", "2",
            "--payload-sysid", str(PAYLOAD_SYSID)]  # fmt: skip
    with sitl_plant(args, tmp_path) as (proc, c):
        # the payload is its own system: component 35, an airship with no autopilot
        hb = c.wait_for("HEARTBEAT", lambda m: m.get_srcSystem() == PAYLOAD_SYSID)
        assert hb.get_srcComponent() == mavlink.MAV_COMP_ID_USER11 == 35
        assert hb.type == mavlink.MAV_TYPE_AIRSHIP and hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
        c.recv(2.5)
        att = c.of("ATTITUDE", PAYLOAD_SYSID)
        assert att and all(
            (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed) == (0,) * 6 for m in att
        )
        pos = _stamps(c, "GLOBAL_POSITION_INT", PAYLOAD_SYSID)
        assert len(pos) >= 7 and _not_faster_than(pos, 100.0)
        # HEARTBEAT 1 Hz and GLOBAL_POSITION_INT 10 Hz on one clock: 10 reports per beat
        kinds = [m.get_type() for m in c.seen if m.get_srcSystem() == PAYLOAD_SYSID]
        beats = [i for i, k in enumerate(kinds) if k == "HEARTBEAT"]
        between = kinds[beats[-2] : beats[-1]].count("GLOBAL_POSITION_INT")
        assert 9 <= between <= 11, kinds
        # terrain: asked for with the EXTRA3 group, answered with flat ground
        c.data_stream(mavlink.MAV_DATA_STREAM_EXTRA3, 2)
        request = c.wait_for("TERRAIN_REQUEST", timeout_s=5.0)
        assert request.grid_spacing == 100 and request.mask == (1 << 56) - 1
        report = c.wait_for("TERRAIN_REPORT", timeout_s=3.0)
        assert report.spacing == 0 and report.pending == 56 and report.loaded == 0
        assert c.answer_terrain(request, 488) == 56
        report = c.wait_for("TERRAIN_REPORT", lambda m: m.spacing == 100, timeout_s=5.0)
        assert report.pending == 0 and report.loaded == 56
        c.text("SlungPayload: landed", timeout_s=3.0)  # the ground under it is known now
        # take-off in GUIDED to 3 m above home; the payload rests until the line is taut
        c.data_stream(mavlink.MAV_DATA_STREAM_POSITION, 10)
        c.seen.clear()
        _fly_up(c, 3.0)
        c.text("SlungPayload: liftoff", timeout_s=3.0)
        vehicle = c.of("GLOBAL_POSITION_INT")
        payload = c.of("GLOBAL_POSITION_INT", PAYLOAD_SYSID)
        low = [v.time_boot_ms for v in vehicle if v.relative_alt < (CABLE_M - 0.3) * 1000]
        resting = [p for p in payload if low and p.time_boot_ms <= low[-1]]
        assert resting and all(abs(p.relative_alt) <= 10 for p in resting)  # on the ground
        c.recv(2.0)  # hovering at 3 m (GUIDED holds it)
        v_last = c.of("GLOBAL_POSITION_INT")[-1]
        p_last = c.of("GLOBAL_POSITION_INT", PAYLOAD_SYSID)[-1]
        assert abs(v_last.relative_alt - 3000) < 150
        # the line length from the two systems' positions (mm and 1e-7 deg resolution)
        assert _line_m(v_last, p_last) == pytest.approx(CABLE_M, abs=0.05)
        # GUIDED position target: ArduCopter's own position controller flies 2 m North
        c.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, 2.0, 0.0, -3.0,
            0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        c.wait_for("LOCAL_POSITION_NED", lambda m: m.x > 1.8, timeout_s=20.0)
        # LAND: the payload touches down first, the vehicle lands
        assert c.set_mode(LAND).result == mavlink.MAV_RESULT_ACCEPTED
        c.seen.clear()
        c.text("SlungPayload: landed", timeout_s=30.0)
        ack = c.message_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 500_000)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED  # in no group, as on ArduCopter
        c.wait_for(
            "EXTENDED_SYS_STATE",
            lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
            timeout_s=30.0,
        )
        c.text("Disarming motors", timeout_s=5.0)  # LAND disarms on the ground
        hb = c.wait_for("HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout_s=3.0)
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        proc.stop()
        summary = proc.stderr()
        assert '"terrain_blocks_accepted": 56' in summary and '"position_targets": 1' in summary


def test_on_the_3d_plant_the_payload_system_reports_the_load_in_3d(tmp_path: Path) -> None:
    args = ["--scenario", "step_3d", "--ekf-wait-s", "0", "--speed", "2", "--no-load-sensor",
            "--payload-sysid", str(PAYLOAD_SYSID)]  # fmt: skip
    with sitl_plant(args, tmp_path) as (proc, c):
        c.data_stream(mavlink.MAV_DATA_STREAM_POSITION, 10)
        _fly_up(c, 3.0)
        # North-East target: ArduCopter's controller North, the 3-D plant's hold East
        c.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, 1.0, 1.0, -3.0,
            0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        c.wait_for("LOCAL_POSITION_NED", lambda m: m.x > 0.9 and m.y > 0.9, timeout_s=30.0)
        c.recv(1.0)
        v = c.of("GLOBAL_POSITION_INT")[-1]
        p = c.of("GLOBAL_POSITION_INT", PAYLOAD_SYSID)[-1]
        home_lon = c.of("GLOBAL_POSITION_INT")[0].lon
        assert v.lon - home_lon > 100  # the vehicle went East (1e-7 deg ~ 0.75 cm here)
        north = math.radians((p.lat - v.lat) * 1e-7) * EARTH_RADIUS_M
        east = (
            math.radians((p.lon - v.lon) * 1e-7)
            * EARTH_RADIUS_M
            * math.cos(math.radians(v.lat * 1e-7))
        )
        up = (p.relative_alt - v.relative_alt) * 1e-3
        assert math.sqrt(north**2 + east**2 + up**2) == pytest.approx(CABLE_M, abs=0.05)
        proc.stop()
        assert '"physics": "3d"' in proc.stderr()


def test_guided_nogps_thrust_as_climb_rate_then_as_throttle_and_the_timeout(
    tmp_path: Path,
) -> None:
    args = ["--scenario", "hover", "--ekf-wait-s", "0", "--speed", "2"]
    with sitl_plant(args, tmp_path) as (_, c):
        c.data_stream(mavlink.MAV_DATA_STREAM_POSITION, 20)
        _fly_up(c, 4.0)
        c.recv(1.0)
        assert c.set_mode(GUIDED_NOGPS).result == mavlink.MAV_RESULT_ACCEPTED
        # GUID_OPTIONS bit 3 clear: thrust 0.7 is a climb rate of (0.7 - 0.5) x 2 x 2.5 m/s
        c.seen.clear()
        c.stream_attitude(0.0, 0.7, 2.0)
        vz = [m.vz for m in c.of("LOCAL_POSITION_NED")]
        assert vz[-1] == pytest.approx(-1.0, abs=0.1)  # NED: up is negative
        c.stream_attitude(0.0, 0.5, 2.0)  # 0.5 holds the height
        # bit 3 set: thrust is a throttle; the true hover throttle holds, MOT_THST_HOVER not
        assert c.param_set("GUID_OPTIONS", 8).param_value == 8
        learned = c.param_get("MOT_THST_HOVER").param_value
        assert 0.35 <= learned < TRUE_HOVER - 0.005  # learning, still below the truth
        ack = c.message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 100_000)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        c.seen.clear()
        c.stream_attitude(0.0, TRUE_HOVER, 1.0)
        hold = [m.vz for m in c.of("LOCAL_POSITION_NED")]
        # ATTITUDE_TARGET reports the throttle applied (level: no boost)
        assert c.of("ATTITUDE_TARGET")[-1].thrust == pytest.approx(TRUE_HOVER, abs=1e-6)
        c.seen.clear()
        c.stream_attitude(0.0, 0.35, 1.0)
        sink = [m.vz for m in c.of("LOCAL_POSITION_NED")]
        # 0.35 / 0.424 of the weight: (1 - 0.825) g = 1.7 m/s^2 down, over ~2 s simulated
        assert abs(hold[-1] - hold[0]) < 0.1 and sink[-1] - sink[0] > 1.5
        # angle boost: a 10 deg lean at the hover throttle keeps the vertical thrust
        c.stream_attitude(0.0, 0.6, 0.6)  # stop the sink
        c.seen.clear()
        c.stream_attitude(math.radians(-10.0), TRUE_HOVER, 0.5)
        lean = [m.vz for m in c.of("LOCAL_POSITION_NED")]
        assert abs(lean[-1] - lean[0]) < 0.25
        # GUID_TIMEOUT (3 s): no target -> level, climb-rate hold, still GUIDED_NOGPS
        c.text("Guided attitude target timeout", timeout_s=5.0)
        hb = c.wait_for("HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout_s=3.0)
        assert hb.custom_mode == GUIDED_NOGPS


@pytest.mark.parametrize(
    ("args", "code", "words"),
    [
        (["--autopilot", "px4", "--payload-sysid", "2"], 3, "needs the ArduCopter flavour"),
        (["--autopilot", "ardupilot", "--start", "air", "--payload-sysid", "2"], 3,
         "from the ground"),
        (["--autopilot", "ardupilot", "--payload-sysid", "1"], 3, "the vehicle's own"),
        (["--autopilot", "ardupilot", "--ekf-wait-s", "-1"], 2, "--ekf-wait-s"),
        (["--autopilot", "ardupilot", "--hover-throttle", "1.5"], 2, "--hover-throttle"),
    ],
)  # fmt: skip
def test_sitl_options_that_do_not_fit_are_one_line_errors(
    args: list[str], code: int, words: str
) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "plant_sim", "--scenario", "hover", *args],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == code, done.stderr
    assert words in done.stderr and "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if "error" in line]
    assert len(lines) == 1, done.stderr
