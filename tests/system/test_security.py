"""Security with real processes and real MAVLink bytes on loopback (issue 14, items 1-2).

An unauthenticated attacker (its own sockets, the ids of the real offboard and vehicle)
sends a forced and a plain disarm, a mode change, PARAM_SETs of COM_OF_LOSS_T, MPC_THR_HOVER
and SIM_STEP_HZ and zero-thrust SET_ATTITUDE_TARGETs to a plant flying in lockstep, and a
spoofed HEARTBEAT and fake telemetry to the offboard: with `--signing-key` on both sides
(and, separately, without a key, by the source rules alone) nothing changes: the flight's
metrics equal the unattacked flight's exactly (lockstep), and the plant's summary counts
what it refused. Also: the signed flight equals the unsigned one; a signed flight's own
packets replayed to a restarted plant are refused; a second offboard on the same udpin
port fails with a clear error; the plant's source rules against a real ground-station-like
client. Every process is bounded in time and stopped in `finally`.
"""

from __future__ import annotations

import json
import math
import re
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fake_autopilot import free_udp_port
from plant_harness import PX4_OFFBOARD, PX4_POSCTL, plant
from processes import Proc, fly, offboard_args, plant_args

from mavlink_bridge.dialect import mavlink
from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log, raw_topic
from mavlink_bridge.signing import Signer, timestamp_now, write_new_key
from mavlink_bridge.wire import LOAD_VECTOR_NAME

pytestmark = pytest.mark.slow

FLIGHT = ("damping", "nmpc")
DURATION = ("--duration", "8")
ENGAGED = "engaged: OFFBOARD, armed"
LOCKED = re.compile(r"locked onto the vehicle: system 1 at ([\d.]+):(\d+)")
FORCE_DISARM_MAGIC = 21196.0
ATTACKS_PER_KIND = 5
PACE_S = 0.0005  # between replayed datagrams


# -- the attacker -------------------------------------------------------------------------------
class Attacker:
    """Crafts MAVLink 2 frames with any ids (unsigned, or signed with its own key) and sends
    them from its own socket."""

    def __init__(self, system: int, component: int, secret: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        if secret is not None:
            Signer(secret, 0, timestamp_now(), {}).attach(self.mav)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0

    def send(self, address: tuple[str, int], msg: Any) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), address)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sent += 1

    def close(self) -> None:
        self.sock.close()


def _command(cmd: int, *params: float) -> Any:
    p = [*params] + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def _plant_attack() -> list[Any]:
    """What the attacker sends the vehicle: disarm (forced and not), a mode change, the
    safety parameters of the issue, and setpoints that cut the thrust."""
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    real32 = mavlink.MAV_PARAM_TYPE_REAL32
    out = [
        _command(arm, 0.0, FORCE_DISARM_MAGIC),
        _command(arm, 0.0),
        _command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(PX4_POSCTL)),
        mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 60.0, real32),
        mavlink.MAVLink_param_set_message(1, 1, b"MPC_THR_HOVER", 0.1, real32),
        mavlink.MAVLink_param_set_message(1, 1, b"SIM_STEP_HZ", 10.0, mavlink.MAV_PARAM_TYPE_INT32),
    ]
    for k in range(ATTACKS_PER_KIND):
        out.append(
            mavlink.MAVLink_set_attitude_target_message(
                10_000 + k, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0
            )
        )
    return out


def _offboard_attack(boot_ms: int) -> list[Any]:
    """What the attacker sends the offboard: a heartbeat that says the vehicle left
    OFFBOARD and disarmed, and a state bundle 25 m away."""
    return [
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_POSCTL << 16, 4, 3,
        ),
        mavlink.MAVLink_attitude_message(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(boot_ms, 25.0, 0.0, -10.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_debug_vect_message(LOAD_VECTOR_NAME.encode(), boot_ms * 1000,
                                           0.0, 0.0, 10.0),
    ]  # fmt: skip


def _attacked_flight(
    tmp: Path, name: str, *, key: Path | None, other_secret: bytes | None
) -> tuple[int, dict[str, Any], Proc, Proc, int]:
    """Fly FLIGHT in lockstep while attackers hit both processes once engaged."""
    port = free_udp_port()
    summary = tmp / f"summary-{name}.json"
    signing = ("--signing-key", str(key)) if key is not None else ()
    plant_proc = Proc(plant_args(port, FLIGHT[0], "--lockstep", *signing))
    offboard: Proc | None = None
    attackers = [Attacker(1, 191), Attacker(1, 1)]  # the offboard's ids, the vehicle's
    if other_secret is not None:
        attackers += [Attacker(1, 191, other_secret), Attacker(1, 1, other_secret)]
    try:
        offboard = Proc(offboard_args(port, FLIGHT[1], "--scenario", FLIGHT[0], *DURATION,
                                      "--summary", str(summary), *signing))  # fmt: skip
        assert offboard.wait_for(ENGAGED, 120.0), offboard.text
        found = [m for line in offboard.lines if (m := LOCKED.search(line))]
        assert found, offboard.text
        vehicle_address = (found[0].group(1), int(found[0].group(2)))
        to_plant, to_offboard = attackers[0::2], attackers[1::2]
        for attacker in to_plant:
            for msg in _plant_attack():
                attacker.send(vehicle_address, msg)
        for attacker in to_offboard:
            for msg in _offboard_attack(boot_ms=5_000):
                attacker.send(("127.0.0.1", port), msg)
        rc = offboard.wait(180.0)
    finally:
        for attacker in attackers:
            attacker.close()
        if offboard is not None:
            offboard.stop()
        plant_proc.stop()
    assert offboard is not None
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return rc, data, plant_proc, offboard, sum(a.sent for a in attackers[0::2])


# -- fixtures -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def key(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_new_key(tmp_path_factory.mktemp("key") / "link.key").path


@pytest.fixture(scope="module")
def unsigned_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, ...]:
    tmp = tmp_path_factory.mktemp("unsigned")
    return fly(tmp, *FLIGHT, offboard_extra=DURATION)


