"""The control loop's rules (docs/offboard.md, "The loop"), in process and in milliseconds.

`ControlLoop` runs against `ScriptedVehicle`, a `VehicleClient` whose link is replaced by a
script: bundles (real `StateEstimate` / `ReceivedBundle` records) and heartbeats delivered
at given times of an injected wall clock, which only `pump()` advances (as a blocking
receive: to the next scripted message, else by its timeout). Setpoints are recorded instead
of sent. The controller is the real LQR (microseconds a step), wrapped to record its calls.
Each test states the rule it checks.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, cast

import numpy as np
import pytest

from mavlink_bridge.codec import ARMED_FLAG, Heartbeat, StateEstimate
from mavlink_bridge.link import MavLink
from mavlink_bridge.modes import Flavour, FlightMode, wire_mode
from mavlink_bridge.vehicle_client import Engagement, ReceivedBundle, VehicleClient, VehicleNotice
from offboard.controller_api import (
    Command,
    ControlOutput,
    FallbackKind,
    Reference,
    SolveStatus,
)
from offboard.controllers import make_controller
from offboard.diagnostics import DiagnosticsLog
from offboard.errors import OffboardError
from offboard.loop import ControlLoop, LoopConfig, StopReason, describe_record
from offboard.mission import Mission
from slung_load_model import FloatArray, Params
from slung_load_model.params import default_params
from slung_load_model.scenario import load_scenario

OFFBOARD = wire_mode(Flavour.PX4, FlightMode.OFFBOARD).custom_mode
POSCTL = wire_mode(Flavour.PX4, FlightMode.POSITION).custom_mode
T_BOOT0_US = 7_000_000  # the autopilot booted 7 s before the first bundle
WALL0_S = 1000.0


def heartbeat(mode: int, *, armed: bool = True) -> Heartbeat:
    return Heartbeat(1, 1, 2, 12, ARMED_FLAG if armed else 0, mode, 4)


def estimate(
    t_s: float,
    x: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    *,
    theta_rad: float = 0.0,
    load_valid: bool = True,
    load_age_s: float = 0.0,
    position_age_s: float = 0.0,
    attitude_age_s: float = 0.0,
) -> StateEstimate:
    """A bundle `t_s` seconds of autopilot time after the first one."""
    t_us = T_BOOT0_US + round(t_s * 1e6)
    return StateEstimate(
        t_boot_s=t_us / 1e6,
        t_boot_us=t_us,
        stamp_ms=t_us // 1000,
        x=np.array(x, dtype=float),
        theta_rad=theta_rad,
        cable_tension_n=4.9,
        attitude_age_s=attitude_age_s,
        position_age_s=position_age_s,
        load_age_s=load_age_s,
        load_valid=load_valid,
        bundle_complete=load_valid,
    )


class Clock:
    def __init__(self) -> None:
        self.t = WALL0_S

    def __call__(self) -> float:
        return self.t


@dataclasses.dataclass
class Sent:
    theta_rad: float
    thrust_n: float
    stamp_ms: int
    wall_s: float


class ScriptedVehicle(VehicleClient):
    """A vehicle client on a script instead of a link (see the module docstring)."""

    MAX_PUMPS = 100_000  # a loop that never ends fails instead of hanging

    def __init__(self, clock: Clock, *, confirm: bool = True) -> None:
        super().__init__(cast(MavLink, None), wall_clock_s=clock, keepalive_hz=None)
        self.clock = clock
        self.rx_seq = 10
        self.engagement = Engagement(
            ack_seq=10, wall_s=clock.t, mode_before=POSCTL, target="OFFBOARD"
        )
        self.script: list[tuple[float, Any]] = []
        self.pumps: list[float] = []
        self.sent: list[Sent] = []
        self.clamp_above_n = math.inf
        if confirm:
            self.heartbeat_at(0.0, heartbeat(OFFBOARD))

    # -- the script (times in wall seconds after the ACK) ---------------------------------
    def bundle_at(self, after_s: float, est: StateEstimate) -> None:
        self._add(after_s, est)

    def heartbeat_at(self, after_s: float, hb: Heartbeat) -> None:
        self._add(after_s, hb)

    def notice_at(self, after_s: float, text: str, severity: int = 2) -> None:
        self._add(after_s, VehicleNotice(0.0, text, severity, "text"))

    def _add(self, after_s: float, item: Any) -> None:
        self.script.append((WALL0_S + after_s, item))
        self.script.sort(key=lambda e: e[0])

    # -- what the loop calls -----------------------------------------------------------------
    def pump(self, timeout_s: float = 0.0) -> int:
        self.pumps.append(timeout_s)
        if len(self.pumps) > self.MAX_PUMPS:
            raise RuntimeError("the loop did not stop")
        if self.script and self.script[0][0] <= self.clock.t + timeout_s:
            self.clock.t = max(self.clock.t, self.script[0][0])
        else:
            self.clock.t += timeout_s
            return 0
        n = 0
        while self.script and self.script[0][0] <= self.clock.t:
            _, item = self.script.pop(0)
            self.rx_seq += 1
            n += 1
            if isinstance(item, StateEstimate):
                self.bundles.append(ReceivedBundle(item, self.clock.t, self.rx_seq))
            elif isinstance(item, Heartbeat):
                self.heartbeat = item
                self.heartbeat_history.append((self.rx_seq, item))
            else:
                self.notices.append(dataclasses.replace(item, wall_s=self.clock.t))
        return n

    def send_setpoint(self, theta_rad: float, thrust_n: float, stamp_ms: int) -> bool:
        self.sent.append(Sent(theta_rad, thrust_n, stamp_ms, self.clock.t))
        return thrust_n > self.clamp_above_n


class RecordingController:
    """The real LQR, recording what each step got; `fail` makes it report a failure."""

    def __init__(self, params: Params, *, fail: bool = False) -> None:
        self.inner = make_controller("lqr", params)
        self.name = "lqr"
        self.fail = fail
        self.calls: list[tuple[float, FloatArray, Reference, float | None]] = []

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_rad: float | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput:
        self.calls.append((t_s, np.array(x), ref, theta_rad))
        out = self.inner.step(t_s, x, ref, theta_rad)
        if not self.fail:
            return out
        d = dataclasses.replace(
            out.diagnostics,
            status=SolveStatus.NOT_CONVERGED,
            fallback=FallbackKind.LQR,
            message=f"no luck {len(self.calls)}",
            solve_time_s=0.0125,
        )
        return ControlOutput(out.command, d)

    def reset(self) -> None:
        self.inner.reset()


class RecordingDiagnostics:
    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []

    def write(self, *args: Any) -> None:
        self.rows.append(args)


@pytest.fixture(scope="module")
def params() -> Params:
    return default_params()


def make_loop(
    params: Params,
    vehicle: ScriptedVehicle,
    config: LoopConfig,
    *,
    mission: Mission | None = None,
    controller: RecordingController | None = None,
    diagnostics: RecordingDiagnostics | None = None,
) -> tuple[ControlLoop, RecordingController, list[str]]:
    said: list[str] = []
    ctrl = controller or RecordingController(params)
    loop = ControlLoop(
        vehicle,
        ctrl,
        params,
        mission or Mission.fixed(0.0, 0.0, params),
        config,
        diagnostics=cast(DiagnosticsLog, diagnostics),
        say=said.append,
        wall_clock_s=vehicle.clock,
    )
    return loop, ctrl, said


def hover(params: Params) -> Command:
    return Command(0.0, params.physics.hover_thrust_n)


def is_hold(s: Sent, params: Params) -> bool:
    return s.theta_rad == 0.0 and s.thrust_n == params.physics.hover_thrust_n


OFF_X = (0.3, -0.2, 0.1, 0.0, 0.05, 0.0)  # away from the reference: the LQR does not hover


# -- lockstep -----------------------------------------------------------------------------------
def test_lockstep_answers_every_bundle_in_order_with_its_stamp_until_the_duration(
    params: Params,
) -> None:
    """Lockstep: every bundle is answered, in order, stamped with its time_boot_ms; the
    duration is autopilot time; pumps wait 10 ms; several bundles in one pump are all
    answered."""
    v = ScriptedVehicle(Clock())
    for k in range(12):  # two bundles per delivery, 1 ms of wall time apart
        v.bundle_at(0.001 * (k // 2), estimate(0.02 * k, OFF_X))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.2))
    result = loop.run()
    assert result.reason is StopReason.DURATION
    assert result.duration_s == pytest.approx(0.2)
    assert result.message == ""
    assert result.record is loop.record and result.timer is loop.timer
    assert [s.stamp_ms for s in v.sent] == [(T_BOOT0_US + 20_000 * k) // 1000 for k in range(11)]
    assert [c[0] for c in ctrl.calls] == pytest.approx([0.02 * k for k in range(11)])
    assert set(v.pumps) == {0.01}
    assert not any(is_hold(s, params) for s in v.sent)
    assert loop.timer.skipped_bundles == 0 and loop.timer.resends == 0
    assert len(result.record.t_s) == 11


def test_the_duration_is_reached_at_its_exact_stamp_not_before(params: Params) -> None:
    """The mission stops on the first bundle whose scenario time reaches the duration."""
    v = ScriptedVehicle(Clock())
    for k in range(6):
        v.bundle_at(0.001 * k, estimate(0.1 * k))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.3))
    assert loop.run().reason is StopReason.DURATION
    assert len(v.sent) == 4 and loop.t_s == pytest.approx(0.3)


def test_without_a_duration_the_loop_flies_until_asked_to_stop(params: Params) -> None:
    """No duration (`--reference`): until Ctrl-C, which stops with INTERRUPTED."""
    v = ScriptedVehicle(Clock())
    for k in range(40):
        v.bundle_at(0.001 * k, estimate(0.02 * k))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True))
    result = loop.run(should_stop=lambda: len(v.sent) >= 30)
    assert result.reason is StopReason.INTERRUPTED
    assert len(v.sent) == 30 and result.message == "" and loop.stop_message == ""


def test_run_before_the_engagement_is_refused(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    v.engagement = None
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True))
    with pytest.raises(
        OffboardError, match=r"^ControlLoop\.run\(\) before the vehicle was engaged$"
    ):
        loop.run()


# -- real time ----------------------------------------------------------------------------------
def test_real_time_runs_one_cycle_per_period_phase_locked_to_telemetry(params: Params) -> None:
    """Real time: telemetry at the loop rate (with jitter) is answered bundle by bundle as it
    arrives; a new bundle starts a cycle once 0.75 period has passed since the last."""
    v = ScriptedVehicle(Clock())
    jitter = [0.0, 0.002, -0.002, 0.001, -0.001] * 4
    arrivals = [0.02 * k + jitter[k] for k in range(20)]
    for k, t in enumerate(arrivals):
        v.bundle_at(t, estimate(0.02 * k, OFF_X))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(rate_hz=50.0, duration_s=0.38))
    assert loop.run().reason is StopReason.DURATION
    walls = [s.wall_s - WALL0_S for s in v.sent]
    assert walls == pytest.approx(arrivals)
    assert [c[0] for c in ctrl.calls] == pytest.approx([0.02 * k for k in range(20)])
    assert loop.timer.skipped_bundles == 0 and loop.timer.resends == 0
    assert loop.timer.latencies_s == pytest.approx([0.0] * 20)


def test_faster_telemetry_is_superseded_not_queued(params: Params) -> None:
    """Telemetry faster than the loop: each cycle answers the newest bundle, no earlier than
    0.75 period after the last cycle; the bundles never answered are counted as superseded."""
    v = ScriptedVehicle(Clock())
    for k in range(41):  # 100 Hz telemetry, 50 Hz loop: a cycle every 15 ms
        v.bundle_at(0.01 * k, estimate(0.01 * k, OFF_X))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(rate_hz=50.0, duration_s=0.4))
    assert loop.run().reason is StopReason.DURATION
    walls = np.array([s.wall_s - WALL0_S for s in v.sent])
    assert np.diff(walls) == pytest.approx([0.015] * (len(walls) - 1))
    answered = np.array([c[0] for c in ctrl.calls])
    assert np.all(answered <= walls + 1e-9) and np.all(answered >= walls - 0.01 - 1e-9)
    assert loop.timer.skipped_bundles == 41 - len(v.sent)
    assert loop.timer.resends == 0


def test_real_time_waits_for_the_phase_and_supersedes_bundles_in_one_pump(params: Params) -> None:
    """A bundle that arrives early waits (in pumps of at most 5 ms) for 0.75 period after the
    last cycle; bundles arriving together count all but the newest as superseded; without a
    pending bundle the loop pumps 2 ms."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.bundle_at(0.002, estimate(0.002))  # 2 ms after the first cycle: waits until 7.5 ms
    v.bundle_at(0.030, estimate(0.01))  # three at once: two superseded
    v.bundle_at(0.030, estimate(0.02))
    v.bundle_at(0.030, estimate(0.03, OFF_X))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(rate_hz=100.0, duration_s=0.03))
    assert loop.run().reason is StopReason.DURATION
    walls = [s.wall_s - WALL0_S for s in v.sent]
    assert walls[:2] == pytest.approx([0.0, 0.0075])
    assert 0.0225 <= walls[2] <= 0.0245  # a re-send at 1.5 periods, in 2 ms pumps
    assert walls[3] == pytest.approx(walls[2] + 0.0075)
    assert loop.timer.skipped_bundles == 2 and loop.timer.resends == 1
    assert v.sent[2].stamp_ms == v.sent[1].stamp_ms
    assert [c[0] for c in ctrl.calls] == pytest.approx([0.0, 0.002, 0.03])
    assert loop.timer.latencies_s == pytest.approx([0.0, 0.0055, walls[3] - 0.03])
    waiting = v.pumps[v.pumps.index(0.002) :]
    assert max(waiting) <= 0.005 + 1e-12
    assert 0.002 in v.pumps and any(0.0 < p < 0.002 for p in v.pumps)


