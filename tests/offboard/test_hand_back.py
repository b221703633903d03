"""The hand-back at the end of a flight against an autopilot that refuses it (docs/offboard.md,
"Hand-back"): PX4 tries AUTO.LOITER then POSCTL, ArduCopter LOITER then ALT_HOLD, each with 3
tries of 0.5 s when unanswered; when every hold mode fails the process tells the pilot to take
over and exits ENGAGE (6). The process in this process, the scripted autopilot over real UDP on
loopback; each flight lasts 1 s of autopilot time.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fake_autopilot import AP_ALT_HOLD, AP_LOITER, LOITER, OFFBOARD, POSCTL, FakeAutopilot
from fake_autopilot import free_udp_port as _port

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log
from offboard.__main__ import main

GUIDED_NOGPS = 20
TAKE_OVER = "Take over with the RC or a ground station now"


def fly(fake: FakeAutopilot, *extra: str) -> int:
    fake.start()
    try:
        return main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                     "--reference", "0,0", "--duration", "1", *extra])  # fmt: skip
    finally:
        fake.stop()


def test_px4_refusing_every_hold_mode_exits_engage_and_says_take_over(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = FakeAutopilot(_port(), refuse_modes=frozenset({LOITER, POSCTL}))
    log = tmp_path / "offboard.mcap"
    rc = fly(fake, "--log", str(log))
    out = capsys.readouterr().out
    assert rc == ExitCode.ENGAGE == 6, out
    said = (
        "could not hand the vehicle back to a hold mode (AUTO.LOITER: DENIED; POSCTL: DENIED). "
        f"{TAKE_OVER}"
    )
    assert f"error: {said}" in out
    assert fake.mode_commands() == [(OFFBOARD, 0), (LOITER, 0), (POSCTL, 0)]
    assert fake.engaged  # still ours: nobody took it
    assert "summary: reference 0,0 / lqr" in out  # the flight is still summarised
    events = [m.json() for m in open_flight_log(log).messages(["/offboard/events"])]
    assert {"source": "offboard", "severity": None, "text": said} in events


def test_ardupilot_not_answering_any_hold_mode_exits_engage_after_3_tries_each(
    capsys: pytest.CaptureFixture[str],
) -> None:
    fake = FakeAutopilot(_port(), ardupilot=True,
                         unanswered_modes=frozenset({AP_LOITER, AP_ALT_HOLD}))  # fmt: skip
    fake.params["GUID_OPTIONS"] = 8.0
    rc = fly(fake, "--autopilot", "ardupilot")
    out = capsys.readouterr().out
    assert rc == ExitCode.ENGAGE, out
    unanswered = "no COMMAND_ACK for DO_SET_MODE after 3 tries of 0.5 s"
    assert f"error: could not hand the vehicle back to a hold mode (LOITER: {unanswered}" in out
    assert f"; ALT_HOLD: {unanswered}" in out and f". {TAKE_OVER}" in out
    assert fake.mode_commands() == [
        (GUIDED_NOGPS, 0),
        *((mode, i) for mode in (AP_LOITER, AP_ALT_HOLD) for i in range(3)),
    ]


def test_px4_hand_back_falls_back_to_posctl_and_exits_ok(
    capsys: pytest.CaptureFixture[str],
) -> None:
    fake = FakeAutopilot(_port(), unanswered_modes=frozenset({LOITER}))
    rc = fly(fake)
    out = capsys.readouterr().out
    assert rc == ExitCode.OK, out
    assert "handed back: POSCTL" in out and fake.custom_mode == POSCTL
    assert fake.mode_commands() == [(OFFBOARD, 0), (LOITER, 0), (LOITER, 1), (LOITER, 2),
                                    (POSCTL, 0)]  # fmt: skip
