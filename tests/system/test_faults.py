"""Degraded links, end to end: the plant and the offboard as real processes, the fault proxy
(tools/fault_proxy.py, in this process's thread) between them on loopback UDP.

    plant --udpout--> proxy (listen) -> proxy (target) --> offboard's udpin

Delays are per direction ("each way"): 50 ms each way is a 100 ms round trip. Every run is
bounded in time, every process stopped in `finally`; nothing is timed: the tests compare
settle times (autopilot time, from the summaries), exit codes, counters and logged states.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fake_autopilot import free_udp_port
from fault_proxy import FaultProxy, FaultSpec
from processes import Proc, offboard_args, plant_args

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.flight_log import open_flight_log

pytestmark = pytest.mark.slow
RUN_TIMEOUT_S = 240.0  # far above a normal run (an 8 s flight takes ~15 s of wall time)
SETTLE_TOLERANCE = 0.10  # issue 14: within 10 % of the clean link's settle time


@contextmanager
def proxied(
    forward: FaultSpec, back: FaultSpec, seed: int = 1
) -> Iterator[tuple[int, int, FaultProxy]]:
    """(port the plant sends to, port the offboard listens on, the running proxy)."""
    offboard_port = free_udp_port()
    proxy = FaultProxy(("127.0.0.1", 0), ("127.0.0.1", offboard_port), forward=forward,
                       back=back, seed=seed, duration_s=RUN_TIMEOUT_S + 60.0)  # fmt: skip
    proxy.start()
    try:
        yield proxy.listen_address[1], offboard_port, proxy
    finally:
        proxy.stop()


def fly_through(
    tmp: Path, name: str, forward: FaultSpec, back: FaultSpec, *,
    plant_extra: tuple[str, ...] = (), offboard_extra: tuple[str, ...] = (),
    duration_s: float = 8.0, linger_s: float = 0.0, seed: int = 1,
) -> tuple[int, dict[str, Any], Proc, Proc, FaultProxy]:  # fmt: skip
    """The damping scenario with the NMPC through the proxy; (rc, summary, plant, offboard,
    proxy). `linger_s`: keep the plant flying (in its hold) that long after the offboard
    exits, so its log shows what the hold does."""
    summary = tmp / f"{name}-summary.json"
    with proxied(forward, back, seed) as (plant_port, offboard_port, proxy):
        plant = Proc(plant_args(plant_port, "damping", "--log", str(tmp / f"{name}-plant.mcap"),
                                *plant_extra))  # fmt: skip
        offboard: Proc | None = None
        try:
            offboard = Proc(offboard_args(offboard_port, "nmpc", "--scenario", "damping",
                                          "--duration", str(duration_s), "--summary",
                                          str(summary), *offboard_extra))  # fmt: skip
            rc = offboard.wait(RUN_TIMEOUT_S)
            if linger_s:
                plant.wait_for("never printed", linger_s)  # a bounded wait, not a timing
        finally:
            if offboard is not None:
                offboard.stop()
            plant.stop()
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return rc, data, plant, offboard, proxy


def settle_s(summary: dict[str, Any]) -> float:
    value = summary["metrics"]["settle_5deg_s"]
    assert value is not None, summary["metrics"]
    return float(value)


@pytest.fixture(scope="module")
def clean_real_time(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("clean")
    rc, summary, _, offboard, proxy = fly_through(tmp, "clean", FaultSpec(), FaultSpec())
    assert rc == ExitCode.OK, offboard.text
    assert proxy.stats.forward.dropped == proxy.stats.back.dropped == 0
    return summary


def test_20_percent_loss_and_50_ms_each_way_settle_like_the_clean_link(
    tmp_path: Path, clean_real_time: dict[str, Any]
) -> None:
    lossy = FaultSpec(loss=0.2, delay_ms=50.0)
    rc, summary, plant, offboard, proxy = fly_through(tmp_path, "lossy", lossy, lossy)
    assert rc == ExitCode.OK, offboard.text
    # handed back to a hold mode: AUTO.LOITER, or POSCTL when three LOITER requests or their
    # ACKs were all lost (20 % each way: 4.7 % of hand-backs)
    assert "engaged: OFFBOARD, armed" in offboard.text and "handed back: " in offboard.text
    # the link really was that bad, both ways
    for d in (proxy.stats.forward, proxy.stats.back):
        assert 0.1 < d.dropped_loss / d.packets_in < 0.3 and d.delayed == d.packets_out
    assert "link guard:" in offboard.text and "TRIPPED" not in offboard.text
    clean, degraded = settle_s(clean_real_time), settle_s(summary)
    # Not later than 10 % after the clean link (measured: +3 %). Earlier is no degradation:
    # the settle time moves in steps of a fraction of the swing period (a peak just under or
    # over 5 deg), and a perturbed run has been seen to settle a step earlier (2.5 s).
    assert degraded <= (1.0 + SETTLE_TOLERANCE) * clean, (clean, degraded)
    assert summary["metrics"]["final_abs_phi_deg"] < 5.0
    assert plant.exit_summary()["failsafes"] == 0


def test_200_ms_each_way_is_detected_handed_back_and_not_flown_into_the_ground(
    tmp_path: Path,
) -> None:
    slow = FaultSpec(delay_ms=200.0)
    rc, _, plant, offboard, _ = fly_through(tmp_path, "slow", slow, slow, duration_s=20.0,
                                            linger_s=3.0)  # fmt: skip
    assert rc == ExitCode.DEGRADED, offboard.text
    assert "link degraded: the round trip to the vehicle is" in offboard.text
    assert "handed back: AUTO.LOITER" in offboard.text
    ex = plant.exit_summary()
    assert ex["mode"] == "AUTO.LOITER" and ex["armed"] and ex["failsafes"] == 0
    # Not flown into the ground: the plant's own truth, through the hand-back and 3 s of its
    # hold. Without the guard this link let the vehicle fall 1.8 m in 4 s and the load spin
    # (docs/faults.md); the tolerance is the hold's own recovery from a 75 deg swing.
    log = open_flight_log(tmp_path / "slow-plant.mcap")
    z = [m.json()["z_m"] for m in log.messages(["/sim/truth"])]
    assert len(z) > 100 and min(z) > z[0] - 1.0, (z[0], min(z))


def test_without_the_guard_200_ms_each_way_loses_the_swing_and_exits_0(tmp_path: Path) -> None:
    """What the guard is for (issue 14): the same link, the guard off: it flies on, badly."""
    slow = FaultSpec(delay_ms=200.0)
    rc, summary, _, offboard, _ = fly_through(tmp_path, "unguarded", slow, slow,
                                              offboard_extra=("--no-delay-guard",))  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert summary["metrics"]["settle_5deg_s"] is None  # never settles in 8 s
    assert "TRIPPED" not in offboard.text


def test_delay_compensation_settles_200_ms_each_way(
    tmp_path: Path, clean_real_time: dict[str, Any]
) -> None:
    slow = FaultSpec(delay_ms=200.0)
    compensate = ("--delay-compensation", "auto")
    rc, summary, _, offboard, _ = fly_through(
        tmp_path, "compensated", slow, slow, offboard_extra=compensate
    )
    assert rc == ExitCode.OK, offboard.text
    assert "delay compensation auto" in offboard.text
    # settled, and by the end hanging still (the clean link: 3.06 s; measured 4.0 s here)
    assert settle_s(summary) < 2.0 * settle_s(clean_real_time)
    assert summary["metrics"]["final_abs_phi_deg"] < 1.0


def test_offboard_is_accepted_with_half_the_setpoints_lost(tmp_path: Path) -> None:
    """50 % of what the offboard sends is lost (setpoints, commands): the keep-alive streams
    through every ACK wait, so PX4's 'setpoints for 1 s above 2 Hz' rule still holds."""
    rc, _, plant, offboard, proxy = fly_through(
        tmp_path, "uplink", FaultSpec(), FaultSpec(loss=0.5), duration_s=2.0
    )
    assert "engaged: OFFBOARD, armed" in offboard.text and "refused" not in offboard.text
    assert "flying damping with nmpc" in offboard.text
    assert "summary: damping / nmpc" in offboard.text
    # The hand-back afterwards goes through the same lossy uplink: its 3 tries for each of the
    # 2 hold modes are all lost with probability 0.5^6 (1.6 %), and then the process says so
    # and exits ENGAGE (test_hand_back.py tests that path on its own). Either way, no traceback.
    handed_back = "handed back: " in offboard.text
    assert rc == (ExitCode.OK if handed_back else ExitCode.ENGAGE), offboard.text
    assert handed_back or "Take over with the RC or a ground station now" in offboard.text
    assert "Traceback" not in offboard.text
    assert plant.exit_summary()["engagements"] == 1
    assert proxy.stats.back.dropped_loss > 0.3 * proxy.stats.back.packets_in