def test_a_pending_bundle_waits_in_pumps_of_at_most_5_ms(params: Params) -> None:
    """The wait for the phase is cut into pumps of at most 5 ms (so heartbeats are read)."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.bundle_at(0.001, estimate(0.001))  # 1 ms after the first cycle at 10 Hz: wait 74 ms
    loop, _, _ = make_loop(params, v, LoopConfig(rate_hz=10.0, duration_s=0.001))
    assert loop.run().reason is StopReason.DURATION
    assert v.sent[1].wall_s - WALL0_S == pytest.approx(0.075)
    assert v.pumps.count(0.005) >= 14


def test_without_new_telemetry_the_held_command_is_resent_then_hold_then_lost(
    params: Params,
) -> None:
    """Real time, telemetry stops: at 1.5 periods the held command is re-sent with the newest
    stamp (a re-send, no latency sample, no record sample); once the newest bundle is more
    than 0.5 s old the re-send is the safe hold, with a warning; after 5 s without any bundle
    the loop stops with TELEMETRY_LOST."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0, OFF_X))
    for k in range(1, 5):
        v.heartbeat_at(float(k), heartbeat(OFFBOARD))
    loop, ctrl, said = make_loop(params, v, LoopConfig(rate_hz=50.0))
    result = loop.run()
    assert result.reason is StopReason.TELEMETRY_LOST
    assert result.message == (
        "no telemetry for 5 s: stopping. Check the link and that the autopilot (or simulator)"
        " is still running"
    )
    assert said[-1] == result.message
    assert v.clock.t - WALL0_S == pytest.approx(5.0, abs=0.003)
    assert v.clock.t - WALL0_S > 5.0
    first, resends = v.sent[0], v.sent[1:]
    assert len(ctrl.calls) == 1 and not is_hold(first, params)
    assert {s.stamp_ms for s in resends} == {first.stamp_ms}
    gaps = np.diff([s.wall_s for s in v.sent])
    assert gaps == pytest.approx([0.03] * len(gaps), abs=0.0021)
    assert min(gaps) >= 0.03
    held = [s for s in resends if s.wall_s - WALL0_S <= 0.5]
    hold = [s for s in resends if s.wall_s - WALL0_S > 0.5]
    assert held and all(
        (s.theta_rad, s.thrust_n) == (first.theta_rad, first.thrust_n) for s in held
    )
    assert hold and all(is_hold(s, params) for s in hold)
    assert loop.timer.resends == len(resends)
    assert len(loop.timer.latencies_s) == 1
    assert loop.record.hold_cycles == len(hold)
    assert len(loop.record.t_s) == 1
    warnings = [s for s in said if s.startswith("warning")]
    assert len(warnings) == 1
    assert re.fullmatch(
        r"warning: no telemetry for 0\.5\d s at t=0\.00 s: safe hold \(level, hover thrust\)",
        warnings[0],
    )


