"""A delayed link in 3-D, end to end: the 3-D plant and the offboard flying nmpc3d as real
processes, the fault proxy (tools/fault_proxy.py, in this process's thread) between them on
loopback UDP, as tests/system/test_faults.py does in the plane. The delay guard trips on a
200 ms each-way link and hands back to the hold; the delay compensation (the 3-D prediction)
flies the same link and settles the swing. Bounded runs, every process stopped; nothing timed
(settle times are autopilot time, from the summaries)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from fake_autopilot import free_udp_port
from fault_proxy import FaultProxy, FaultSpec
from processes import Proc, offboard_args, plant_args

from mavlink_bridge.exit_codes import ExitCode

pytestmark = pytest.mark.slow
RUN_TIMEOUT_S = 240.0
SCENARIO = "damping_3d"
SLOW = FaultSpec(delay_ms=200.0)


def fly_through3(
    tmp: Path, name: str, link: FaultSpec, *, offboard_extra: tuple[str, ...] = (),
    duration_s: float = 8.0,
) -> tuple[int, dict[str, Any], Proc, Proc]:  # fmt: skip
    """damping_3d with nmpc3d through the proxy (the same faults both ways)."""
    summary = tmp / f"{name}-summary.json"
    offboard_port = free_udp_port()
    proxy = FaultProxy(("127.0.0.1", 0), ("127.0.0.1", offboard_port), forward=link, back=link,
                       seed=1, duration_s=RUN_TIMEOUT_S + 60.0)  # fmt: skip
    proxy.start()
    try:
        plant = Proc(plant_args(proxy.listen_address[1], SCENARIO))
        offboard: Proc | None = None
        try:
            offboard = Proc(offboard_args(offboard_port, "nmpc3d", "--scenario", SCENARIO,
                                          "--duration", str(duration_s), "--summary",
                                          str(summary), *offboard_extra))  # fmt: skip
            rc = offboard.wait(RUN_TIMEOUT_S)
        finally:
            if offboard is not None:
                offboard.stop()
            plant.stop()
    finally:
        proxy.stop()
    data = json.loads(summary.read_text()) if summary.exists() else {}
    return rc, data, plant, offboard


def test_3d_200_ms_each_way_trips_the_guard_and_is_handed_back(tmp_path: Path) -> None:
    rc, _, plant, offboard = fly_through3(tmp_path, "slow3d", SLOW, duration_s=20.0)
    assert rc == ExitCode.DEGRADED, offboard.text
    assert "link degraded: the round trip to the vehicle is" in offboard.text
    assert "handed back: AUTO.LOITER" in offboard.text
    ex = plant.exit_summary()
    assert ex["mode"] == "AUTO.LOITER" and ex["armed"] and ex["failsafes"] == 0


@pytest.fixture(scope="module")
def clean3d(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    rc, summary, _, offboard = fly_through3(tmp_path_factory.mktemp("clean3d"), "clean3d",
                                            FaultSpec())  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert summary["metrics"]["swing_settle_s"] is not None
    return summary


def test_3d_without_the_guard_200_ms_each_way_never_settles(tmp_path: Path) -> None:
    """What the guard and the compensation are for, in 3-D: the same link flown plainly."""
    rc, summary, _, offboard = fly_through3(tmp_path, "unguarded3d", SLOW,
                                            offboard_extra=("--no-delay-guard",))  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert summary["metrics"]["swing_settle_s"] is None  # measured: still 55 deg at 8 s


def test_3d_delay_compensation_flies_200_ms_each_way_and_settles(
    tmp_path: Path, clean3d: dict[str, Any]
) -> None:
    compensate = ("--delay-compensation", "auto")
    rc, summary, _, offboard = fly_through3(tmp_path, "compensated3d", SLOW,
                                            offboard_extra=compensate)  # fmt: skip
    assert rc == ExitCode.OK, offboard.text
    assert "delay compensation auto" in offboard.text and "TRIPPED" not in offboard.text
    m, clean = summary["metrics"], clean3d["metrics"]["swing_settle_s"]
    # settled, and by the end hanging still (measured: 3.9 s against the clean link's 2.9 s)
    assert m["swing_settle_s"] is not None and m["swing_settle_s"] < 2.0 * clean, (m, clean)
    assert m["final_abs_phi_deg"] < 1.0
