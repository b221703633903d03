"""Ground truth and simulator events as flight-log records (JSON with a JSON Schema).

The 3-D plant's records carry the planar fields (its x-z-plane projection: phi is the swing
angle in that plane, `layout3d.exact_to_angles`) and the 3-D fields beside them (`TRUTH3_FIELDS`,
model frame x North, y West, z up; qx..qz the cable direction, qdx..qdz its rate; roll, yaw;
the forces on the vehicle and on the load). A planar record has none of the 3-D fields.
"""

from __future__ import annotations

import math
from typing import Any

from mavlink_bridge.flight_log.channel_log import ChannelLog
from mavlink_bridge.vehicle_state import VehicleStatus

from .contact import Contact, load_position
from .physics import Truth
from .plant3d import Truth3dView

TRUTH_TOPIC = "/sim/truth"
EVENTS_TOPIC = "/sim/events"

_NUMBER = {"type": ["number", "null"]}
TRUTH_FIELDS = (
    "t_s",
    "boot_s",
    "x_m",
    "z_m",
    "vx_m_s",
    "vz_m_s",
    "phi_rad",
    "omega_rad_s",
    "theta_rad",
    "theta_rate_rad_s",
    "theta_cmd_rad",
    "thrust_cmd_n",
    "thrust_n",
    "tension_n",
    "fx_n",
    "fz_n",
    "tphi_n_m",
    "load_x_m",
    "load_z_m",
)
TRUTH3_FIELDS = (
    "y_m",
    "vy_m_s",
    "qx",
    "qy",
    "qz",
    "qdx_1_s",
    "qdy_1_s",
    "qdz_1_s",
    "roll_rad",
    "yaw_rad",
    "roll_cmd_rad",
    "yaw_cmd_rad",
    "fy_n",
    "flx_n",
    "fly_n",
    "flz_n",
    "load_y_m",
    "swing_deg",
)
TRUTH_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "Plant ground truth (model frame: x North, y West, z up; SI units)",
    "properties": {
        **{name: _NUMBER for name in TRUTH_FIELDS},
        **{name: _NUMBER for name in TRUTH3_FIELDS},
        "rotor_speeds_rad_s": {"type": "array", "items": _NUMBER},
        "contact": {"type": "string", "enum": ["landed", "slack", "taut"]},
        "mode": {"type": "string"},
        "armed": {"type": "boolean"},
    },
}
EVENTS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "Simulator events: engagement, mode changes, notices, failsafes, exit",
    "properties": {
        "t_s": _NUMBER,
        "boot_ms": {"type": "integer"},
        "kind": {"type": "string"},
        "text": {"type": "string"},
    },
}


def register_channels(log: ChannelLog) -> None:
    log.register_channel(TRUTH_TOPIC, "plant_sim.Truth", TRUTH_SCHEMA)
    log.register_channel(EVENTS_TOPIC, "plant_sim.Event", EVENTS_SCHEMA)


def truth_record(
    s: Truth,
    boot_at_engagement_s: float,
    status: VehicleStatus,
    cable_m: float,
    load_rest_xz_m: tuple[float, float],
) -> dict[str, Any]:
    """One `/sim/truth` record. The load is at the end of the taut line, or where it rests
    (`load_rest_xz_m`) when the line is slack or the vehicle landed."""
    fx, fz, tphi = (float(v) for v in s.disturbance)
    if s.contact is Contact.TAUT:
        load_x, load_z = load_position(s.state, cable_m)
    else:
        load_x, load_z = load_rest_xz_m
    return {
        "t_s": s.t_s,
        "boot_s": boot_at_engagement_s + s.t_s,
        "x_m": s.x_m,
        "z_m": s.z_m,
        "vx_m_s": s.vx_m_s,
        "vz_m_s": s.vz_m_s,
        "phi_rad": s.phi_rad,
        "omega_rad_s": s.omega_rad_s,
        "theta_rad": s.theta_rad,
        "theta_rate_rad_s": s.theta_rate_rad_s,
        "theta_cmd_rad": s.theta_cmd_rad,
        "thrust_cmd_n": s.thrust_cmd_n,
        "thrust_n": s.thrust_n,
        "tension_n": s.tension_n,
        "fx_n": fx,
        "fz_n": fz,
        "tphi_n_m": tphi,
        "load_x_m": load_x,
        "load_z_m": load_z,
        "rotor_speeds_rad_s": list(s.rotor_speeds_rad_s),
        "contact": s.contact.value,
        "mode": status.mode.value,
        "armed": status.armed,
    }


def truth_record3(
    s: Truth3dView, boot_at_engagement_s: float, status: VehicleStatus
) -> dict[str, Any]:
    """One `/sim/truth` record of the 3-D plant: the planar fields of its x-z projection and
    the 3-D ones (the load where the view says: on the line, or resting)."""
    x3, d3 = s.exact_state, s.disturbance3
    load = s.load_m
    record = truth_record(s, boot_at_engagement_s, status, 1.0, (load[0], load[2]))
    record["load_x_m"], record["load_z_m"] = load[0], load[2]
    q = s.load_direction
    swing = math.degrees(math.acos(max(-1.0, min(1.0, -q[2]))))
    record.update(
        {
            "fx_n": float(d3[0]),
            "fz_n": float(d3[2]),
            "tphi_n_m": None,
            "y_m": float(x3[1]),
            "vy_m_s": float(x3[4]),
            "qx": q[0],
            "qy": q[1],
            "qz": q[2],
            "qdx_1_s": float(x3[9]),
            "qdy_1_s": float(x3[10]),
            "qdz_1_s": float(x3[11]),
            "roll_rad": s.roll_rad,
            "yaw_rad": s.yaw_rad,
            "roll_cmd_rad": s.command3[0],
            "yaw_cmd_rad": s.command3[2],
            "fy_n": float(d3[1]),
            "flx_n": float(d3[3]),
            "fly_n": float(d3[4]),
            "flz_n": float(d3[5]),
            "load_y_m": load[1],
            "swing_deg": swing,
        }
    )
    return record