def test_telemetry_lost_counts_wall_time_since_the_newest_bundle(params: Params) -> None:
    """The 5 s are counted from the newest bundle received, not from the start; lockstep too."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.bundle_at(4.0, estimate(0.02))
    for k in range(1, 9):
        v.heartbeat_at(float(k), heartbeat(OFFBOARD))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True, telemetry_lost_after_s=5.0))
    assert loop.run().reason is StopReason.TELEMETRY_LOST
    assert v.clock.t - WALL0_S == pytest.approx(9.0, abs=0.011)
    assert len(v.sent) == 2


def test_no_bundle_at_all_is_telemetry_lost_after_5_s(params: Params) -> None:
    """Before the first bundle nothing is sent by the loop (the keep-alive fills that gap)."""
    v = ScriptedVehicle(Clock())
    for k in range(1, 6):
        v.heartbeat_at(float(k), heartbeat(OFFBOARD))
    loop, _, said = make_loop(params, v, LoopConfig(rate_hz=50.0, telemetry_lost_after_s=2.0))
    result = loop.run()
    assert result.reason is StopReason.TELEMETRY_LOST
    assert result.message.startswith("no telemetry for 2 s: stopping.")
    assert v.clock.t - WALL0_S == pytest.approx(2.0, abs=0.003)
    assert v.sent == [] and said == [result.message]
    assert result.duration_s == 0.0 and loop.t_s == 0.0


def test_a_resend_after_a_usable_bundle_in_lockstep_never_happens(params: Params) -> None:
    """Lockstep answers bundles only: no re-sends while the plant waits."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.bundle_at(1.0, estimate(0.02))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.02))
    assert loop.run().reason is StopReason.DURATION
    assert len(v.sent) == 2 and loop.timer.resends == 0


