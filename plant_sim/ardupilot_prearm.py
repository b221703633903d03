"""ArduCopter's wait for its EKF before it may arm, with its own words.

A fresh ArduCopter SITL refuses to arm for 27-40 s after boot (at speed-up 1) while its
EKF aligns and waits for a GPS position; it says so in STATUSTEXTs ("PreArm: ..." while
disarmed, at each new reason and every 30 s; "Arm: ..." when an arming command is refused,
answered MAV_RESULT_FAILED), and announces the EKF's progress until "EKF3 IMU0 is using GPS",
from which moment arming is accepted. The wait is in simulated (boot) time, so a speed-up
shortens it in wall time; `wait_s` (the plant's `--ekf-wait-s`) sets its length, and the
stages below sit at fixed fractions of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PREARM_REPEAT_S = 30.0  # ArduPilot repeats the pre-arm failure this often while disarmed
DEFAULT_EKF_WAIT_S = 30.0  # measured 27-40 s on ArduCopter SITL at speed-up 1


@dataclass(frozen=True)
class Stage:
    """From `at_fraction` x wait on: why arming is refused (None: it is not), and what the
    vehicle announces on entering the stage."""

    at_fraction: float
    reason: str | None
    announcements: tuple[str, ...]


STAGES: tuple[Stage, ...] = (
    Stage(0.0, "Gyros inconsistent", ("EKF3 IMU0 initialised", "EKF3 IMU1 initialised")),
    Stage(0.2, "AHRS: waiting for home",
          ("AHRS: EKF3 active", "EKF3 IMU0 tilt alignment complete",
           "EKF3 IMU1 tilt alignment complete")),
    Stage(0.5, "Need Position Estimate",
          ("EKF3 IMU0 MAG0 initial yaw alignment complete",
           "EKF3 IMU1 MAG0 initial yaw alignment complete", "EKF3 IMU0 origin set",
           "EKF3 IMU1 origin set")),
    Stage(1.0, None, ("EKF3 IMU0 is using GPS", "EKF3 IMU1 is using GPS")),
)  # fmt: skip


class PrearmWait:
    """Where the EKF is after boot; `update` gives the texts to announce."""

    def __init__(self, wait_s: float = DEFAULT_EKF_WAIT_S) -> None:
        self.wait_s = max(0.0, wait_s)
        self._stage = -1
        self._last_prearm_s = -math.inf

    def stage_at(self, now_s: float) -> int:
        index = 0
        for i, stage in enumerate(STAGES):
            if now_s >= stage.at_fraction * self.wait_s:
                index = i
        return index

    def refusal(self, now_s: float) -> str | None:
        """Why arming is refused now ("Arm: ..."), or None when it may arm."""
        reason = STAGES[self.stage_at(now_s)].reason
        return None if reason is None else f"Arm: {reason}"

    def ready(self, now_s: float) -> bool:
        return self.refusal(now_s) is None

    def update(self, now_s: float, armed: bool) -> list[str]:
        """The texts due now: each stage's announcements once, then the pre-arm reason at
        each new stage and every PREARM_REPEAT_S while disarmed."""
        out: list[str] = []
        stage = self.stage_at(now_s)
        while self._stage < stage:
            self._stage += 1
            out.extend(STAGES[self._stage].announcements)
            self._last_prearm_s = -math.inf  # a new reason is said at once
        reason = STAGES[stage].reason
        if reason is not None and not armed and now_s - self._last_prearm_s >= PREARM_REPEAT_S:
            self._last_prearm_s = now_s
            out.append(f"PreArm: {reason}")
        return out
