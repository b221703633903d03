"""Where the slung payload is, for the payload's own MAVLink system (ArduCopter SITL's
slung-payload simulation reports its true position), and what the vehicle says about it.

The position is the physics' truth: at the end of the taut line, or where the load rests on
the ground while the line is slack (plant_sim.contact). The planar plant's payload moves in
the North-Down plane (East 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .contact import Contact
from .contact3d import load_velocity3
from .physics import Truth
from .plant3d import Truth3dView


@dataclass(frozen=True)
class PayloadKinematics:
    p_ned_m: tuple[float, float, float]
    v_ned_m_s: tuple[float, float, float]
    resting: bool  # on the ground, the line slack


def payload_kinematics(
    truth: Truth, cable_length_m: float, rest_xz_m: tuple[float, float]
) -> PayloadKinematics:
    """The payload's position and velocity (NED, from the local origin) now."""
    if isinstance(truth, Truth3dView):
        return _payload3(truth, cable_length_m)
    if truth.contact is not Contact.TAUT:
        x, z = rest_xz_m
        return PayloadKinematics((x, 0.0, -z), (0.0, 0.0, 0.0), True)
    phi, omega = truth.phi_rad, truth.omega_rad_s
    x = truth.x_m + cable_length_m * math.sin(phi)
    z = truth.z_m - cable_length_m * math.cos(phi)
    vx = truth.vx_m_s + cable_length_m * omega * math.cos(phi)
    vz = truth.vz_m_s + cable_length_m * omega * math.sin(phi)
    return PayloadKinematics((x, 0.0, -z), (vx, 0.0, -vz), False)


def _payload3(truth: Truth3dView, cable_length_m: float) -> PayloadKinematics:
    """The 3-D plant: the load where the physics has it (model frame x North, y West, z up);
    on the taut line its velocity is the vehicle's plus l times the rate of the cable
    direction."""
    x, y, z = truth.load_m
    p_ned = (x, -y, -z)
    if truth.contact is not Contact.TAUT:
        return PayloadKinematics(p_ned, (0.0, 0.0, 0.0), True)
    vx, vy, vz = (float(v) for v in load_velocity3(truth.exact_state, cable_length_m))
    return PayloadKinematics(p_ned, (vx, -vy, -vz), False)


def landed_text(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> str:
    """ArduPilot's words when the payload comes to rest on the ground."""
    return f"SlungPayload: landed lat:{lat_deg:f} lon:{lon_deg:f} alt:{alt_amsl_m:4.1f}"


LIFTOFF_TEXT = "SlungPayload: liftoff"