# -- leaving offboard control --------------------------------------------------------------------
def test_a_heartbeat_in_another_mode_after_the_ack_stops_with_the_autopilots_reasons(
    params: Params,
) -> None:
    """A heartbeat after the ACK showing another mode: VEHICLE_LEFT, the message naming the
    mode and the autopilot's recent warnings; nothing is sent after it."""
    v = ScriptedVehicle(Clock())
    for k in range(50):
        v.bundle_at(0.02 * k, estimate(0.02 * k))
    v.notice_at(0.49, "Failsafe activated")
    v.heartbeat_at(0.5, heartbeat(POSCTL))
    loop, _, said = make_loop(params, v, LoopConfig(rate_hz=50.0))
    result = loop.run()
    assert result.reason is StopReason.VEHICLE_LEFT
    expected = (
        'the vehicle left offboard control (now POSCTL). The autopilot said: "Failsafe activated"'
        ". Stopping; the autopilot's mode stands"
    )
    assert result.message == expected and loop.stop_message == expected
    assert said[-1] == expected
    assert max(s.wall_s for s in v.sent) - WALL0_S < 0.5
    assert len(v.sent) == 25


def test_vehicle_left_is_checked_before_the_bundles_of_the_same_pump(params: Params) -> None:
    """Lockstep too; a bundle that came with the heartbeat is not answered."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.bundle_at(0.1, estimate(0.02))
    v.heartbeat_at(0.1, heartbeat(OFFBOARD, armed=False))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True))
    result = loop.run()
    assert result.reason is StopReason.VEHICLE_LEFT
    assert "(now OFFBOARD, disarmed)" in result.message
    assert len(v.sent) == 1


def test_no_confirming_heartbeat_within_3_s_is_leaving_control(params: Params) -> None:
    """The watch runs on the loop's clock: no confirmation within 3 s of the ACK."""
    v = ScriptedVehicle(Clock(), confirm=False)
    for k in range(200):
        v.bundle_at(0.02 * k, estimate(0.02 * k))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True))
    result = loop.run()
    assert result.reason is StopReason.VEHICLE_LEFT
    assert "no heartbeat showed OFFBOARD, armed within 3 s" in result.message
    assert v.clock.t - WALL0_S == pytest.approx(3.3, abs=0.025)  # + 0.3 s listening for reasons


