"""Closed-loop metrics as the paper defines them (Section V), from a sampled trajectory.

Windows (every figure says which it uses):

- the **metric window** of the scenario (`window_start_s`..`window_end_s`: first 6 s; the step
  1-6 s): `rms_*` and `ce_deg_s`, as in the paper's Tables II-IV;
- **from the event** (the window start: the step, or the onset of the disturbance or release):
  `settle_5deg_s`, the seconds from the event until |phi| stays under the threshold for the
  rest of the run (0 = never above it after the event; None = still above it at the end);
- the **whole run**: `max_abs_x_m`, `max_abs_phi_deg`, `max_abs_theta_deg`;
- the **last `final_span_s`** (2 s): `final_abs_phi_deg`, `final_abs_x_m`.

In 3-D (`compute_metrics3`, issue 11) three more: `rms_xy_m` (RMS horizontal distance from the
reference) and `max_swing_deg` (largest swing magnitude, the angle between the cable and the
downward vertical) over the metric window, and `swing_settle_s` (as `settle_5deg_s`, on the
swing magnitude). The planar figures of a 3-D flight are those of its x-z projection (x, z
and the swing angle phi_x of `layout3d`). A planar flight is the 3-D one in the plane y = 0:
`compute_metrics` gives it rms_xy_m = rms_x_m, max_swing_deg = max |phi| over the window and
swing_settle_s = settle_5deg_s, so planar and 3-D flights of the same scenario compare.

Load angles are wrapped to (-180, 180] deg before the settle test, the maxima and the final
values: a load that looped over the top and hangs again reads 0, not 360 deg. The RMS columns
keep the raw angle (the paper's RMS phi_p of a looping load is not bounded by 180 deg).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .layout import S, state
from .layout3d import P3, exact_to_angles, swing_magnitude_rad
from .scenario import MetricWindow

SETTLE_THRESHOLD_DEG = 5.0
FINAL_SPAN_S = 2.0


@dataclass(frozen=True)
class Metrics:
    rms_x_m: float
    rms_phi_paper_deg: float
    rms_phi_dev_deg: float
    rms_theta_deg: float
    ce_deg_s: float
    window_start_s: float
    window_end_s: float
    max_abs_x_m: float
    max_abs_phi_deg: float
    max_abs_theta_deg: float
    settle_5deg_s: float | None
    final_abs_phi_deg: float
    final_abs_x_m: float
    rms_xy_m: float
    max_swing_deg: float
    swing_settle_s: float | None

    def as_dict(self) -> dict[str, float | None]:
        return asdict(self)


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def wrap_deg(angle_deg: ArrayLike) -> np.ndarray:
    """Angles wrapped to [-180, 180) deg (0 = hanging)."""
    return (np.asarray(angle_deg, dtype=float) + 180.0) % 360.0 - 180.0


def settle_time_s(
    t_s: np.ndarray, phi_deg: np.ndarray, event_s: float, threshold_deg: float
) -> float | None:
    """Seconds from `event_s` until |wrapped phi| stays under `threshold_deg` to the end of the
    samples; 0 if it never reaches the threshold after the event, None if it ends above it."""
    after = t_s >= event_s - 1e-9
    t, phi = t_s[after], np.abs(wrap_deg(phi_deg[after]))
    if t.size == 0:
        return None
    above = np.nonzero(phi >= threshold_deg)[0]
    if above.size == 0:
        return 0.0
    if above[-1] == t.size - 1:
        return None
    return float(t[above[-1] + 1] - event_s)


def compute_metrics(
    t_s: ArrayLike,
    states: ArrayLike,
    theta_cmd_rad: ArrayLike,
    x_ref_m: ArrayLike,
    window: MetricWindow,
    settle_threshold_deg: float = SETTLE_THRESHOLD_DEG,
    final_span_s: float = FINAL_SPAN_S,
) -> Metrics:
    """`states` is (n, 6) in the model layout, sampled at times `t_s` (uniform or not)."""
    t = np.asarray(t_s, dtype=float)
    xs = np.asarray(states, dtype=float)
    th = np.degrees(np.asarray(theta_cmd_rad, dtype=float))
    xr = np.asarray(x_ref_m, dtype=float)
    phi_deg = np.degrees(xs[:, S.PHI])
    phi_wrapped = wrap_deg(phi_deg)
    ex = xs[:, S.X] - xr
    w = (t >= window.start_s - 1e-9) & (t <= window.end_s + 1e-9)
    tw = t[w]
    ce = float(np.trapezoid(th[w], tw)) if tw.size > 1 else 0.0
    final = t >= t[-1] - final_span_s
    return Metrics(
        rms_x_m=_rms(ex[w]),
        rms_phi_paper_deg=_rms(180.0 - phi_deg[w]),
        rms_phi_dev_deg=_rms(phi_deg[w]),
        rms_theta_deg=_rms(th[w]),
        ce_deg_s=ce,
        window_start_s=float(window.start_s),
        window_end_s=float(window.end_s),
        max_abs_x_m=float(np.max(np.abs(ex))),
        max_abs_phi_deg=float(np.max(np.abs(phi_wrapped))),
        max_abs_theta_deg=float(np.max(np.abs(th))),
        settle_5deg_s=settle_time_s(t, phi_deg, window.start_s, settle_threshold_deg),
        final_abs_phi_deg=float(np.max(np.abs(phi_wrapped[final]))),
        final_abs_x_m=float(np.max(np.abs(ex[final]))),
        rms_xy_m=_rms(ex[w]),
        max_swing_deg=float(np.max(np.abs(phi_wrapped[w]))) if np.any(w) else math.nan,
        swing_settle_s=settle_time_s(t, phi_deg, window.start_s, settle_threshold_deg),
    )


def compute_metrics3(
    t_s: ArrayLike,
    states3: ArrayLike,
    theta_cmd_rad: ArrayLike,
    p_ref_m: ArrayLike,
    window: MetricWindow,
    settle_threshold_deg: float = SETTLE_THRESHOLD_DEG,
    final_span_s: float = FINAL_SPAN_S,
) -> Metrics:
    """The metrics of a 3-D flight: `states3` is (n, 12) exact states (`layout3d.S3`, model
    frame), `p_ref_m` (n, 3) the reference positions, `theta_cmd_rad` the commanded model
    pitch (in the heading frame). The planar fields are those of the x-z projection."""
    t = np.asarray(t_s, dtype=float)
    xs = np.asarray(states3, dtype=float).reshape(t.size, -1)
    pr = np.asarray(p_ref_m, dtype=float).reshape(t.size, 3)
    angles = np.array([exact_to_angles(x) for x in xs]).reshape(t.size, -1)
    planar = np.array(
        [state(a[P3.X], a[P3.Z], a[P3.VX], a[P3.VZ], a[P3.PHI_X], a[P3.OMEGA_X]) for a in angles]
    ).reshape(t.size, 6)
    m = compute_metrics(
        t, planar, theta_cmd_rad, pr[:, 0], window, settle_threshold_deg, final_span_s
    )
    swing_deg = np.degrees([swing_magnitude_rad(x[6:9]) for x in xs])
    e_xy = np.linalg.norm(xs[:, 0:2] - pr[:, 0:2], axis=1) if t.size else np.zeros(0)
    w = (t >= window.start_s - 1e-9) & (t <= window.end_s + 1e-9)
    return replace(
        m,
        rms_xy_m=_rms(e_xy[w]),
        max_swing_deg=float(np.max(swing_deg[w])) if np.any(w) else math.nan,
        swing_settle_s=settle_time_s(t, swing_deg, window.start_s, settle_threshold_deg),
    )
