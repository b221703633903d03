"""The estimators' noise model: what they assume about the sensors and the world.

Measurement sigmas match `plant_sim.sensors`' "realistic" level (docs/estimation.md lists
the sources); a filter tuned for it also runs on noise-free data (it is then merely
conservative). Process noise is per unit time (spectral density, sigma per sqrt(s)): how fast
each state may wander away from the model.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EkfTuning:
    # measurement one-sigma
    position_sigma_m: float = 0.02
    velocity_sigma_m_s: float = 0.03
    accel_sigma_m_s2: float = 0.15
    load_angle_sigma_rad: float = 0.01
    # The thrust the vehicle really makes differs from the command while the attitude loop
    # works hard (its differential saturates the rotors): one-sigma thrust error
    # thrust_sigma_n + thrust_sigma_per_rad_n |attitude setpoint - attitude|, counted in the
    # accelerometer's variance and the velocity's process noise (docs/estimation.md).
    thrust_sigma_n: float = 0.3
    thrust_sigma_per_rad_n: float = 300.0
    # process noise (sigma per sqrt(s))
    accel_process_m_s2: float = 0.05  # unmodelled vehicle acceleration (velocity states)
    swing_process_rad_s2: float = 0.08  # unmodelled swing acceleration (omega)
    force_process_n: float = 6.0  # how fast the wind may change [N / sqrt(s)]
    hover_process_n: float = 1.5  # how fast the hover thrust may change [N / sqrt(s)]
    bias_process_m_s2: float = 0.002  # accelerometer bias random walk [m/s^2 / sqrt(s)]
    # initial one-sigma
    initial_position_m: float = 0.05
    initial_velocity_m_s: float = 0.1
    initial_swing_rad: float = 0.3
    initial_swing_rate_rad_s: float = 0.3
    initial_force_n: float = 3.0
    # of the nominal hover thrust (the autopilot's hover throttle is calibrated: 2 % = 1 N;
    # 10 % let the hover thrust jump 2.4 N in the damping scenario's first violent second)
    initial_hover_fraction: float = 0.02
    initial_bias_m_s2: float = 0.1
    # the disturbance fed to the controller: each part d shrunk by d^2 / (d^2 + (k sigma)^2),
    # k this many sigmas (0: fed as estimated; `disturbance_gate`, docs/estimation.md)
    disturbance_gate_sigmas: float = 1.0
    # a gap longer than this (or time going backwards) restarts the filter
    restart_after_s: float = 1.0


# The 3-D filter's own two figures (issue 12, damping_3d: a 60 deg oblique swing that starts
# turning, |q_dot| = 0.70 rad/s at t = 0). Its swing rate is not measured at the start, and
# the planar prior (0.3 rad/s) put the truth 2.3 sigmas out: the filter took 0.5 s to believe
# it and, meanwhile, the swing's unexplained pull went into the two horizontal force states,
# whose planar random walk (6 N/sqrt(s), tuned on the planar gusts) took it up while the
# attitude loop chased roll and pitch (the thrust's uncertainty then leaves the accelerometer
# little weight); the swing estimate stayed smaller and turned away afterwards. Measured
# noise-free on damping_3d, 3 s, cable direction error RMS: 6.5 deg (6 N/sqrt(s), 0.3 rad/s),
# 2.8 (6, 1.0), 1.6 (1, 0.3), 1.8 (3, 1.0), 1.6 (2, 1.0), 1.5 (1, 1.0); an initial 1.5 rad/s
# diverged once with realistic noise (docs/estimation.md §6).
SPATIAL_FORCE_PROCESS_N = 1.0  # [N / sqrt(s)]
SPATIAL_INITIAL_SWING_RATE_RAD_S = 1.0


def spatial_tuning() -> EkfTuning:
    """`EkfTuning` for the 3-D filter: the planar one with the two figures above."""
    return EkfTuning(
        force_process_n=SPATIAL_FORCE_PROCESS_N,
        initial_swing_rate_rad_s=SPATIAL_INITIAL_SWING_RATE_RAD_S,
    )
