"""The plant simulator as a real process on loopback UDP, driven by a pymavlink client:
PX4's arming / mode / OFFBOARD rules, failsafe, parameters, conventions over the wire."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from plant_harness import PX4_OFFBOARD, PX4_POSCTL, mavlink, plant

from mavlink_bridge.exit_codes import ExitCode
from plant_sim.__main__ import main

pytestmark = pytest.mark.timeout(120)


def px4_main(msg: object) -> int:
    return (msg.custom_mode >> 16) & 0xFF  # type: ignore[attr-defined]


@pytest.mark.slow
def test_px4_protocol_arming_modes_entry_rule_params_and_failsafe(tmp_path: Path) -> None:
    with plant(["--scenario", "damping"], tmp_path) as (proc, c):
        hb = c.wait_for("HEARTBEAT")
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert px4_main(hb) == PX4_POSCTL
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

        # capabilities on request (MAVSDK does this on connect)
        ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        version = c.wait_for("AUTOPILOT_VERSION")
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2

        # parameters
        assert c.param_get("MPC_THR_HOVER").param_value == pytest.approx(0.5)
        assert c.param_get("COM_OF_LOSS_T").param_value == pytest.approx(1.0)
        lockstep = c.param_get("SIM_LOCKSTEP")
        assert lockstep.param_type == mavlink.MAV_PARAM_TYPE_INT32 and lockstep.param_value == 0
        assert c.param_set("COM_OF_LOSS_T", 1.5).param_value == pytest.approx(1.5)
        assert c.param_set("MPC_THR_HOVER", 0.95).param_value == pytest.approx(0.5)  # refused
        c.expect_text("MPC_THR_HOVER refused")
        c.mav.param_request_list_send(1, 1)
        first = c.wait_for("PARAM_VALUE")
        names = {first.param_id}
        for _ in range(first.param_count * 3):
            if len(names) == first.param_count:
                break
            names.add(c.wait_for("PARAM_VALUE").param_id)
        assert {"MPC_THR_HOVER", "COM_OF_LOSS_T", "SIM_LOCKSTEP", "SIM_STEP_HZ"} <= names

        # ping echo
        c.mav.ping_send(123456, 7, 0, 0)
        pong = c.wait_for("PING", lambda m: m.seq == 7)
        assert pong.time_usec == 123456 and pong.target_system == 245

        # OFFBOARD entry rule: refused without setpoints, and after only 0.5 s of them
        assert c.set_px4_mode(PX4_OFFBOARD).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        c.expect_text("Offboard is currently not available")
        c.stream(0.0, 0.5, 0.5)
        assert c.set_px4_mode(PX4_OFFBOARD).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        c.stream(0.0, 0.5, 0.8)  # 1.3 s of unbroken stream now
        assert c.arm().result == mavlink.MAV_RESULT_ACCEPTED
        c.stream(0.0, 0.5, 0.1)
        c.seen.clear()
        ack = c.set_px4_mode(PX4_OFFBOARD)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        # engagement in real time, as PX4: the ACK, then the first bundle at once; the heartbeat
        # keeps its 1 Hz schedule (no extra heartbeat on a mode change), showing OFFBOARD
        c.wait_for("DEBUG_VECT")
        kinds = [m.get_type() for m in c.seen]
        i_ack = kinds.index("COMMAND_ACK")
        i_att = kinds.index("ATTITUDE", i_ack)
        bundle = [m for m in c.seen[i_att:] if m.get_type() != "STATUSTEXT"][0:4]
        hb = c.wait_for("HEARTBEAT", timeout_s=1.2)
        assert px4_main(hb) == PX4_OFFBOARD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert [m.get_type() for m in bundle] == [
            "ATTITUDE",
            "ATTITUDE_QUATERNION",
            "LOCAL_POSITION_NED",
            "DEBUG_VECT",
        ]
        stamps = {m.time_boot_ms for m in bundle[:3]} | {bundle[3].time_usec // 1000}
        assert len(stamps) == 1 and bundle[3].time_usec % 1000 == 0
        assert bundle[3].name == "LOAD" and bundle[3].x == pytest.approx(math.radians(75), abs=1e-6)

        # in flight: disarm denied, unknown command unsupported
        assert c.command(400, 0.0).result == mavlink.MAV_RESULT_DENIED
        assert c.command(31010, 0.0).result == mavlink.MAV_RESULT_UNSUPPORTED

        # setpoint loss: failsafe after COM_OF_LOSS_T (1.5 s) to Position, announced
        c.seen.clear()
        c.expect_text("Failsafe", timeout_s=4.0)
        hb = c.wait_for("HEARTBEAT", lambda m: px4_main(m) == PX4_POSCTL, timeout_s=2.0)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert "Failsafe" in proc.stderr()


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


@pytest.mark.slow
def test_conventions_nose_down_goes_north_and_thrust_above_hover_climbs(tmp_path: Path) -> None:
    with plant(["--scenario", "hover"], tmp_path) as (_, c):
        c.engage_px4()
        c.stream(0.0, 0.5, 0.3)
        c.seen.clear()
        c.stream(math.radians(5.0), 0.5, 1.0)  # nose down: model theta > 0, FRD pitch < 0
        pos = [m for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
        att = [m for m in c.seen if m.get_type() == "ATTITUDE"]
        assert att[-1].pitch == pytest.approx(-math.radians(5.0), abs=0.01)
        assert pos[-1].vx > 0.3 and pos[-1].x > pos[0].x
        c.seen.clear()
        c.stream(0.0, 0.6, 1.0)  # above MPC_THR_HOVER = 0.5
        pos = [m for m in c.seen if m.get_type() == "LOCAL_POSITION_NED"]
        assert pos[-1].vz < -0.5 and pos[-1].z < pos[0].z - 0.2  # NED z decreasing = climbing


def _answer_bundles(c: object, n_steps: int, timeout_s: float = 30.0) -> list[object]:
    """Answer each state bundle with a hover setpoint echoing its stamp; return the LOAD
    vectors received (in order), n_steps + 1 of them (the first is t = 0).

    A bundle the plant re-sends (same stamp: our answer was late or lost, as happens on a
    busy machine; docs/faults.md) is answered again but not counted twice."""
    loads: list[object] = []
    while len(loads) < n_steps + 1:
        v = c.wait_for("DEBUG_VECT", timeout_s=timeout_s)  # type: ignore[attr-defined]
        repeat = bool(loads) and v.time_usec == loads[-1].time_usec  # type: ignore[attr-defined]
        if not repeat:
            loads.append(v)
        if len(loads) <= n_steps:
            c.setpoint(0.0, 0.5, int(v.time_usec // 1000))  # type: ignore[attr-defined]
    return loads


def _engage_lockstep(c: object, step_hz: int) -> None:
    c.param_set("SIM_STEP_HZ", step_hz, integer=True)  # type: ignore[attr-defined]
    c.stream(0.0, 0.5, 1.2)  # type: ignore[attr-defined]
    assert c.arm().result == mavlink.MAV_RESULT_ACCEPTED  # type: ignore[attr-defined]
    c.seen.clear()  # type: ignore[attr-defined]
    ack = c.set_px4_mode(PX4_OFFBOARD)  # type: ignore[attr-defined]
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED


@pytest.mark.slow
def test_lockstep_swing_period_determinism_duration_and_log(tmp_path: Path) -> None:
    from mavlink_bridge.flight_log import open_flight_log
    from plant_sim.physics import PlantPhysics
    from slung_load_model import load_params, load_scenario
    from slung_load_model import params as params_module

    step_hz, n_steps = 100, 800
    log_path = tmp_path / "plant.mcap"
    # docs/model.md §1's figure is for the undamped swing: a params file with alpha = 0
    packaged = Path(params_module.DEFAULT_PARAMS_FILE).read_text()
    assert "swing_damping_per_s = 0.1" in packaged
    params_file = tmp_path / "undamped.toml"
    params_file.write_text(
        packaged.replace("swing_damping_per_s = 0.1", "swing_damping_per_s = 0.0")
    )
    runs = []
    for run in range(2):
        args = ["--scenario", "damping", "--lockstep", "--params", str(params_file)]
        if run == 0:
            args += ["--duration", str(n_steps / step_hz), "--log", str(log_path)]
        with plant(args, tmp_path) as (proc, c):
            assert c.param_get("SIM_LOCKSTEP").param_value != 0  # 1, bit-cast (PX4 bytewise)
            _engage_lockstep(c, step_hz)
            loads = _answer_bundles(c, n_steps)
            runs.append([(v.time_usec, v.x, v.y, v.z) for v in loads])
            if run == 0:
                assert proc.proc.wait(15) == 0  # --duration: exits by itself
                err = proc.stderr()
                assert '"lockstep_steps": 800' in err and "duration 8 s reached" in err
            else:
                # stop answering: failsafe on wall time, physics continues in real time
                c.expect_text("Failsafe", timeout_s=4.0)
                c.wait_for("HEARTBEAT", lambda m: px4_main(m) == PX4_POSCTL, timeout_s=2.0)
                t1 = c.wait_for("DEBUG_VECT").time_usec
                c.recv(0.5)
                t2 = c.wait_for("DEBUG_VECT", timeout_s=2.0).time_usec
                assert 0.3e6 < t2 - t1 < 1.0e6  # sim time follows wall time again

    # deterministic: identical values; stamps differ only by the engagement instant
    values = [[r[1:] for r in run] for run in runs]
    assert values[0] == values[1]
    dt_us = [b[0] - a[0] for a, b in zip(runs[0], runs[0][1:], strict=False)]
    assert set(dt_us) == {10_000}

    # equal to the in-process stepping rule
    params = load_params(params_file)
    assert params.physics.swing_damping_per_s == 0.0
    sim = PlantPhysics(params, load_scenario("damping"))
    phi = [sim.truth().phi_rad]
    for _ in range(n_steps):
        sim.advance(1 / step_hz, 0.0, 0.5 * params.physics.hover_thrust_n / 0.5)
        phi.append(sim.truth().phi_rad)
    assert max(abs(a - b[0]) for a, b in zip(phi, values[0], strict=True)) < 1e-6  # float32

    # the swing period at 75 deg under hover thrust (docs/model.md §1: 2.459 s), from the wire
    t = [r[0] / 1e6 for r in runs[0]]
    omega = [r[2] for r in runs[0]]
    crossings = [
        t[i] + (t[i + 1] - t[i]) * omega[i] / (omega[i] - omega[i + 1])
        for i in range(len(t) - 1)
        if omega[i] > 0 >= omega[i + 1]
    ]
    period = _mean([b - a for a, b in itertools.pairwise(crossings)])
    print(f"swing period over the wire: {period:.4f} s")
    assert period == pytest.approx(2.459, rel=0.01)

    log = open_flight_log(log_path)
    assert not log.truncated
    assert log.counts["/sim/truth"] >= 0.9 * n_steps  # 100 Hz over 8 s
    events = [m.json()["kind"] for m in log.messages(["/sim/events"])]
    assert "engaged" in events and events[-1] == "exit"
    assert "scenario.toml" in log.attachments


def test_cli_errors_are_reported_without_a_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", "no_such_scenario"]) == ExitCode.CONFIG
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["--help"]) == ExitCode.OK
    assert main(["--speed", "fast"]) == ExitCode.USAGE
    assert "--lockstep" in capsys.readouterr().out
