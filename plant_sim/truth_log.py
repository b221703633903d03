"""Ground truth and simulator events as flight-log records (JSON with a JSON Schema)."""

from __future__ import annotations

from typing import Any

from mavlink_bridge.flight_log.channel_log import ChannelLog
from mavlink_bridge.vehicle_state import VehicleStatus

from .contact import Contact, load_position
from .physics import Truth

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
TRUTH_SCHEMA: dict[str, Any] = {
    "type": "object",
    "description": "Plant ground truth (model frame: x North, z up; SI units)",
    "properties": {
        **{name: _NUMBER for name in TRUTH_FIELDS},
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