# -- paper timing ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("rate_hz", "every"), [(50.0, 17), (30.0, 10), (20.0, 7), (1.0, 1)])
def test_paper_timing_block_length_is_round_rate_over_3(rate_hz: float, every: int) -> None:
    assert LoopConfig(rate_hz=rate_hz, paper_timing=True).resolve_every == every


def test_paper_timing_solves_every_17_cycles_and_resends_the_held_command(params: Params) -> None:
    """Paper timing at 50 Hz: a solve every round(50/3) = 17 cycles, the held command re-sent
    (as fresh answers, recorded) in between."""
    v = ScriptedVehicle(Clock())
    for k in range(60):
        v.bundle_at(0.001 * k, estimate(0.02 * k, OFF_X if k % 2 else (0.1,) * 6))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(lockstep=True, paper_timing=True))
    loop.run(should_stop=lambda: len(v.sent) >= 60)
    assert [round(c[0] / 0.02) for c in ctrl.calls] == [0, 17, 34, 51]
    for start in (0, 17, 34, 51):
        block = v.sent[start : start + 17]
        assert len({(s.theta_rad, s.thrust_n) for s in block}) == 1
    assert v.sent[0].thrust_n != v.sent[17].thrust_n
    assert len(loop.record.t_s) == 60 and len(loop.record.solve_times_s) == 4
    assert loop.timer.resends == 0


def test_paper_timing_tolerates_half_a_cycle_of_early_stamps(params: Params) -> None:
    """Real-time stamps jitter: a bundle up to half a cycle early still starts the next solve
    (at 50 Hz a solve 16.5 cycles on is due, one 16.4 cycles on is not)."""
    v = ScriptedVehicle(Clock())
    times = [0.0, 0.1, 0.2, 0.328, 0.33, 0.34, 0.35]  # 16.4, 16.5, 17, 17.5 cycles
    for k, t in enumerate(times):
        v.bundle_at(0.02 * k, estimate(t))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(lockstep=True, paper_timing=True))
    loop.run(should_stop=lambda: len(v.sent) >= len(times))
    assert [c[0] for c in ctrl.calls] == pytest.approx([0.0, 0.33])


def test_without_paper_timing_every_bundle_is_solved(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    for k in range(5):
        v.bundle_at(0.001 * k, estimate(0.02 * k))
    loop, ctrl, _ = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.08))
    loop.run()
    assert len(ctrl.calls) == 5


# -- anchoring ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("start_xz", "first_xz"),
    [((2.0, -1.5), (-3.0, 4.0)), ((-2.0, 1.5), (3.0, -4.0)), ((0.0, 0.0), (1.0, 2.0))],
)
def test_positions_are_anchored_at_the_first_bundle_to_the_scenarios_start(
    params: Params, start_xz: tuple[float, float], first_xz: tuple[float, float]
) -> None:
    """Anchoring: the vehicle is taken to be at the scenario's initial position at the first
    bundle after engagement; the offset stays for the flight; scenario time counts from that
    bundle's autopilot time; velocities and the load are not shifted."""
    base = load_scenario("step")
    x0 = np.array(base.initial_state, dtype=float)
    x0[0], x0[1] = start_xz
    scenario = dataclasses.replace(base, initial_state=x0)
    mission = Mission(name="shifted", params=params, scenario=scenario)
    v = ScriptedVehicle(Clock())
    fx, fz = first_xz
    states = [(fx, fz, 0.1, -0.2, 0.05, 0.3), (fx + 0.5, fz - 0.25, 0.0, 0.0, 0.0, 0.0)]
    for k, s in enumerate(states):
        v.bundle_at(0.001 * k, estimate(0.02 * k, s, theta_rad=0.01 * (k + 1)))
    loop, ctrl, _ = make_loop(
        params, v, LoopConfig(lockstep=True, duration_s=0.02), mission=mission
    )
    loop.run()
    sx, sz = start_xz
    got = [c[1] for c in ctrl.calls]
    assert got[0] == pytest.approx([sx, sz, 0.1, -0.2, 0.05, 0.3])
    assert got[1] == pytest.approx([sx + 0.5, sz - 0.25, 0.0, 0.0, 0.0, 0.0])
    assert [c[0] for c in ctrl.calls] == pytest.approx([0.0, 0.02])
    assert [c[3] for c in ctrl.calls] == pytest.approx([0.01, 0.02])
    refs = [c[2] for c in ctrl.calls]
    want = mission.reference(0.02)
    assert np.array_equal(refs[1].state, want.state) and np.array_equal(refs[1].input, want.input)
    assert np.array_equal(loop.record.state_array(), np.array(got))
    assert loop.record.x_ref_m == [mission.reference_xz_m(0.0)[0], mission.reference_xz_m(0.02)[0]]