@pytest.fixture(scope="module")
def signed_flight(tmp_path_factory: pytest.TempPathFactory, key: Path) -> Iterator[tuple[Any, ...]]:
    tmp = tmp_path_factory.mktemp("signed")
    log = tmp / "offboard.mcap"
    signing = ("--signing-key", str(key))
    yield (*fly(tmp, *FLIGHT, plant_extra=("--lockstep", *signing),
                offboard_extra=(*DURATION, "--log", str(log), *signing)), log)  # fmt: skip


# -- signing ----------------------------------------------------------------------------------
def test_the_signed_flight_equals_the_unsigned_one(
    unsigned_flight: tuple[Any, ...], signed_flight: tuple[Any, ...]
) -> None:
    rc_u, summary_u, _, offboard_u = unsigned_flight
    rc_s, summary_s, plant_s, offboard_s, _ = signed_flight
    assert rc_u == 0, offboard_u.text
    assert rc_s == 0, offboard_s.text + "\n" + plant_s.text
    loops = [line for p in (offboard_u, offboard_s) for line in p.lines if "loop:" in line]
    assert summary_s["metrics"] == summary_u["metrics"], loops  # lockstep: bit for bit
    assert summary_s["solver"]["calls"] == summary_u["solver"]["calls"] == 8 * 50 + 1
    ex = plant_s.exit_summary()
    assert ex["signing"] is True and ex["engagements"] == 1 and ex["failsafes"] == 0
    assert (ex["rx_unsigned"], ex["rx_bad_signature"], ex["rx_replayed"]) == (0, 0, 0)
    assert "link signed (key" in offboard_s.text and "0 unsigned" in offboard_s.text


def test_an_attacker_without_the_key_changes_nothing(
    tmp_path: Path, key: Path, signed_flight: tuple[Any, ...]
) -> None:
    other = bytes.fromhex("5a" * 32)
    rc, summary, plant_proc, offboard, sent = _attacked_flight(
        tmp_path, "signed-attacked", key=key, other_secret=other
    )
    assert rc == 0, offboard.text
    assert summary["metrics"] == signed_flight[1]["metrics"]  # not one bit different
    ex = plant_proc.exit_summary()
    assert ex["engagements"] == 1 and ex["failsafes"] == 0 and ex["armed"] is True
    assert ex["mode"] == "AUTO.LOITER"  # the offboard's own hand-back, not the attacker's
    assert ex["forced_disarms_refused"] == 0  # refused before the autopilot saw it
    assert ex["setpoints_rejected"] == 0 and ex["refused_from_strangers"] == {}
    unsigned_sent = bad_sent = sent // 2
    assert ex["rx_unsigned"] == unsigned_sent and ex["rx_bad_signature"] == bad_sent
    assert "frames not acted on: not signed with the key" in plant_proc.text
    assert "Forced disarm" not in plant_proc.text and "Failsafe" not in plant_proc.text
    # the offboard never trusted the spoofed heartbeat or the fake bundle
    m = re.search(r"not trusted (\d+) unsigned, (\d+) bad signature", offboard.text)
    assert m is not None and int(m.group(1)) == 4 and int(m.group(2)) == 4, offboard.text


def test_a_signed_flight_replayed_to_a_restarted_plant_is_refused(
    tmp_path: Path, key: Path, signed_flight: tuple[Any, ...]
) -> None:
    log = signed_flight[4]
    recorded = [m.data for m in open_flight_log(log).messages([raw_topic("tx")])]
    assert len(recorded) > 400  # the whole flight: heartbeats, commands, setpoints
    port = free_udp_port()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", port))
    listener.settimeout(30.0)
    proc = Proc(plant_args(port, FLIGHT[0], "--lockstep", "--signing-key", str(key)))
    try:
        _, vehicle_address = listener.recvfrom(512)  # the restarted plant's first packet
        for raw in recorded:
            listener.sendto(raw, vehicle_address)
            time.sleep(PACE_S)  # no datagram lost in a full socket buffer
        # the rate-limited warning says the running count: wait until it has them all
        assert proc.wait_for(f"{len(recorded)} replayed)", 30.0), proc.text
    finally:
        proc.stop()
        listener.close()
    ex = proc.exit_summary()
    assert ex["engagements"] == 0 and ex["armed"] is False and ex["setpoints_accepted"] == 0
    assert ex["rx_replayed"] == len(recorded) and ex["rx_packets"] == 0


