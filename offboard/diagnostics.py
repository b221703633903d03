"""The controller diagnostics channel of the flight log (`/offboard/diagnostics`).

One JSON record per control cycle: scenario time, the state estimate used (model frame), the
command sent, whether the solver ran and how it did, the predicted trajectory, and why the
safe hold was used, if it was.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from mavlink_bridge.codec import StateEstimate
from mavlink_bridge.flight_log.channel_log import ChannelLog
from slung_load_model import FloatArray

from .controller_api import Command, ControlOutput

TOPIC = "/offboard/diagnostics"
SCHEMA_NAME = "slung_load.OffboardDiagnostics"

_NUM = {"type": ["number", "null"]}
_VEC = {"type": "array", "items": _NUM}
_TRAJ = {"type": ["array", "null"], "items": _VEC}
SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "Offboard controller diagnostics, one record per control cycle",
    "properties": {
        "t_s": {**_NUM, "description": "scenario time [s] (autopilot clock since engagement)"},
        "stamp_ms": {"type": "integer", "description": "autopilot boot time of the telemetry"},
        "fresh": {"type": "boolean", "description": "a new telemetry bundle started the cycle"},
        "state": {**_VEC, "description": "x_m, z_m, vx_m_s, vz_m_s, phi_rad, omega_rad_s"},
        "theta_meas_rad": {**_NUM, "description": "measured pitch, model frame (+ = nose down)"},
        "cable_tension_n": _NUM,
        "theta_cmd_rad": _NUM,
        "thrust_cmd_n": _NUM,
        "solved": {"type": "boolean", "description": "the controller ran in this cycle"},
        "status": {"type": "string"},
        "fallback": {"type": "string"},
        "solve_time_ms": _NUM,
        "iterations": {"type": ["integer", "null"]},
        "cost": _NUM,
        "message": {"type": "string"},
        "hold_reason": {"type": "string", "description": "why the safe hold was sent, or ''"},
        "latency_ms": {**_NUM, "description": "telemetry receipt to setpoint sent (wall)"},
        "predicted_states": {**_TRAJ, "description": "(N+1) x 6, model frame"},
        "predicted_inputs": {**_TRAJ, "description": "N x 2: theta_rad, thrust_n"},
    },
}


class DiagnosticsLog:
    def __init__(self, log: ChannelLog, clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.log = log
        self._clock_ns = clock_ns
        log.register_channel(TOPIC, SCHEMA_NAME, SCHEMA)

    def write(
        self,
        t_s: float,
        est: StateEstimate,
        x: FloatArray,
        cmd: Command,
        out: ControlOutput | None,
        hold_reason: str,
        latency_s: float,
        fresh: bool,
    ) -> None:
        d = out.diagnostics if out is not None else None
        record: dict[str, Any] = {
            "t_s": t_s,
            "stamp_ms": est.stamp_ms,
            "fresh": fresh,
            "state": [float(v) for v in x],
            "theta_meas_rad": est.theta_rad,
            "cable_tension_n": est.cable_tension_n,
            "theta_cmd_rad": cmd.theta_rad,
            "thrust_cmd_n": cmd.thrust_n,
            "solved": d is not None,
            "status": d.status.value if d is not None else ("hold" if hold_reason else "held"),
            "fallback": d.fallback.value if d is not None else "",
            "solve_time_ms": d.solve_time_s * 1e3 if d is not None else None,
            "iterations": d.iterations if d is not None else None,
            "cost": d.cost if d is not None else None,
            "message": d.message if d is not None else "",
            "hold_reason": hold_reason,
            "latency_ms": latency_s * 1e3,
            "predicted_states": _rows(d.predicted_states) if d is not None else None,
            "predicted_inputs": _rows(d.predicted_inputs) if d is not None else None,
        }
        self.log.write(TOPIC, record, self._clock_ns())


def _rows(a: FloatArray | None) -> list[list[float]] | None:
    return None if a is None else [[float(v) for v in row] for row in a]