# -- safe hold -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        ({"load_valid": False}, "load sensor lost"),
        ({"load_age_s": 0.51}, "load sensor lost"),
        ({"position_age_s": 0.51}, "stale state (position 0.51 s, attitude 0.00 s old)"),
        ({"attitude_age_s": 0.6}, "stale state (position 0.00 s, attitude 0.60 s old)"),
    ],
)
def test_unusable_telemetry_holds_level_at_hover_thrust_with_the_reason(
    params: Params, bad: dict[str, Any], reason: str
) -> None:
    """Load lost or a part of the bundle more than 0.5 s old: the safe hold (level, hover
    thrust), counted, warned once per reason with the time; control resumes, with a line,
    when the telemetry is usable again; held cycles are not flight samples."""
    v = ScriptedVehicle(Clock())
    kinds = ["ok", "bad", "bad", "bad", "ok", "ok"]
    for k, kind in enumerate(kinds):
        est = estimate(0.02 * k, OFF_X, **(bad if kind == "bad" else {}))
        v.bundle_at(0.001 * k, est)
    diag = RecordingDiagnostics()
    loop, ctrl, said = make_loop(
        params, v, LoopConfig(lockstep=True, duration_s=0.1), diagnostics=diag
    )
    loop.run()
    sent = [is_hold(s, params) for s in v.sent]
    assert sent == [False, True, True, True, False, False]
    assert len(ctrl.calls) == 3
    assert loop.record.hold_cycles == 3
    assert loop.record.t_s == pytest.approx([0.0, 0.08, 0.1])
    assert [s for s in said if not s.startswith("t=")] == [
        f"warning: {reason} at t=0.02 s: safe hold (level, hover thrust)",
        "telemetry usable again at t=0.08 s: resuming control",
    ]
    assert [row[5] for row in diag.rows] == ["", reason, reason, reason, "", ""]


def test_ages_of_exactly_half_a_second_are_still_usable(params: Params) -> None:
    """Stale means *more than* 0.5 s old."""
    v = ScriptedVehicle(Clock())
    est = estimate(0.0, OFF_X, load_age_s=0.5, position_age_s=0.5, attitude_age_s=0.5)
    v.bundle_at(0.0, est)
    loop, ctrl, _ = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.0))
    loop.run()
    assert len(ctrl.calls) == 1 and loop.record.hold_cycles == 0


def test_a_non_finite_state_holds(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0, (0.0, 0.0, math.nan, 0.0, 0.0, 0.0)))
    v.bundle_at(0.001, estimate(0.02, (0.0, 0.0, 0.0, 0.0, math.inf, 0.0)))
    loop, ctrl, said = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.02))
    loop.run()
    assert ctrl.calls == [] and all(is_hold(s, params) for s in v.sent)
    assert said[0] == "warning: non-finite state at t=0.00 s: safe hold (level, hover thrust)"
    assert len([s for s in said if s.startswith("warning")]) == 1


def test_a_stale_state_whose_ages_grow_is_warned_once(params: Params) -> None:
    """One warning per episode, although the ages in the reason change every cycle (fixed:
    it was warned on every cycle)."""
    v = ScriptedVehicle(Clock())
    for k in range(5):
        v.bundle_at(0.001 * k, estimate(0.02 * k, position_age_s=0.6 + 0.02 * k))
    diag = RecordingDiagnostics()
    loop, _, said = make_loop(
        params, v, LoopConfig(lockstep=True, duration_s=0.08), diagnostics=diag
    )
    loop.run()
    assert [s for s in said if s.startswith("warning")] == [
        "warning: stale state (position 0.60 s, attitude 0.00 s old) at t=0.00 s: "
        "safe hold (level, hover thrust)"
    ]
    assert diag.rows[-1][5] == "stale state (position 0.68 s, attitude 0.00 s old)"


def test_a_change_of_reason_is_warned_again(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0, load_valid=False))
    v.bundle_at(0.001, estimate(0.02, position_age_s=1.0))
    loop, _, said = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.02))
    loop.run()
    assert [s.split(" at ")[0] for s in said if s.startswith("warning")] == [
        "warning: load sensor lost",
        "warning: stale state (position 1.00 s, attitude 0.00 s old)",
    ]


