"""`--paper-timing` (docs/offboard.md, docs/controllers.md): re-solve every 1/3 s, i.e. every
round(rate / 3) cycles (10 at 30 Hz, 17 at 50 Hz), re-sending the held command in between.

The scripted autopilot in lockstep (every bundle answered, deterministic) reports a load angle
that changes every step, so a controller run every cycle changes its command every cycle; with
paper timing the command may change only on the solve cycles, and there it is the controller's
answer to that very bundle. The offboard process runs in this process, over real UDP on loopback.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from fake_autopilot import FakeAutopilot, Setpoint, free_udp_port

from offboard.__main__ import main
from offboard.controllers import LqrController
from offboard.mission import Mission
from slung_load_model import Params, frames, state

DURATION_S = 2.0


def swinging(t_s: float) -> float:
    """The load angle the fake reports at its autopilot time [rad]: never the same twice, and
    small enough (< 0.13 rad) that the LQR's pitch (3.5 rad per rad of phi) never saturates."""
    return 0.1 * math.sin(2.0 * t_s) + 0.01 * t_s


def fly(tmp_path: Path, rate_hz: int, *extra: str) -> tuple[list[Setpoint], dict[str, object]]:
    fake = FakeAutopilot(free_udp_port(), lockstep=True, load_angle=swinging)
    summary = tmp_path / f"summary-{rate_hz}{'-'.join(extra)}.json"
    fake.start()
    try:
        rc = main(["--connect", f"udpin:127.0.0.1:{fake.port}", "--controller", "lqr",
                   "--reference", "0,0", "--rate", str(rate_hz), "--duration", str(DURATION_S),
                   "--summary", str(summary), *extra])  # fmt: skip
    finally:
        fake.stop()
    assert rc == 0
    answers = sorted((s for s in fake.setpoints if s.engaged), key=lambda s: s.stamp_ms)
    stamps = [s.stamp_ms for s in answers]
    assert len(set(stamps)) == len(stamps), "lockstep: exactly one answer per bundle"
    assert len(answers) >= DURATION_S * rate_hz
    return answers, json.loads(summary.read_text())


def changed(answers: list[Setpoint]) -> list[int]:
    """The cycles whose command differs from the one before."""
    commands = [(s.q, s.thrust) for s in answers]
    return [k for k in range(1, len(commands)) if commands[k] != commands[k - 1]]


@pytest.mark.parametrize(("rate_hz", "every"), [(30, 10), (50, 17)])
def test_paper_timing_resolves_every_third_of_a_second_and_holds_in_between(
    rate_hz: int, every: int, tmp_path: Path, params: Params
) -> None:
    answers, summary = fly(tmp_path, rate_hz, "--paper-timing")
    n = len(answers)
    solve_cycles = list(range(0, n, every))
    # Held (the same q and thrust, bit for bit) between solves, a new command on each solve.
    assert changed(answers) == solve_cycles[1:]
    solver = summary["solver"]
    assert isinstance(solver, dict) and solver["calls"] == len(solve_cycles)
    # Each solve answers its own bundle: the LQR's command for the load angle it reported.
    lqr, reference = LqrController(params), Mission.fixed(0.0, 0.0, params).reference(0.0)
    for k in solve_cycles:
        phi = swinging(answers[k].stamp_ms / 1e3)
        theta = lqr.step(0.0, state(phi_rad=phi), reference).command.theta_rad
        sent = -frames.quaternion_to_euler(answers[k].q)[1]
        assert sent == pytest.approx(theta, abs=1e-5), k  # float32 on the wire, both ways


def test_without_paper_timing_the_command_changes_every_cycle(tmp_path: Path) -> None:
    answers, summary = fly(tmp_path, 30)
    assert changed(answers) == list(range(1, len(answers)))
    solver = summary["solver"]
    assert isinstance(solver, dict) and solver["calls"] == len(answers)
