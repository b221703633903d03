"""A minimal scripted autopilot on loopback UDP, to test the vehicle client's protocol logic.

Not a simulator: the state it reports is constant (the load hanging at `phi_rad`). It follows
the wire rules of the plant simulator (PX4: OFFBOARD only after >= 1 s of setpoints above 2 Hz;
ArduPilot: GUIDED_NOGPS = 20; on engagement ACK, then HEARTBEAT, then the first bundle; in
lockstep one bundle per step, waiting for a setpoint stamped >= the bundle) and records what
it receives, including setpoints that arrive between a mode command and its ACK.
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field

from mavlink_bridge.dialect import mavlink, mavutil


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Setpoint:
    stamp_ms: int
    q: tuple[float, ...]
    thrust: float
    engaged: bool


@dataclass
class FakeAutopilot:
    port: int
    ardupilot: bool = False
    lockstep: bool = False
    armed: bool = False
    accept_mode: bool = True
    phi_rad: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    setpoints: list[Setpoint] = field(default_factory=list)
    commands: list[tuple[int, float, float, float]] = field(default_factory=list)
    custom_mode: int = 0
    step_ms: int = 20
    t_ms: int = 1000
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        if not self.params:
            self.params = (
                {"MOT_THST_HOVER": 0.4, "GUID_OPTIONS": 0.0, "GUID_TIMEOUT": 3.0}
                if self.ardupilot
                else {"MPC_THR_HOVER": 0.5, "COM_OF_LOSS_T": 1.0}
            )
            self.params["SIM_LOCKSTEP"] = 1.0 if self.lockstep else 0.0
            self.params["SIM_STEP_HZ"] = 50.0
        self.custom_mode = 5 if self.ardupilot else (4 << 16) | (3 << 24)  # LOITER
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.port}", source_system=1, source_component=1
        )
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._first_sp_s: float | None = None
        self._last_sp_s = 0.0
        self._engaged_at_ms: int | None = None
        self._answered_ms = -1

    # -- control -------------------------------------------------------------------------------
    def start(self) -> FakeAutopilot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()

    @property
    def engaged(self) -> bool:
        offboard = self.custom_mode == (20 if self.ardupilot else 6 << 16)
        return self.armed and offboard

    # -- the loop ------------------------------------------------------------------------------
    def _run(self) -> None:
        next_hb = 0.0
        next_bundle = 0.0
        deadline = time.monotonic() + 60.0  # bounded even if a test forgets to stop it
        while not self._stop.is_set() and time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_hb:
                self._heartbeat()
                next_hb = now + 0.2
            if self.lockstep and self.engaged:
                if self._answered_ms >= self.t_ms:
                    self.t_ms += round(1000 / self.params["SIM_STEP_HZ"])
                    self._bundle()
            elif now >= next_bundle:
                self._bundle()
                next_bundle = now + self.step_ms / 1e3
                if self.engaged:
                    self.t_ms += self.step_ms
            msg = self.conn.recv_match(blocking=True, timeout=0.002)
            while msg is not None:
                self._handle(msg)
                msg = self.conn.recv_match(blocking=False)

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ap = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.ardupilot else mavlink.MAV_AUTOPILOT_PX4
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, mavlink.MAV_STATE_ACTIVE
        )

    def _bundle(self) -> None:
        t = self.t_ms
        self.conn.mav.attitude_send(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.conn.mav.local_position_ned_send(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.conn.mav.debug_vect_send(b"LOAD", t * 1000, self.phi_rad, 0.0, 9.81)

    def _ack(self, command: int, result: int) -> None:
        self.conn.mav.command_ack_send(command, result)

    def _handle(self, msg: object) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        m: object = msg
        if kind == "SET_ATTITUDE_TARGET":
            now = time.monotonic()
            if self._first_sp_s is None or now - self._last_sp_s > 0.5:
                self._first_sp_s = now
            self._last_sp_s = now
            sp = Setpoint(m.time_boot_ms, tuple(m.q), m.thrust, self.engaged)  # type: ignore[attr-defined]
            self.setpoints.append(sp)
            if self.engaged:
                self._answered_ms = max(self._answered_ms, sp.stamp_ms)
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id  # type: ignore[attr-defined]
            if name in self.params:
                self._param(name)
        elif kind == "PARAM_SET":
            name = m.param_id  # type: ignore[attr-defined]
            if name in self.params:
                self.params[name] = float(m.param_value)  # type: ignore[attr-defined]
                self._param(name)
        elif kind == "COMMAND_LONG":
            cmd = int(m.command)  # type: ignore[attr-defined]
            p1, p2, p3 = m.param1, m.param2, m.param3  # type: ignore[attr-defined]
            self.commands.append((cmd, p1, p2, p3))
            if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = p1 == 1.0
                self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
                self._on_maybe_engaged()
            elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
                self._set_mode(cmd, int(p2), int(p3))

    def _set_mode(self, cmd: int, main: int, sub: int) -> None:
        mode = main if self.ardupilot else (main << 16) | (sub << 24)
        wants_offboard = mode == (20 if self.ardupilot else 6 << 16)
        streamed = (
            self._first_sp_s is not None
            and time.monotonic() - self._first_sp_s >= 1.0
            and time.monotonic() - self._last_sp_s < 0.5
        )
        if wants_offboard and (not self.accept_mode or (not self.ardupilot and not streamed)):
            self._ack(cmd, mavlink.MAV_RESULT_DENIED)
            return
        self.custom_mode = mode
        self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED)
        self._on_maybe_engaged()

    def _on_maybe_engaged(self) -> None:
        if self.engaged and self._engaged_at_ms is None:
            self._engaged_at_ms = self.t_ms
            self._heartbeat()
            self._bundle()

    def _param(self, name: str) -> None:
        integer = name in ("GUID_OPTIONS", "SIM_LOCKSTEP")
        kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
        self.conn.mav.param_value_send(name.encode(), self.params[name], kind, len(self.params), 0)

    @property
    def engaged_at_ms(self) -> int | None:
        return self._engaged_at_ms