def test_in_lockstep_an_old_bundle_is_judged_by_its_own_ages_only(params: Params) -> None:
    """The wall-clock staleness applies to re-sends in real time only."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.bundle_at(2.0, estimate(0.02, OFF_X))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.02))
    loop.run()
    assert loop.record.hold_cycles == 0


# -- what is recorded and said --------------------------------------------------------------------
def test_progress_lines_every_5_s_of_scenario_time(params: Params) -> None:
    """A progress line at the first cycle and then every 5 s of autopilot time, with state,
    command and solve time ("held" when the controller did not run)."""
    v = ScriptedVehicle(Clock())
    times = [0.0, 2.5, 4.99, 5.0, 7.0, 9.999, 10.0]
    for k, t in enumerate(times):
        v.bundle_at(0.001 * k, estimate(t, (0.25 * k, -0.5 * k, 0.0, 0.0, math.radians(3.0), 0.0)))
    v.bundle_at(0.01, estimate(15.0, load_valid=False))
    loop, _, said = make_loop(params, v, LoopConfig(lockstep=True, duration_s=15.0))
    loop.run()
    lines = [s for s in said if s.startswith("t=")]
    assert [line.split(" s ")[0] for line in lines] == [
        "t=  0.00",
        "t=  5.00",
        "t= 10.00",
        "t= 15.00",
    ]
    pattern = (
        r"t=  5\.00 s  x=\+0\.750 m  z=-1\.500 m  phi=  \+3\.00 deg  theta_cmd=[+-]\d+\.\d\d deg"
        r"  T= *\d+\.\d N  solve \d+\.\d\d ms"
    )
    assert re.fullmatch(pattern, lines[1]), lines[1]
    assert lines[0].startswith("t=  0.00 s  x=+0.000 m  z=+0.000 m  phi=  +3.00 deg")
    first = v.sent[0]
    assert (
        f"theta_cmd={math.degrees(first.theta_rad):+6.2f} deg  T={first.thrust_n:5.1f} N"
        in (lines[0])
    )
    assert lines[-1].endswith(
        f"theta_cmd= +0.00 deg  T={params.physics.hover_thrust_n:5.1f} N  solve held"
    )


def test_progress_every_can_be_set(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    for k in range(6):
        v.bundle_at(0.001 * k, estimate(0.5 * k))
    loop, _, said = make_loop(
        params, v, LoopConfig(lockstep=True, duration_s=2.5, progress_every_s=1.0)
    )
    loop.run()
    assert [s.split(" s ")[0] for s in said] == ["t=  0.00", "t=  1.00", "t=  2.00"]


def test_solver_failures_are_counted_and_the_first_three_warned(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    for k in range(5):
        v.bundle_at(0.001 * k, estimate(0.02 * k, OFF_X))
    ctrl = RecordingController(params, fail=True)
    loop, _, said = make_loop(
        params, v, LoopConfig(lockstep=True, duration_s=0.08), controller=ctrl
    )
    loop.run()
    assert loop.record.failures == 5
    assert loop.record.solve_times_s == [0.0125] * 5
    progress = [s for s in said if s.startswith("t=")]
    assert progress[0].endswith("  solve 12.50 ms")  # the solver's own time, in ms
    warnings = [s for s in said if s.startswith("warning")]
    assert warnings == [
        f"warning: solver not_converged at t={0.02 * k:.2f} s, fallback lqr: no luck {k + 1}"
        for k in range(3)
    ]
    assert describe_record(loop.record) == {
        "samples": 5,
        "hold_cycles": 0,
        "thrust_clamped": 0,
        "solver_calls": 5,
        "solver_failures": 5,
    }


def test_a_clamped_thrust_is_counted_and_warned_once(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    v.clamp_above_n = 0.0
    v.bundle_at(0.0, estimate(0.0, load_valid=False))
    loop1, _, said1 = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.0))
    loop1.run()
    assert loop1.record.thrust_clamped == 1 and "was clamped" in said1[1]  # at the first
    v = ScriptedVehicle(Clock())
    v.clamp_above_n = 0.0
    for k in range(3):
        v.bundle_at(0.001 * k, estimate(0.02 * k, load_valid=False))
    loop, _, said = make_loop(params, v, LoopConfig(lockstep=True, duration_s=0.04))
    loop.run()
    assert loop.record.thrust_clamped == 3
    clamp = [s for s in said if "clamped" in s]
    assert clamp == [
        f"warning: thrust {params.physics.hover_thrust_n:.1f} N is outside the autopilot's 0..1 "
        "range and was clamped (counted; see the end of the run)"
    ]
    assert describe_record(loop.record)["thrust_clamped"] == 3


def test_a_cycle_records_the_flight_sample_diagnostics_and_timing(params: Params) -> None:
    """Each usable cycle records time, mission-frame state, command and reference; every
    cycle writes a diagnostics row (time, estimate, state, command, output, hold reason,
    latency, fresh); the timer gets the bundle's receive time and the send time."""
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0, OFF_X))
    v.bundle_at(0.02, estimate(0.02, OFF_X))
    diag = RecordingDiagnostics()
    loop, ctrl, _ = make_loop(
        params,
        v,
        LoopConfig(rate_hz=50.0, duration_s=0.02),
        diagnostics=diag,
        mission=Mission.fixed(1.0, 2.0, params),
    )
    loop.run()
    r = loop.record
    assert r.t_s == pytest.approx([0.0, 0.02])
    assert r.theta_cmd_rad == [s.theta_rad for s in v.sent]
    assert r.thrust_cmd_n == [s.thrust_n for s in v.sent]
    assert r.x_ref_m == [1.0, 1.0]
    assert len(r.solve_times_s) == 2 and r.failures == 0
    assert r.state_array().shape == (2, 6)
    assert len(diag.rows) == 2
    t_s, est, x, cmd, out, problem, latency, fresh = diag.rows[1]
    assert t_s == pytest.approx(0.02) and est.stamp_ms == v.sent[1].stamp_ms
    assert np.array_equal(x, ctrl.calls[1][1])
    assert cmd == Command(v.sent[1].theta_rad, v.sent[1].thrust_n)
    assert out is not None and out.command == cmd
    assert (problem, latency, fresh) == ("", 0.0, True)
    assert loop.timer.intervals_s == pytest.approx([0.02])
    # a re-send: no output, not fresh
    v2 = ScriptedVehicle(Clock())
    v2.bundle_at(0.0, estimate(0.0, OFF_X))
    diag2 = RecordingDiagnostics()
    loop2, _, _ = make_loop(params, v2, LoopConfig(rate_hz=50.0), diagnostics=diag2)
    loop2.run(should_stop=lambda: len(v2.sent) >= 2)
    row = diag2.rows[1]
    assert row[4] is None and row[5] == "" and row[7] is False
    assert row[6] == pytest.approx(0.03, abs=0.0021)
    assert row[3] == Command(v2.sent[0].theta_rad, v2.sent[0].thrust_n)