@pytest.fixture(scope="module")
def clean_lockstep(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Proc]:
    tmp = tmp_path_factory.mktemp("lockstep")
    rc, summary, plant, offboard, _ = fly_through(tmp, "ls-clean", FaultSpec(), FaultSpec(),
                                                  plant_extra=("--lockstep",))  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert plant.exit_summary()["lockstep_resends"] == 0
    return summary, plant


def test_lockstep_with_lost_and_doubled_datagrams_equals_the_clean_run(
    tmp_path: Path, clean_lockstep: tuple[dict[str, Any], Proc]
) -> None:
    # a chosen telemetry datagram and a chosen setpoint lost, plus 2 % loss and 2 %
    # duplicates each way. (10 % was measured equal too, docs/faults.md; but then a step
    # whose re-sends all fail for 1 s, a lockstep failsafe, becomes a chance of about 1 % a
    # flight: not for a test that must pass on a busy machine.)
    forward = FaultSpec(loss=0.02, dup=0.02, drop=(300,))
    back = FaultSpec(loss=0.02, dup=0.02, drop=(40,))
    rc, summary, plant, offboard, proxy = fly_through(tmp_path, "ls-lossy", forward, back,
                                                      plant_extra=("--lockstep",))  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    clean, clean_plant = clean_lockstep
    ex = plant.exit_summary()
    assert ex["lockstep_resends"] >= 1 and ex["failsafes"] == 0
    assert "lockstep repairs:" in offboard.text
    assert proxy.stats.forward.duplicated + proxy.stats.back.duplicated >= 1
    # bit for bit: the clean lockstep run equals the in-process simulation (test_two_process)
    assert summary["metrics"] == clean["metrics"]
    assert summary["solver"]["calls"] == clean["solver"]["calls"]
    # the last answer and the hand-back can share a datagram batch (test_two_process)
    assert abs(ex["lockstep_steps"] - clean_plant.exit_summary()["lockstep_steps"]) <= 1
