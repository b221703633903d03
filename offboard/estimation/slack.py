"""Is the line taut? The cable's pull on the vehicle, measured against the taut model's.

The estimators' model is a taut cable, and a real flight is not always one: a load that
touches the ground (a vehicle flying too low, a landing, a take-off before lift-off) or a
vehicle that falls faster than its load leaves the line slack, and the vehicle then flies
alone. A taut-line filter cannot explain that: fed an accelerometer that shows no pull, it
bends its hover thrust, wind and bias to explain the missing one, and its swing estimate drifts
off the truth, which it then does not find again when the line snaps taut.

The accelerometer shows the pull directly. The vehicle's own balance,
M a = f_thrust + F - M g e_z + S q, gives the cable's pull on it from what is measured and
estimated:

    pull = M (a_measured - bias) - f_thrust - F + M g e_z    (= S q when taut)

with f_thrust the thrust the vehicle makes (the command over the hover-thrust estimate,
along the measured attitude) and F the estimated wind. The taut model predicts the tension
from the estimate: S = m (M l |q_dot|^2 - (f_thrust + F) . q) / (M + m) (the load's balance
along the cable, docs/model.md §5). So:

- **slack** when the measured pull is far below the taut tension predicted,
  |pull| < S - k sigma and |pull| < S / 2, for `slack_after` samples in a row; sigma is the
  pull's uncertainty: the accelerometer's noise times M and the thrust's uncertainty, which
  grows with the attitude error (the rotors' thrust is least known while the attitude loop
  chases a far setpoint). A hard swing's low tension (75 deg at its turning point: S = 2.5 N)
  is predicted low as well, so it is never read as slack;
- **taut again** when the pull is back, |pull| > k sigma and |pull| > `taut_fraction` m g,
  for `taut_after` samples in a row. Its direction is the cable's (pull = S q): the filter
  restarts its swing from it (`reacquired`), with a wide rate.

While a sample argues for the other state but the count is not yet complete (`pending`), the
filter does not fuse that sample's acceleration: neither of its models explains it, and the
model it still flies would push the pull into the wind or the hover thrust (measured: the
first taut sample after a slack phase, read by the slack model, put 2.7 N of "wind" where
the swing's pull was, and the swing re-acquired 14 deg off the truth).

While the line is slack the filter flies the vehicle alone (its model's `taut` input is 0:
thrust, wind and gravity only; the swing angles coast on their rates with a large process
noise), so hover thrust, wind and bias keep learning from an accelerometer they can explain.
While the line is taut nothing here changes the filter (the model's `taut` input is 1: the
taut equations exactly as before).

Pure: numbers in, a decision out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from slung_load_model.params import Physics


@dataclass(frozen=True)
class SlackTuning:
    """The slack-line test's thresholds (see the module docstring)."""

    sigmas: float = 3.0  # k: how many of the pull's sigmas tell slack from taut
    slack_after: int = 3  # samples in a row (60 ms at 50 Hz) before the line counts as slack
    taut_after: int = 2  # samples in a row before it counts as taut again
    slack_fraction: float = 0.5  # a slack pull is below this fraction of the predicted one
    taut_fraction: float = 0.3  # a taut pull is above this fraction of the load's weight
    # the thrust's uncertainty in the pull: sigma + per_rad x |attitude setpoint - attitude|
    thrust_sigma_n: float = 0.3
    thrust_sigma_per_rad_n: float = 60.0
    swing_process_rad_s2: float = 3.0  # the swing rate's process noise while slack
    reacquired_angle_sigma_rad: float = 0.05  # at least; more when the pull is weak
    reacquired_rate_sigma_rad_s: float = 1.5


Vec3 = tuple[float, float, float]


def cable_pull_n(
    physics: Physics, accel_m_s2: Vec3, bias_m_s2: Vec3, thrust_force_n: Vec3, force_n: Vec3
) -> Vec3:
    """The cable's pull on the vehicle (model frame, z up) from its measured acceleration
    (gravity removed), the estimated bias, the thrust force it makes and the estimated
    external force on it: M (a - b) - f_thrust - F + M g e_z. (Scalar arithmetic: it runs
    every filter cycle, where numpy's per-call cost on 3-vectors would be most of its time.)"""
    m_v = physics.vehicle_mass_kg
    a, b, f, w = accel_m_s2, bias_m_s2, thrust_force_n, force_n
    return (
        m_v * (a[0] - b[0]) - f[0] - w[0],
        m_v * (a[1] - b[1]) - f[1] - w[1],
        m_v * (a[2] - b[2]) - f[2] - w[2] + m_v * physics.gravity_m_s2,
    )


def taut_tension_n(
    physics: Physics, q: Vec3, qdot_squared_1_s2: float, thrust_force_n: Vec3, force_n: Vec3
) -> float:
    """The tension of a taut cable along `q` (unit, vehicle to load) turning at |q_dot|^2,
    the vehicle pushed by `thrust_force_n` + `force_n` (no force on the load):
    m (M l |q_dot|^2 - (f_thrust + F) . q) / (M + m)."""
    m_v, m_l, cable = physics.vehicle_mass_kg, physics.load_mass_kg, physics.cable_length_m
    f, w = thrust_force_n, force_n
    push_q = (f[0] + w[0]) * q[0] + (f[1] + w[1]) * q[1] + (f[2] + w[2]) * q[2]
    return m_l * (m_v * cable * qdot_squared_1_s2 - push_q) / (m_v + m_l)


def pull_sigma_n(
    physics: Physics, accel_sigma_m_s2: float, attitude_error_rad: float, tuning: SlackTuning
) -> float:
    """The pull's one-sigma uncertainty [N]: the accelerometer's noise on the vehicle's mass
    (two axes of the plane that matter) and the thrust's uncertainty."""
    accel = math.sqrt(2.0) * physics.vehicle_mass_kg * accel_sigma_m_s2
    thrust = tuning.thrust_sigma_n + tuning.thrust_sigma_per_rad_n * abs(attitude_error_rad)
    return math.hypot(accel, thrust)


class LineWatch:
    """Taut or slack, sample by sample (see the module docstring). `observe` returns the
    transition this sample made ("slack", "taut") or "" (none)."""

    def __init__(self, physics: Physics, tuning: SlackTuning | None = None) -> None:
        self.physics = physics
        self.tuning = tuning or SlackTuning()
        self.reset()

    def reset(self) -> None:
        self.taut = True
        self._run = 0  # samples in a row that argue for the other state
        self.slack_phases = 0
        self.undecided_samples = 0  # samples that argued for the other state (all flight)

    @property
    def pending(self) -> bool:
        """The last sample argued for the other state (the change not yet decided)."""
        return self._run > 0

    def observe(self, pull_n: float, predicted_n: float, sigma_n: float) -> str:
        tu = self.tuning
        if not (math.isfinite(pull_n) and math.isfinite(predicted_n) and math.isfinite(sigma_n)):
            return ""
        if self.taut:
            other = pull_n < predicted_n - tu.sigmas * sigma_n and (
                pull_n < tu.slack_fraction * predicted_n
            )
            needed = tu.slack_after
        else:
            weight = self.physics.load_mass_kg * self.physics.gravity_m_s2
            other = pull_n > tu.sigmas * sigma_n and pull_n > tu.taut_fraction * weight
            needed = tu.taut_after
        self._run = self._run + 1 if other else 0
        self.undecided_samples += int(other)
        if self._run < needed:
            return ""
        self._run = 0
        self.taut = not self.taut
        if not self.taut:
            self.slack_phases += 1
        return "taut" if self.taut else "slack"