def test_the_hold_command_is_level_at_hover_thrust(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    loop, _, _ = make_loop(params, v, LoopConfig())
    assert loop.hold == hover(params)


# -- wall-clock boundaries, on a clock that hits them exactly ------------------------------------
# 64 Hz: period 1/64 s, 1.5 periods = 3/128 s, all exact in binary, as are the scripted times
# the stand-in's pump() jumps to; so "at 1.5 periods", "more than 0.5 s" and "5 s" are exact.
STEP_S = 1.5 / 64.0


def test_the_resend_is_due_at_exactly_1_5_periods(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0, OFF_X))
    v.heartbeat_at(STEP_S, heartbeat(OFFBOARD))
    loop, _, _ = make_loop(params, v, LoopConfig(rate_hz=64.0))
    loop.run(should_stop=lambda: len(v.sent) >= 2)
    assert v.sent[1].wall_s == WALL0_S + STEP_S


def test_a_resend_is_a_hold_only_when_the_bundle_is_more_than_stale_after_old(
    params: Params,
) -> None:
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0, OFF_X))
    for k in range(1, 23):
        v.heartbeat_at(k * STEP_S, heartbeat(OFFBOARD))
    config = LoopConfig(rate_hz=64.0, stale_after_s=20 * STEP_S)
    loop, _, _ = make_loop(params, v, config)
    loop.run(should_stop=lambda: len(v.sent) >= 22)
    assert [s.wall_s - WALL0_S for s in v.sent] == [k * STEP_S for k in range(22)]
    assert [is_hold(s, params) for s in v.sent[1:]] == [False] * 20 + [True]


def test_telemetry_is_lost_only_after_more_than_the_limit(params: Params) -> None:
    v = ScriptedVehicle(Clock())
    v.bundle_at(0.0, estimate(0.0))
    v.heartbeat_at(2.0, heartbeat(OFFBOARD))
    v.heartbeat_at(4.0, heartbeat(OFFBOARD))
    loop, _, _ = make_loop(params, v, LoopConfig(lockstep=True, telemetry_lost_after_s=4.0))
    assert loop.run().reason is StopReason.TELEMETRY_LOST
    assert v.clock.t == WALL0_S + 4.0 + 0.01  # still flying at exactly 4 s; lost one pump later


class SlowController(RecordingController):
    """The LQR, taking `solve_s` of the scripted wall clock per step (a solver's time)."""

    def __init__(self, params: Params, clock: Clock, solve_s: float) -> None:
        super().__init__(params)
        self.clock = clock
        self.solve_s = solve_s

    def step(
        self,
        t_s: float,
        x: FloatArray,
        ref: Reference,
        theta_rad: float | None = None,
        disturbance: FloatArray | None = None,
    ) -> ControlOutput:
        self.clock.t += self.solve_s
        return super().step(t_s, x, ref, theta_rad, disturbance)


def test_a_solve_longer_than_a_quarter_period_leaves_no_lag_behind(params: Params) -> None:
    """Bundles every 20 ms, each solve 8 ms (more than the quarter period the 0.75-period
    rule leaves): every bundle is answered 8 ms after it arrived. Were the rule measured from
    the previous send, each cycle would start 3 ms later than the one before (8 + 15 > 20)."""
    clock = Clock()
    v = ScriptedVehicle(clock)
    for k in range(10):
        v.bundle_at(0.02 * k, estimate(0.02 * k))
    ctrl = SlowController(params, clock, 0.008)
    loop, _, _ = make_loop(params, v, LoopConfig(rate_hz=50.0, duration_s=0.18), controller=ctrl)
    assert loop.run().reason is StopReason.DURATION
    assert len(loop.timer.latencies_s) == 10
    assert loop.timer.latencies_s == pytest.approx([0.008] * 10)
    assert loop.timer.skipped_bundles == 0
