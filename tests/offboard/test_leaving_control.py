"""Leaving offboard control and losing telemetry (docs/offboard.md, "Engagement", "Hand-back",
"The loop"), each against the scripted autopilot over real UDP on loopback, real time:

- a pilot takes over (the mode switches by itself mid-flight) or disarms: exit 7 (LOST), the
  documented message, and the mode stands: no hand-back command is sent;
- telemetry pauses for less than the stop timeout: the held command is re-sent, then the safe
  hold (level, hover thrust) once the state is 0.5 s old, then control resumes, with the
  setpoint stream never interrupted;
- telemetry stops for good: the same hold, then after 5 s the documented stop (exit 7) and a
  hand-back (the vehicle still answers commands).

Every flight is bounded by `--duration` and the fake's own 60 s limit.
"""

from __future__ import annotations

import math

import pytest
from fake_autopilot import (
    AP_LOITER,
    LOITER,
    OFFBOARD,
    POSCTL,
    PX4_MAX_SETPOINT_GAP_S,
    FakeAutopilot,
    Setpoint,
)
from fake_autopilot import free_udp_port as _port

from mavlink_bridge.exit_codes import ExitCode
from offboard.__main__ import main
from slung_load_model import frames

GUIDED_NOGPS = 20
HOVER_NORMALISED = 0.5  # the fake's MPC_THR_HOVER
PHI_RAD = 0.2  # the load hangs off to the North: the controller's command is not the hold
STOP_MESSAGE = "Stopping; the autopilot's mode stands"
TELEMETRY_LOST = (
    "no telemetry for 5 s: stopping. Check the link and that the autopilot (or simulator) is "
    "still running"
)


def fly(fake: FakeAutopilot, *extra: str, autopilot: str = "px4") -> int:
    fake.start()
    try:
        return main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                     "--autopilot", autopilot, "--reference", "0,0", *extra])  # fmt: skip
    finally:
        fake.stop()


def is_hold(sp: Setpoint) -> bool:
    """Level at hover thrust: the safe hold (and the keep-alive's setpoint)."""
    pitch = frames.quaternion_to_euler(sp.q)[1]
    return abs(pitch) < 1e-6 and sp.thrust == pytest.approx(HOVER_NORMALISED, abs=1e-6)


