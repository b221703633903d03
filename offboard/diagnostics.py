"""The controller diagnostics channel of the flight log (`/offboard/diagnostics`).

One JSON record per control cycle: scenario time, the state estimate used (model frame), the
command sent, whether the solver ran and how it did, the predicted trajectory, and why the
safe hold was used, if it was. A 3-D flight's record adds `state3` (the exact 3-D state,
model frame x North, y West, z up), the measured roll and the roll and yaw commanded; its
`state` is the x-z projection and its predictions are the 3-D controller's ((N+1) x 10 in the
heading frame, N x 3: roll, theta, thrust).

With `--load-source estimate` each fresh cycle's record adds `estimate`: what the estimator
said (docs/estimation.md): its state (planar `S`, 3-D `P3`: position, velocity, swing angles
and rates, model frame) and one-sigma, the hover thrust, the horizontal force on the vehicle,
the accelerometer bias, the disturbance handed to the controller's prediction (model frame),
whether it was valid and why not.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from mavlink_bridge.codec import StateEstimate
from mavlink_bridge.flight_log.channel_log import ChannelLog
from slung_load_model import FloatArray

from .controller_api import Command, Command3d, ControlOutput, ControlOutput3d
from .estimation import Estimate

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
        "state3": {**_VEC, "description": "3-D: x, y, z, vx, vy, vz, qx, qy, qz, qdx, qdy, qdz"},
        "roll_meas_rad": _NUM,
        "roll_cmd_rad": _NUM,
        "yaw_cmd_rad": {**_NUM, "description": "3-D: held heading, model yaw (North to West)"},
        "estimate": {
            "type": ["object", "null"],
            "description": "--load-source estimate: the estimator's output this cycle",
            "properties": {
                "valid": {"type": "boolean"},
                "message": {"type": "string"},
                "state": {**_VEC, "description": "planar S or 3-D P3, model frame"},
                "state_sigma": _VEC,
                "hover_thrust_n": _NUM,
                "hover_thrust_sigma_n": _NUM,
                "force_n": {**_VEC, "description": "horizontal force on the vehicle [N]"},
                "force_sigma_n": _VEC,
                "accel_bias_m_s2": _VEC,
                "disturbance": {**_VEC, "description": "the prediction's, model frame"},
                "line": {"type": "string", "description": "taut, or slack (the filter's view)"},
                "load_fused": {
                    "type": "boolean",
                    "description": "a load angle (the payload's position) fused this cycle",
                },
            },
        },
    },
}


def estimate_record(e: Estimate) -> dict[str, Any]:
    """The `estimate` field of a diagnostics record."""

    def vec(a: FloatArray) -> list[float]:
        return [float(v) for v in a]

    return {
        "valid": bool(e.valid),
        "message": e.message,
        "state": vec(e.x),
        "state_sigma": vec(e.x_sigma),
        "hover_thrust_n": float(e.hover_thrust_n),
        "hover_thrust_sigma_n": float(e.hover_thrust_sigma_n),
        "force_n": vec(e.force_n),
        "force_sigma_n": vec(e.force_sigma_n),
        "accel_bias_m_s2": vec(e.accel_bias_m_s2),
        "disturbance": vec(e.disturbance),
        "line": e.line,
        "load_fused": "phi" in e.innovations or "phi_x" in e.innovations,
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
        out: ControlOutput | ControlOutput3d | None,
        hold_reason: str,
        latency_s: float,
        fresh: bool,
        *,
        x3: FloatArray | None = None,
        cmd3: Command3d | None = None,
        estimate: Estimate | None = None,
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
        if x3 is not None and cmd3 is not None:
            record["state3"] = [float(v) for v in x3]
            record["roll_meas_rad"] = est.roll_rad
            record["roll_cmd_rad"] = cmd3.roll_rad
            record["yaw_cmd_rad"] = cmd3.yaw_rad
        if estimate is not None:
            record["estimate"] = estimate_record(estimate)
        self.log.write(TOPIC, record, self._clock_ns())


def _rows(a: FloatArray | None) -> list[list[float]] | None:
    return None if a is None else [[float(v) for v in row] for row in a]
