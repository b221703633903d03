"""The offboard process against PX4's own rules (issue 18: "Real PX4 throws the offboard out at
once"): a 1 Hz heartbeat, offboard loss after COM_OF_LOSS_T without a setpoint, late ACKs,
failsafe reasons as PX4 events, and a flight from the ground (take-off, control, landing).

All real UDP on loopback through the scripted autopilot (`fake_autopilot.FakeAutopilot`,
`px4_strict`), each flight bounded by its duration and the fake's own 60 s limit.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fake_autopilot import (
    LOITER,
    OFFBOARD,
    POSCTL,
    PX4_MAX_SETPOINT_GAP_S,
    FakeAutopilot,
    free_udp_port,
)

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log
from offboard.__main__ import main
from offboard.app import Options, run

ARM, SET_MODE, TAKEOFF, LAND = 400, 176, 22, 21


def strict(**kw: object) -> FakeAutopilot:
    return FakeAutopilot(free_udp_port(), px4_strict=True, **kw)  # type: ignore[arg-type]


def fly(fake: FakeAutopilot, *extra: str, reference: str = "0,0") -> int:
    fake.start()
    try:
        return main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                     "--reference", reference, *extra])  # fmt: skip
    finally:
        fake.stop()


def test_stock_px4_keeps_offboard_despite_late_acks_and_no_load_sensor(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Issue 18's flight: no load vector, a 1 Hz heartbeat; here also every ACK 0.3 s late,
    and PX4's first heartbeat after the switch still shows the old mode (it acknowledges
    before it publishes the new status)."""
    fake = strict(load_vector=False, ack_delay_s=0.3, stale_heartbeats=1)
    rc = fly(fake, "--duration", "2", reference="0,2")
    out = capsys.readouterr().out
    assert rc == ExitCode.OK, out
    assert "engaged: OFFBOARD, armed" in out and "handed back: AUTO.LOITER" in out
    assert "left offboard control" not in out
    assert "load sensor lost" in out  # without the load angle the loop holds, level
    assert fake.failsafes == 0 and fake.custom_mode == LOITER
    assert [c.command for c in fake.command_log] == [ARM, SET_MODE, SET_MODE]
    arm, hand_back = fake.command_log[0].received_s, fake.command_log[-1].received_s
    assert fake.max_setpoint_gap_s(arm, hand_back) < PX4_MAX_SETPOINT_GAP_S
    assert len([s for s in fake.setpoints if s.engaged]) >= 80  # ~50 Hz for 2 s


def test_failsafe_reason_is_printed_in_plain_words(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # One second after the switch the link loses every setpoint: PX4 falls back to POSCTL.
    fake = strict(drop_setpoints_after_s=1.0)
    log = tmp_path / "offboard.mcap"
    rc = fly(fake, "--duration", "20", "--log", str(log))
    out = capsys.readouterr().out
    assert rc == ExitCode.LOST, out
    assert fake.failsafes == 1 and fake.custom_mode == POSCTL
    assert "[vehicle event] Failsafe activated: switching to Position mode" in out
    said = (
        'the vehicle left offboard control (now POSCTL). The autopilot said: "Failsafe '
        'activated"; "Failsafe activated: switching to Position mode". Stopping; the '
        "autopilot's mode stands"
    )
    assert said in out and f"stopped: {said}" in out
    # No hand-back: the failsafe's mode stands (the only mode command is the switch to OFFBOARD).
    assert [c.command for c in fake.command_log] == [ARM, SET_MODE]
    assert fake.mode_commands() == [(OFFBOARD, 0)]
    events = [m.json() for m in open_flight_log(log).messages(["/offboard/events"])]
    assert {"source": "event", "severity": 2,
            "text": "Failsafe activated: switching to Position mode"} in events  # fmt: skip
    assert {"source": "offboard", "severity": None, "text": said} in events


def test_no_confirming_heartbeat_within_3_s_means_control_is_lost(
    capsys: pytest.CaptureFixture[str],
) -> None:
    fake = strict(stale_heartbeats=10)  # the switch is acknowledged, the heartbeat never agrees
    rc = fly(fake, "--duration", "20")
    out = capsys.readouterr().out
    assert rc == ExitCode.LOST, out
    assert (
        "the vehicle left offboard control: no heartbeat showed OFFBOARD, armed within 3 s of "
        "the acknowledged switch" in out
    )


def test_takeoff_from_the_ground_fly_and_land(capsys: pytest.CaptureFixture[str]) -> None:
    fake = strict(on_ground=True)  # the take-off point is 0.5 m below the local origin
    rc = fly(fake, "--duration", "1", "--land", "--takeoff-height", "3")
    out = capsys.readouterr().out
    assert rc == ExitCode.OK, out
    assert [c.command for c in fake.command_log] == [ARM, TAKEOFF, SET_MODE, LAND]
    takeoff = fake.commands_named(TAKEOFF)[0].params
    assert takeoff[6] == pytest.approx(488.0 + 3.0)  # PX4: above mean sea level
    assert takeoff[0] == 0.0 and all(math.isnan(p) for p in takeoff[3:6])  # yaw, lat, lon
    # Heights are above the take-off point, not the local origin.
    assert fake.max_height_m == pytest.approx(3.0, abs=0.05)
    assert "taking off to 3.0 m above the take-off point (491.00 m above mean sea level)" in out
    assert "engaged: OFFBOARD, armed" in out and "landed and disarmed" in out
    assert fake.landed_state == 1 and not fake.armed and fake.failsafes == 0
    assert [s for s in fake.setpoints if s.engaged]  # control ran from the hover
    arm, land = fake.command_log[0].received_s, fake.command_log[-1].received_s
    assert (
        fake.max_setpoint_gap_s(arm, land) < PX4_MAX_SETPOINT_GAP_S
    )  # streamed through take-off and control


def test_ardupilot_on_the_ground_asks_for_guided_and_sends_no_attitude_target_in_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """ArduCopter takes off in GUIDED (docs/offboard.md, "ArduCopter as it is"): GUIDED is the
    first mode asked for, and no SET_ATTITUDE_TARGET goes out while in it (ArduCopter would
    take it and leave its position hold). This fake cannot take off: the flight stops there."""
    fake = FakeAutopilot(free_udp_port(), ardupilot=True, on_ground=True)
    fake.params["GUID_OPTIONS"] = 8.0
    rc = fly(fake, "--autopilot", "ardupilot")
    out = capsys.readouterr().out
    assert rc == ExitCode.ENGAGE, out
    assert fake.mode_commands()[0][0] == 4  # GUIDED
    assert not fake.setpoints  # nothing was flown by attitude


def test_takeoff_height_below_cable_length_is_a_config_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["--controller", "lqr", "--takeoff-height", "1.8"]) == ExitCode.CONFIG
    assert "--takeoff-height 1.8 m is too low" in capsys.readouterr().out


def test_no_vehicle_on_the_link_exits_link() -> None:
    port = free_udp_port()
    opts = Options(connect=f"udpin:127.0.0.1:{port}", controller="lqr", scenario="hover",
                   connect_timeout_s=0.3)  # fmt: skip
    said: list[str] = []
    assert run(opts, said.append) == ExitCode.LINK
    assert any("no heartbeat" in line for line in said)
