"""The client's engagement on a lossy link (issue 14), on the scripted link and clock of
test_vehicle_client_in_process: a lost ACK is retried (8 tries for arming and the switch),
the keep-alive streams through every wait, and in lockstep its stamp cannot answer the
plant's first steps while the switch is retried."""

from __future__ import annotations

import pytest
from test_vehicle_client_in_process import (
    ACCEPTED,
    HOVER_N,
    PX4_POSCTL,
    T0,
    ScriptedAutopilot,
    bundle,
    client,
    heartbeat,
    with_heartbeat,
)

from mavlink_bridge import codec
from mavlink_bridge.vehicle_client import ENGAGE_RETRIES, EngagementError


def test_a_lost_switch_ack_in_lockstep_leaves_the_plants_steps_to_the_controller() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with_heartbeat(ap, c, heartbeat(PX4_POSCTL.custom_mode, armed=True))
    bundle(ap, 0.5, 500)  # telemetry before the switch
    # the first switch is accepted but its ACK is lost; the plant's first lockstep bundle
    # (stamp 1300) arrives while the client waits, the retry is acknowledged
    ap.answer(codec.CMD_DO_SET_MODE, [None], [(0.05, ACCEPTED)])
    bundle(ap, 1.3, 1300)
    c.engage(hold_thrust_n=HOVER_N, lockstep=True)
    mode_sent = [t - T0 for t, _ in ap.sent_of("COMMAND_LONG")]
    assert len(mode_sent) == 2 and mode_sent[1] - mode_sent[0] == pytest.approx(0.5)
    during = [m for t, m in ap.sent_of("SET_ATTITUDE_TARGET") if t - T0 > mode_sent[0] + 1e-9]
    assert len(during) >= 9  # the keep-alive streamed through the wait (20 Hz, 0.5 s)
    # ... but never with a stamp that would release the plant's awaited step (1300)
    assert {m.time_boot_ms for m in during} == {499}
    assert not c.keepalive_on  # lockstep: off from the ACK, the controller answers
    # the next hold (the hand-back) carries the newest stamp again
    c.send_hold()
    assert ap.sent_of("SET_ATTITUDE_TARGET")[-1][1].time_boot_ms == 1300


def test_in_real_time_the_keepalive_keeps_the_newest_stamp_through_a_retry() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with_heartbeat(ap, c, heartbeat(PX4_POSCTL.custom_mode, armed=True))
    bundle(ap, 0.5, 500)
    ap.answer(codec.CMD_DO_SET_MODE, [None], [(0.05, ACCEPTED)])
    bundle(ap, 1.3, 1300)
    c.engage(hold_thrust_n=HOVER_N)
    stamps = [m.time_boot_ms for _, m in ap.sent_of("SET_ATTITUDE_TARGET")]
    assert stamps[-1] == 1300 and c.keepalive_on


def test_arming_and_the_switch_are_tried_8_times() -> None:
    ap = ScriptedAutopilot()
    c, _ = client(ap)
    with_heartbeat(ap, c, heartbeat(PX4_POSCTL.custom_mode, armed=False))
    ap.answer(codec.CMD_ARM_DISARM, *([[None]] * (ENGAGE_RETRIES - 1)))  # the 8th is answered
    ap.answer(codec.CMD_DO_SET_MODE, *([[None]] * ENGAGE_RETRIES))
    with pytest.raises(EngagementError, match=r"no COMMAND_ACK for DO_SET_MODE after 8 tries"):
        c.engage(hold_thrust_n=HOVER_N)
    kinds = [m.command for _, m in ap.sent_of("COMMAND_LONG")]
    assert kinds == [codec.CMD_ARM_DISARM] * 8 + [codec.CMD_DO_SET_MODE] * 8
    assert ENGAGE_RETRIES == 8
