"""The vehicle client against a scripted autopilot on loopback UDP: engagement, refusals,
lockstep answering, hand-back. (The two-process tests with the real plant are in
test_offboard_integration.py.)"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from fake_autopilot import FakeAutopilot, free_udp_port

from mavlink_bridge.link import MavLink
from mavlink_bridge.modes import Flavour
from mavlink_bridge.vehicle_client import EngagementError, VehicleClient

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


def test_px4_engagement_streams_first_and_sends_nothing_between_mode_command_and_ack(
    px4: tuple[VehicleClient, FakeAutopilot, list[str]],
) -> None:
    client, fake, log = px4
    client.wait_for_vehicle(5.0)
    setup = client.prepare(hover_thrust_n=HOVER_N, loop_rate_hz=50.0)
    assert setup.hover_normalised == pytest.approx(0.5) and setup.hover_source == "MPC_THR_HOVER"
    assert not setup.lockstep and setup.setpoint_timeout_s == pytest.approx(1.0)
    client.engage(hold_thrust_n=HOVER_N)
    assert client.engaged() and fake.engaged
    assert [c[0] for c in fake.commands] == [400, 176]  # arm, then the switch to OFFBOARD
    before = [s for s in fake.setpoints if not s.engaged]
    assert len(before) >= 20  # >= 1 s at 20 Hz
    # Hold setpoints are level at hover thrust (0.5 normalised).
    assert all(s.thrust == pytest.approx(0.5) for s in before)
    assert all(abs(s.q[2]) < 1e-6 for s in before)
    # In lockstep, a setpoint sent after the switch but before the first engaged bundle would
    # answer it: none is.
    assert not [s for s in fake.setpoints if s.engaged]
    assert any("engaged: OFFBOARD" in line for line in log)
    assert client.release() == "AUTO.LOITER"
    assert fake.custom_mode == (4 << 16) | (3 << 24)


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
        client.engage(hold_thrust_n=HOVER_N)
        assert [c[0] for c in fake.commands] == [176]  # already armed: only the switch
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


def test_no_vehicle_times_out_with_advice(port: int) -> None:
    log: list[str] = []
    for client in make_client(port, Flavour.PX4, log):
        with pytest.raises(EngagementError, match=r"no heartbeat.*udpin:127.0.0.1:14540"):
            client.wait_for_vehicle(0.3)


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