# -- the vehicle leaves offboard control ---------------------------------------------------------
@pytest.mark.parametrize(
    ("autopilot", "take_over_mode", "name"),
    [("px4", POSCTL, "POSCTL"), ("px4", LOITER, "AUTO.LOITER"), ("ardupilot", AP_LOITER, "LOITER")],
)
def test_a_pilot_taking_over_stops_control_and_the_mode_stands(
    autopilot: str, take_over_mode: int, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    ardupilot = autopilot == "ardupilot"
    fake = FakeAutopilot(_port(), ardupilot=ardupilot, phi_rad=PHI_RAD, take_over_after_s=1.0,
                         take_over_mode=take_over_mode)  # fmt: skip
    if ardupilot:
        fake.params["GUID_OPTIONS"] = 8.0
    rc = fly(fake, "--duration", "6", autopilot=autopilot)
    out = capsys.readouterr().out
    assert rc == ExitCode.LOST == 7, out
    said = f"the vehicle left offboard control (now {name}). {STOP_MESSAGE}"
    assert said in out and f"stopped: {said}" in out
    # The pilot's mode stands: after the switch to offboard, no mode command at all.
    assert fake.mode_commands() == [(GUIDED_NOGPS if ardupilot else OFFBOARD, 0)]
    assert fake.custom_mode == take_over_mode and fake.armed
    assert fake.taken_over_s is not None
    assert "handed back" not in out


def test_disarming_in_flight_stops_control_without_a_hand_back(
    capsys: pytest.CaptureFixture[str],
) -> None:
    fake = FakeAutopilot(_port(), phi_rad=PHI_RAD, take_over_after_s=1.0, take_over_disarms=True)
    rc = fly(fake, "--duration", "6")
    out = capsys.readouterr().out
    assert rc == ExitCode.LOST, out
    assert f"the vehicle left offboard control (now OFFBOARD, disarmed). {STOP_MESSAGE}" in out
    assert fake.mode_commands() == [(OFFBOARD, 0)] and not fake.armed


# -- telemetry pauses, then comes back -----------------------------------------------------------
GAP_START_S, GAP_S = 1.0, 1.5  # after engagement (wall), well under the 5 s stop timeout
STALE_AFTER_S = 0.5  # LoopConfig.stale_after_s, the documented 0.5 s


def test_a_telemetry_pause_holds_then_resumes_control(capsys: pytest.CaptureFixture[str]) -> None:
    fake = FakeAutopilot(_port(), phi_rad=PHI_RAD, telemetry_gap_s=(GAP_START_S, GAP_S))
    rc = fly(fake, "--duration", "4")  # autopilot time, which runs on through the pause
    out = capsys.readouterr().out
    assert rc == ExitCode.OK, out
    assert fake.gap_bundles > 0 and fake.engaged_wall_s is not None
    g0 = fake.engaged_wall_s + GAP_START_S
    g1 = g0 + GAP_S
    engaged = [s for s in fake.setpoints if s.engaged]
    before = [s for s in engaged if s.received_s < g0]
    during = [s for s in engaged if g0 <= s.received_s < g1]
    after = [s for s in engaged if s.received_s >= g1]
    # The controller's command (the load is off to the North: it pitches after it).
    command = before[-1]
    assert not is_hold(command)
    assert sum(not is_hold(s) for s in before) >= 0.9 * len(before)
    # The stream never stops (the autopilot would fail safe), pause included.
    hand_back = fake.commands_named(176)[-1].received_s
    assert fake.max_setpoint_gap_s(fake.engaged_wall_s, hand_back) < PX4_MAX_SETPOINT_GAP_S
    # During the pause nothing new is known: every setpoint carries the last bundle's stamp,
    # and is the held command (re-sent) or the safe hold, nothing else.
    assert during and {s.stamp_ms for s in during} == {command.stamp_ms}
    assert all(is_hold(s) or (s.q, s.thrust) == (command.q, command.thrust) for s in during)
    # Phase 1, re-sending the held command until the state is STALE_AFTER_S old; phase 2, the
    # safe hold until telemetry comes back. (A keep-alive setpoint is also level at hover, so
    # the re-send phase may hold a stray one on a loaded machine; the hold phase may not.)
    hold_from = next(i for i in range(len(during)) if all(map(is_hold, during[i:])))
    resent = during[:hold_from]
    assert resent, "the held command is re-sent first"
    assert sum(not is_hold(s) for s in resent) >= 0.8 * len(resent)
    assert STALE_AFTER_S - 0.1 < during[hold_from].received_s - g0 < STALE_AFTER_S + 0.5
    assert g1 - during[hold_from].received_s > 0.5  # the hold lasted to the end of the pause
    # Phase 3: control resumes on the new telemetry.
    resumed = [s for s in after if s.received_s > g1 + 0.2]
    assert resumed and all(s.stamp_ms > command.stamp_ms for s in resumed)
    assert all((s.q, s.thrust) == (command.q, command.thrust) for s in resumed)
    assert "warning: no telemetry for 0.5" in out and "safe hold (level, hover thrust)" in out
    assert "telemetry usable again" in out and "resuming control" in out
    assert "handed back: AUTO.LOITER" in out


# -- telemetry stops for good --------------------------------------------------------------------
def test_telemetry_lost_for_good_holds_then_stops_after_5_s(
    capsys: pytest.CaptureFixture[str],
) -> None:
    fake = FakeAutopilot(_port(), phi_rad=PHI_RAD, telemetry_gap_s=(1.0, math.inf))
    rc = fly(fake, "--duration", "30")
    out = capsys.readouterr().out
    assert rc == ExitCode.LOST == 7, out
    assert TELEMETRY_LOST in out and f"stopped: {TELEMETRY_LOST}" in out
    assert fake.engaged_wall_s is not None
    g0 = fake.engaged_wall_s + 1.0
    # The vehicle still answers commands and never left offboard control: it is handed back.
    assert fake.mode_commands() == [(OFFBOARD, 0), (LOITER, 0)]
    assert "handed back: AUTO.LOITER" in out and fake.custom_mode == LOITER
    hand_back = fake.commands_named(176)[-1].received_s
    assert 5.0 - 0.1 < hand_back - g0 < 5.0 + 2.0  # the documented 5 s (loose above: load)
    # Until then the stream went on, and from 0.5 s on it was the safe hold only.
    assert fake.max_setpoint_gap_s(fake.engaged_wall_s, hand_back) < PX4_MAX_SETPOINT_GAP_S
    late = [s for s in fake.setpoints if g0 + 1.0 < s.received_s < hand_back]
    assert len(late) > 50 and all(map(is_hold, late))
