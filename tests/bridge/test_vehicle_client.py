"""The vehicle client against a scripted autopilot on loopback UDP: engagement, the keep-alive,
refusals and the autopilot's reasons, lockstep answering, hand-back. (The two-process tests
with the real plant are in tests/system/test_two_process.py.)"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator

import pytest
from fake_autopilot import (
    AP_ALT_HOLD,
    AP_LOITER,
    LOITER,
    OFFBOARD,
    POSCTL,
    PX4_MAX_SETPOINT_GAP_S,
    FakeAutopilot,
    free_udp_port,
)

from mavlink_bridge.errors import LinkError
from mavlink_bridge.link import MavLink
from mavlink_bridge.modes import Flavour
from mavlink_bridge.vehicle_client import EngagementError, NoVehicleError, VehicleClient

HOVER_N = 49.05


@pytest.fixture
def port() -> int:
    return free_udp_port()


def make_client(port: int, autopilot: Flavour, log: list[str]) -> Iterator[VehicleClient]:
    link = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    try:
        yield VehicleClient(link, autopilot=autopilot, say=log.append)
    finally:
        link.close()


def run_with(fake: FakeAutopilot, autopilot: Flavour) -> Iterator[tuple[VehicleClient, list[str]]]:
    log: list[str] = []
    fake.start()
    try:
        for client in make_client(fake.port, autopilot, log):
            yield client, log
    finally:
        fake.stop()


@pytest.fixture
def px4(port: int) -> Iterator[tuple[VehicleClient, FakeAutopilot, list[str]]]:
    fake = FakeAutopilot(port)
    for client, log in run_with(fake, Flavour.PX4):
        yield client, fake, log


def test_px4_engagement_streams_first_and_keeps_streaming_after_the_ack(
    px4: tuple[VehicleClient, FakeAutopilot, list[str]],
) -> None:
    client, fake, log = px4
    client.wait_for_vehicle(5.0)
    setup = client.prepare(hover_thrust_n=HOVER_N, loop_rate_hz=50.0)
    assert setup.hover_normalised == pytest.approx(0.5) and setup.hover_source == "MPC_THR_HOVER"
    assert not setup.lockstep and setup.setpoint_timeout_s == pytest.approx(1.0)
    engagement = client.engage(hold_thrust_n=HOVER_N)
    assert fake.engaged and engagement.target == "OFFBOARD" and engagement.mode_before == LOITER
    assert [c[0] for c in fake.commands] == [400, 176]  # arm, then the switch to OFFBOARD
    before = [s for s in fake.setpoints if not s.engaged]
    assert len(before) >= 20  # >= 1 s at 20 Hz
    # In real time the keep-alive streams on after the ACK (the loop only fills it in).
    assert client.keepalive_on
    client.pump_for(0.5)
    after = [s for s in fake.setpoints if s.engaged]
    assert len(after) >= 8  # 20 Hz
    # Hold setpoints are level at hover thrust (0.5 normalised).
    assert all(s.thrust == pytest.approx(0.5) for s in fake.setpoints)
    assert all(abs(s.q[2]) < 1e-6 for s in fake.setpoints)
    assert any("engaged: OFFBOARD, armed" in line for line in log)
    assert client.release() == "AUTO.LOITER" and not client.keepalive_on
    assert fake.custom_mode == LOITER


def test_px4_refusal_names_the_rule(port: int) -> None:
    fake = FakeAutopilot(port, accept_mode=False)
    for client, _ in run_with(fake, Flavour.PX4):
        client.wait_for_vehicle(5.0)
        client.prepare(hover_thrust_n=HOVER_N)
        with pytest.raises(EngagementError, match=r"OFFBOARD refused.*DENIED.*streaming"):
            client.engage(hold_thrust_n=HOVER_N, prestream_s=1.1)


def test_ardupilot_refuses_without_guid_options_bit_3(port: int) -> None:
    fake = FakeAutopilot(port, ardupilot=True)
    for client, _ in run_with(fake, Flavour.ARDUPILOT):
        client.wait_for_vehicle(5.0)
        with pytest.raises(
            EngagementError, match=r"GUID_OPTIONS = 0 lacks bit 3.*set GUID_OPTIONS 8"
        ):
            client.prepare(hover_thrust_n=HOVER_N)
    assert not fake.commands and not fake.setpoints  # nothing was flown


def test_ardupilot_engages_guided_nogps_with_bit_3(port: int) -> None:
    fake = FakeAutopilot(port, ardupilot=True)
    fake.params["GUID_OPTIONS"] = 8.0 + 1.0
    for client, log in run_with(fake, Flavour.ARDUPILOT):
        said = log
        client.wait_for_vehicle(5.0)
        setup = client.prepare(hover_thrust_n=HOVER_N)
        assert setup.hover_source == "MOT_THST_HOVER" and setup.hover_normalised == pytest.approx(
            0.4
        )
        client.engage(hold_thrust_n=HOVER_N)
        assert fake.custom_mode == 20 and fake.armed
        assert client.release() == "LOITER"
    assert any("GUIDED_NOGPS" in line for line in said)


def test_lockstep_sets_step_rate_and_first_bundle_follows_engagement(port: int) -> None:
    fake = FakeAutopilot(port, lockstep=True, armed=True)
    for client, _ in run_with(fake, Flavour.PX4):
        client.wait_for_vehicle(5.0)
        setup = client.prepare(hover_thrust_n=HOVER_N, loop_rate_hz=25.0)
        assert setup.lockstep and setup.step_hz == 25.0 and fake.params["SIM_STEP_HZ"] == 25.0
        client.engage(hold_thrust_n=HOVER_N, lockstep=True)
        assert [c[0] for c in fake.commands] == [176]  # already armed: only the switch
        # In lockstep the keep-alive is off once engaged: only our answers reach the plant.
        assert not client.keepalive_on
        # Answer ten bundles; the fake advances only when each is answered.
        stamps = []
        for _ in range(200):
            client.pump(0.01)
            for b in client.take_bundles():
                stamps.append(b.estimate.stamp_ms)
                client.send_setpoint(0.0, HOVER_N, b.estimate.stamp_ms)
            if len(stamps) >= 10:
                break
        assert fake.engaged_at_ms is not None and stamps[0] == fake.engaged_at_ms
        assert stamps == [stamps[0] + 40 * k for k in range(len(stamps))]  # 25 Hz
        assert len(stamps) >= 10
        # the fake's thread may not have read the last answer yet: wait for it (bounded)
        for _ in range(200):
            engaged = [s.stamp_ms for s in fake.setpoints if s.engaged]
            if len(engaged) >= len(stamps):
                break
            client.pump(0.01)
        assert engaged == stamps  # nothing but the answers, one per bundle


def test_no_vehicle_times_out_with_advice(port: int) -> None:
    log: list[str] = []
    for client in make_client(port, Flavour.PX4, log):
        with pytest.raises(NoVehicleError) as err:
            client.wait_for_vehicle(0.3)
        assert isinstance(err.value, LinkError)  # the CLI's exit code LINK
    # It names the URL it listened on (not only PX4 SITL's default, which the advice gives).
    assert f"no heartbeat from system 1 component 1 on udpin:127.0.0.1:{port} within" in str(
        err.value
    )
    assert "PX4 SITL's onboard link sends to udp 14540" in str(err.value)


def test_missing_hover_param_asks_for_hover_thrust(port: int) -> None:
    fake = FakeAutopilot(port, params={"COM_OF_LOSS_T": 1.0})
    for client, _ in run_with(fake, Flavour.PX4):
        client.wait_for_vehicle(5.0)
        with pytest.raises(EngagementError, match="--hover-thrust"):
            client.prepare(hover_thrust_n=HOVER_N)
        setup = client.prepare(hover_thrust_n=HOVER_N, hover_normalised_override=0.3)
        assert setup.hover_source == "--hover-thrust" and client.scale is not None
        assert client.scale.to_normalised(HOVER_N)[0] == pytest.approx(0.3)
        assert math.isclose(client.scale.to_newton(0.3), HOVER_N)


# -- real PX4's rules (issue 18) ----------------------------------------------------------------
def strict(port: int, **kw: object) -> FakeAutopilot:
    """PX4 as the first real flight met it: 1 Hz heartbeat, no load vector, 1 s offboard loss."""
    return FakeAutopilot(port, px4_strict=True, load_vector=False, **kw)  # type: ignore[arg-type]


def wait_for_heartbeat_like_before(client: VehicleClient, timeout_s: float) -> None:
    """What engage() used to do after the ACK: wait for a heartbeat, sending nothing."""
    assert client.engagement is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        client.pump(0.02)
        if any(not client.shows_engaged(hb) for _, hb in client.heartbeats_after(
                client.engagement.ack_seq)):  # fmt: skip
            return


def test_without_keepalive_strict_px4_fails_safe_and_says_why(port: int) -> None:
    fake = strict(port)
    for client, log in run_with(fake, Flavour.PX4):
        client.keepalive_hz = None  # the old client: setpoints only while it streams on purpose
        client.wait_for_vehicle(5.0)
        client.prepare(hover_thrust_n=HOVER_N)
        client.engage(hold_thrust_n=HOVER_N)
        wait_for_heartbeat_like_before(client, 3.0)
        assert fake.failsafes == 1 and fake.custom_mode == POSCTL
        assert client.mode == "POSCTL"
        # The reason in plain words: PX4's text (its trailing tab stripped) and its event.
        assert "[vehicle CRITICAL] Failsafe activated" in log
        assert "[vehicle event] Failsafe activated: switching to Position mode" in log
        assert client.recent_reasons() == [
            "Failsafe activated",
            "Failsafe activated: switching to Position mode",
        ]  # "Armed by external command" is only information: not a reason


def test_keepalive_holds_offboard_against_strict_px4_whatever_the_latency(port: int) -> None:
    fake = strict(port, ack_delay_s=0.3)  # every ACK 0.3 s late
    for client, _ in run_with(fake, Flavour.PX4):
        client.wait_for_vehicle(5.0)
        client.prepare(hover_thrust_n=HOVER_N)
        engagement = client.engage(hold_thrust_n=HOVER_N)
        client.pump_for(2.5)  # no bundle ever closes; heartbeats come at 1 Hz
        assert fake.failsafes == 0 and fake.custom_mode == OFFBOARD
        after = [hb for _, hb in client.heartbeats_after(engagement.ack_seq)]
        assert after and all(client.shows_engaged(hb) for hb in after)
        assert client.release() == "AUTO.LOITER"
    arm = fake.commands_named(400)[0].received_s
    hand_back = fake.commands_named(176)[-1].received_s
    assert fake.max_setpoint_gap_s(arm, hand_back) < PX4_MAX_SETPOINT_GAP_S


def test_arming_refusal_names_the_autopilot_reason(port: int) -> None:
    fake = strict(port, arm_refusal=True)
    for client, _ in run_with(fake, Flavour.PX4):
        client.wait_for_vehicle(5.0)
        client.prepare(hover_thrust_n=HOVER_N)
        with pytest.raises(EngagementError) as err:
            client.engage(hold_thrust_n=HOVER_N, prestream_s=0.1)
    assert str(err.value) == (
        "arming refused: the autopilot answered DENIED. The autopilot said: "
        '"Arming denied: Resolve system health failures first". Check its pre-arm messages '
        "(sensors, safety switch, RC) and retry"
    )


# -- hand-back against an autopilot that refuses or does not answer ------------------------------
SET_MODE = 176
PX4_HOLDS, AP_HOLDS = (LOITER, POSCTL), (AP_LOITER, AP_ALT_HOLD)
TAKE_OVER = "Take over with the RC or a ground station now"


def engaged_fake(port: int, flavour: Flavour, **kw: object) -> FakeAutopilot:
    ardupilot = flavour is Flavour.ARDUPILOT
    fake = FakeAutopilot(port, ardupilot=ardupilot, **kw)  # type: ignore[arg-type]
    if ardupilot:
        fake.params["GUID_OPTIONS"] = 8.0
    return fake


def engage(client: VehicleClient) -> None:
    client.wait_for_vehicle(5.0)
    client.prepare(hover_thrust_n=HOVER_N)
    client.engage(hold_thrust_n=HOVER_N)


@pytest.mark.parametrize(
    ("flavour", "holds", "names"),
    [(Flavour.PX4, PX4_HOLDS, ("AUTO.LOITER", "POSCTL")),
     (Flavour.ARDUPILOT, AP_HOLDS, ("LOITER", "ALT_HOLD"))],
)  # fmt: skip
def test_hand_back_falls_back_when_the_first_hold_mode_is_denied(
    port: int, flavour: Flavour, holds: tuple[int, int], names: tuple[str, str]
) -> None:
    fake = engaged_fake(port, flavour, refuse_modes=frozenset({holds[0]}))
    for client, log in run_with(fake, flavour):
        engage(client)
        assert client.release() == names[1] and not client.keepalive_on
        assert f"handed back: {names[1]}" in log
    offboard = fake.mode_commands()[0]
    assert fake.mode_commands() == [offboard, (holds[0], 0), (holds[1], 0)]
    assert fake.custom_mode == holds[1]


@pytest.mark.parametrize(
    ("flavour", "holds"), [(Flavour.PX4, PX4_HOLDS), (Flavour.ARDUPILOT, AP_HOLDS)]
)
def test_hand_back_retries_an_unanswered_hold_mode_3_times_then_falls_back(
    port: int, flavour: Flavour, holds: tuple[int, int]
) -> None:
    fake = engaged_fake(port, flavour, unanswered_modes=frozenset({holds[0]}))
    for client, _ in run_with(fake, flavour):
        engage(client)
        client.release()
    offboard = fake.mode_commands()[0]
    assert fake.mode_commands() == [offboard, *((holds[0], i) for i in range(3)), (holds[1], 0)]
    tries = [c.received_s for c in fake.commands_named(SET_MODE)[1:]]
    # Each try waits its 0.5 s for the ACK (no upper bound: a loaded machine may be slower).
    assert all(b - a >= 0.5 - 0.02 for a, b in itertools.pairwise(tries))
    assert fake.custom_mode == holds[1]


@pytest.mark.parametrize(
    ("flavour", "holds", "names"),
    [(Flavour.PX4, PX4_HOLDS, ("AUTO.LOITER", "POSCTL")),
     (Flavour.ARDUPILOT, AP_HOLDS, ("LOITER", "ALT_HOLD"))],
)  # fmt: skip
@pytest.mark.parametrize("refusal", ["denied", "unanswered"])
def test_hand_back_that_fails_says_take_over_now(
    port: int, flavour: Flavour, holds: tuple[int, int], names: tuple[str, str], refusal: str
) -> None:
    modes = frozenset(holds)
    kw = {"refuse_modes": modes} if refusal == "denied" else {"unanswered_modes": modes}
    fake = engaged_fake(port, flavour, **kw)
    for client, _ in run_with(fake, flavour):
        engage(client)
        start = time.monotonic()
        with pytest.raises(EngagementError) as err:
            client.release()
        took_s = time.monotonic() - start
        # Until the very end the keep-alive fed the autopilot: it is still under our control.
        assert fake.engaged
    offboard = fake.mode_commands()[0]
    tries = range(1) if refusal == "denied" else range(3)
    assert fake.mode_commands() == [offboard, *((m, i) for m in holds for i in tries)]
    if refusal == "denied":
        reasons = f"{names[0]}: DENIED; {names[1]}: DENIED"
    else:
        unanswered = "no COMMAND_ACK for DO_SET_MODE after 3 tries of 0.5 s"
        reasons = f"{names[0]}: {unanswered}"
        assert f"{names[1]}: {unanswered}" in str(err.value)
        assert took_s >= 2 * 3 * 0.5 - 0.05  # 3 tries of 0.5 s for each hold mode
    assert str(err.value).startswith(f"could not hand the vehicle back to a hold mode ({reasons}")
    assert str(err.value).endswith(f". {TAKE_OVER}")
    hand_back = fake.commands_named(SET_MODE)[1:]
    assert (
        fake.max_setpoint_gap_s(hand_back[0].received_s, hand_back[-1].received_s)
        < PX4_MAX_SETPOINT_GAP_S
    )
