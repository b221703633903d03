"""The vehicle client listens to its vehicle only, on real loopback sockets: it locks onto the
sender of the first heartbeat, ignores (and announces) a spoofed heartbeat or telemetry from
another address or system, and reports a safety parameter changed behind its back."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fake_autopilot import free_udp_port

from mavlink_bridge import codec
from mavlink_bridge.dialect import mavlink
from mavlink_bridge.link import MavLink
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from mavlink_bridge.vehicle_client import VehicleClient

PUMP_S = 0.3
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _heartbeat(mode: FlightMode, armed: bool) -> object:
    row = wire_mode(Flavour.PX4, mode)
    base = ARMED if armed else mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, row.custom_mode, 4, 3
    )


def _param(name: str, value: float) -> object:
    return mavlink.MAVLink_param_value_message(
        name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, 20, 3
    )


@pytest.fixture
def setup() -> Iterator[tuple[VehicleClient, MavLink, MavLink, MavLink, list[str]]]:
    port = free_udp_port()
    said: list[str] = []
    link = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191)
    vehicle = MavLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    stranger = MavLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    other_system = MavLink(f"udpout:127.0.0.1:{port}", source_system=9, source_component=1)
    client = VehicleClient(link, say=said.append, keepalive_hz=None)
    try:
        yield client, vehicle, stranger, other_system, said
    finally:
        for x in (link, vehicle, stranger, other_system):
            x.close()


def _pump(client: VehicleClient, rounds: int = 3) -> None:
    for _ in range(rounds):
        client.pump(PUMP_S / rounds)


def test_a_spoofed_heartbeat_from_another_sender_changes_nothing(setup: tuple) -> None:  # type: ignore[type-arg]
    client, vehicle, stranger, other_system, said = setup
    vehicle.send(_heartbeat(FlightMode.OFFBOARD, True))
    client.wait_for_vehicle(5.0)
    lock = client.lock
    assert lock is not None and lock.system == 1
    assert lock.address is not None and lock.address[1] == vehicle.conn.port.getsockname()[1]
    assert any("locked onto the vehicle" in line for line in said)
    seen = client.heartbeats_received
    stranger.send(_heartbeat(FlightMode.POSITION, False))  # same ids, another address
    other_system.send(_heartbeat(FlightMode.POSITION, False))
    # fake telemetry from the stranger: a position 25 m away
    stranger.send(mavlink.MAVLink_local_position_ned_message(1000, 25.0, 0, -10, 0, 0, 0))
    _pump(client)
    assert client.heartbeats_received == seen
    assert client.heartbeat is not None and client.shows_engaged(client.heartbeat)
    assert client.strangers_ignored == 3 and len(client.strangers) == 2
    assert sum("warning: ignoring HEARTBEAT from system" in line for line in said) == 2
    # the vehicle itself is still heard
    vehicle.send(_heartbeat(FlightMode.OFFBOARD, True))
    _pump(client)
    assert client.heartbeats_received == seen + 1
    # and our traffic goes to the vehicle only
    client.link.send(codec.encode_heartbeat())
    assert vehicle.poll(PUMP_S) and stranger.poll(PUMP_S) == []


def test_a_safety_parameter_changed_behind_our_back_is_reported(setup: tuple) -> None:  # type: ignore[type-arg]
    client, vehicle, _, _, said = setup
    vehicle.send(_heartbeat(FlightMode.LOITER, False))
    client.wait_for_vehicle(5.0)
    vehicle.send(_param("COM_OF_LOSS_T", 1.0))  # as known before the flight
    vehicle.send(_param("MIS_TAKEOFF_ALT", 2.5))  # not a safety parameter
    _pump(client)
    assert client.param_changes == []
    vehicle.send(_param("COM_OF_LOSS_T", 60.0))  # PX4 announces a change with PARAM_VALUE
    vehicle.send(_param("MIS_TAKEOFF_ALT", 9.0))
    vehicle.send(_param("COM_OF_LOSS_T", 60.0))  # the same value again: no new change
    _pump(client)
    assert [(c.name, c.old_value, c.new_value) for c in client.param_changes] == [
        ("COM_OF_LOSS_T", 1.0, 60.0)
    ]
    assert any("COM_OF_LOSS_T changed from 1 to 60" in line for line in said)
    assert any(n.source == "param" and n.is_warning for n in client.notices)
