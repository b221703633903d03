"""Signals in the offboard process: SIGTERM and SIGINT inside an NMPC solve, during the
engagement, during the flight, during the hand-back.

A signal is not an error a controller may swallow: the NMPC's guard around its solver
catches `Exception`, and the offboard's SIGTERM (`Terminated`) is a `BaseException`, like
Ctrl-C's `KeyboardInterrupt`, so both pass it. The process then hands the vehicle back (or
says it could not) and exits with the documented code. Real signals, a real offboard process
over real UDP against the scripted autopilot; waits are on events (lines, packets), bounded.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from typing import Any

import pytest
from controller_support import compiled_controller
from fake_autopilot import FakeAutopilot, free_udp_port
from processes import Proc, offboard_args

from mavlink_bridge.exit_codes import ExitCode
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from offboard.app import Terminated, _sigterm_raises
from offboard.controller_api import Reference, SolveStatus
from slung_load_model import Params, state

LOITER = wire_mode(Flavour.PX4, FlightMode.LOITER).custom_mode
OFFBOARD = wire_mode(Flavour.PX4, FlightMode.OFFBOARD).custom_mode


class _SignallingSolver:
    """The compiled solver, sending `signum` to this very process as it is called."""

    def __init__(self, real: Any, signum: int) -> None:
        self.real, self.signum, self.calls = real, signum, 0

    def __call__(self, **kwargs: Any) -> Any:
        self.calls += 1
        os.kill(os.getpid(), self.signum)
        return self.real(**kwargs)

    def stats(self) -> Any:
        return self.real.stats()


@pytest.mark.parametrize(
    ("signum", "expected"),
    [(signal.SIGTERM, Terminated), (signal.SIGINT, KeyboardInterrupt)],
)
def test_a_signal_inside_an_nmpc_solve_is_not_swallowed(
    params: Params, monkeypatch: pytest.MonkeyPatch, signum: int, expected: type[BaseException]
) -> None:
    ctrl = compiled_controller("nmpc")
    ref = Reference.hover_at(params)
    x = state(phi_rad=0.3)
    assert ctrl.step(0.0, x, ref).diagnostics.status is SolveStatus.OK  # the real solver works
    signalling = _SignallingSolver(ctrl._built.function, signum)
    monkeypatch.setattr(ctrl, "_built", type(ctrl._built)(signalling, None, False))
    with _sigterm_raises(), pytest.raises(expected):
        ctrl.step(0.02, x, ref)
    assert signalling.calls == 1
    ctrl.reset()


# -- the process ------------------------------------------------------------------------------
@pytest.fixture
def fake_px4() -> Iterator[FakeAutopilot]:
    fake = FakeAutopilot(free_udp_port(), phi_rad=0.2)
    fake.start()
    try:
        yield fake
    finally:
        fake.stop()


def _wait(cond: Any, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


pytestmark = pytest.mark.slow


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_mid_flight_with_the_nmpc_hands_back_and_exits_ok(
    fake_px4: FakeAutopilot, signum: int
) -> None:
    off = Proc(offboard_args(fake_px4.port, "nmpc", "--reference", "0,0"))
    try:
        assert off.wait_for("flying", 90.0), off.text
        _wait(lambda: sum(s.engaged for s in fake_px4.setpoints) >= 25, "25 engaged setpoints")
        off.p.send_signal(signum)
        rc = off.wait(30.0)
    finally:
        off.stop()
    assert rc == ExitCode.OK, off.text
    assert "interrupted: handing the vehicle back" in off.text
    assert "handed back: AUTO.LOITER" in off.text
    assert fake_px4.custom_mode == LOITER
    assert "solver_error" not in off.text and "Terminated" not in off.text  # never swallowed


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_the_offboard_switch_is_unacknowledged_still_hands_back(
    signum: int,
) -> None:
    """The OFFBOARD command went out, its ACK is 1.5 s late: the vehicle may already be
    ours, so the interrupted process hands it back before it exits."""
    fake = FakeAutopilot(free_udp_port(), ack_delay_s=1.5, armed=True)
    fake.start()
    off = Proc(offboard_args(fake.port, "lqr", "--reference", "0,0"))
    try:
        assert off.wait_for("switching to OFFBOARD", 90.0), off.text
        _wait(lambda: fake.custom_mode == OFFBOARD, "the switch to reach the fake")
        off.p.send_signal(signum)
        rc = off.wait(30.0)
    finally:
        off.stop()
        fake.stop()
    assert "interrupted before the flight began" in off.text
    assert "handing the vehicle back" in off.text and "handed back: AUTO.LOITER" in off.text
    assert fake.custom_mode == LOITER
    assert rc == ExitCode.OK, off.text


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_hand_back_says_take_over_and_exits_engage(signum: int) -> None:
    fake = FakeAutopilot(free_udp_port(), lockstep=True, phi_rad=0.2)
    fake.start()
    off = Proc(offboard_args(fake.port, "lqr", "--reference", "0,0", "--duration", "1"))
    try:
        assert off.wait_for("flying", 90.0), off.text
        fake.ack_delay_s = 5.0  # the hand-back's ACK will be late: the signal lands in the wait
        assert off.wait_for("handing the vehicle back", 90.0), off.text
        off.p.send_signal(signum)
        rc = off.wait(30.0)
    finally:
        off.stop()
        fake.stop()
    assert rc == ExitCode.ENGAGE, off.text
    assert "interrupted before the vehicle was handed back: take over with the RC now" in off.text
    assert "summary:" in off.text  # the summary and the log are still written