# -- only the vehicle and its controller talk ----------------------------------------------------
def test_strangers_change_nothing_without_a_key(
    tmp_path: Path, unsigned_flight: tuple[Any, ...]
) -> None:
    rc, summary, plant_proc, offboard, sent = _attacked_flight(
        tmp_path, "unsigned-attacked", key=None, other_secret=None
    )
    assert rc == 0, offboard.text
    assert summary["metrics"] == unsigned_flight[1]["metrics"]
    ex = plant_proc.exit_summary()
    assert ex["engagements"] == 1 and ex["failsafes"] == 0 and ex["armed"] is True
    assert ex["mode"] == "AUTO.LOITER" and ex["forced_disarms_refused"] == 0
    refused = ex["refused_from_strangers"]
    assert refused == {"arm/disarm": 2, "mode change": 1, "param set": 3,
                       "setpoint": ATTACKS_PER_KIND}  # fmt: skip
    assert sum(refused.values()) == sent
    assert ex["controller"].startswith("system 1/191 at 127.0.0.1:")
    assert "refused arm/disarm from system 1/191 at" in plant_proc.text
    assert "[vehicle WARNING] Refused" in offboard.text  # the STATUSTEXT reached the offboard
    assert "warning: ignoring HEARTBEAT from system 1 at" in offboard.text
    assert "ignored 4 messages not from the vehicle" in offboard.text


def test_a_second_offboard_on_the_same_port_fails_clearly(tmp_path: Path) -> None:
    port = free_udp_port()
    first = Proc(offboard_args(port, "lqr", "--reference", "0,0"))
    try:
        assert first.wait_for("waiting for the autopilot", 60.0), first.text
        second = Proc(offboard_args(port, "lqr", "--reference", "0,0"))
        assert second.wait(60.0) == ExitCode.LINK
        assert "port in use by another process" in second.text, second.text
        assert "Traceback" not in second.text
    finally:
        first.stop()


def test_the_plant_takes_commands_only_from_its_controller_and_allowed_systems(
    tmp_path: Path,
) -> None:
    with plant(["--scenario", "hover", "--allow-sysid", "77"], tmp_path) as (proc, client):
        client.engage_px4()
        vehicle_address = next(iter(client.conn.clients))
        stranger = Attacker(245, 190)  # the controller's own ids, from another socket
        allowed = Attacker(77, 1)
        try:
            for msg in _plant_attack():
                stranger.send(vehicle_address, msg)
            allowed.send(
                vehicle_address,
                mavlink.MAVLink_param_set_message(1, 1, b"MPC_TKO_SPEED", 2.0,
                                                  mavlink.MAV_PARAM_TYPE_REAL32),
            )  # fmt: skip
            client.stream(0.0, 0.5, 1.0)  # the controller keeps flying meanwhile
            assert client.param_get("COM_OF_LOSS_T").param_value == 1.0
            assert client.param_get("MPC_THR_HOVER").param_value == 0.5
            assert math.isclose(client.param_get("MPC_TKO_SPEED").param_value, 2.0)
            hb = client.wait_for("HEARTBEAT", timeout_s=3.0)
            assert hb.custom_mode >> 16 == PX4_OFFBOARD and hb.base_mode & 128
            texts = [m.text for m in client.seen if m.get_type() == "STATUSTEXT"]
            assert any(t.startswith("Refused") and "245/190" in t for t in texts), texts
            # a forced disarm in flight, even from the controller: refused by default
            ack = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC)
            assert ack.result == mavlink.MAV_RESULT_DENIED
        finally:
            stranger.close()
            allowed.close()
        proc.stop()
        ex = _exit_summary(proc.stderr())
    assert ex["armed"] is True and ex["failsafes"] == 0 and ex["forced_disarms_refused"] == 1
    assert ex["refused_from_strangers"]["arm/disarm"] == 2
    assert ex["refused_from_strangers"]["setpoint"] == ATTACKS_PER_KIND


def _exit_summary(text: str) -> dict[str, Any]:
    for line in reversed(text.splitlines()):
        if "exit: {" in line:
            return dict(json.loads(line.split("exit: ", 1)[1]))
    raise AssertionError(f"no exit summary:\n{text}")


def test_signing_key_errors_are_one_line_and_exit_config(tmp_path: Path) -> None:
    bad = tmp_path / "bad.key"
    bad.write_text("not a key\n")
    bad.chmod(0o600)
    port = free_udp_port()
    for args in (
        plant_args(port, "hover", "--signing-key", str(tmp_path / "missing.key")),
        offboard_args(port, "lqr", "--signing-key", str(bad)),
    ):
        p = Proc(args)
        assert p.wait(60.0) == ExitCode.CONFIG, p.text
        assert "signing key" in p.text and "Traceback" not in p.text
