"""The figure of an in-process 3-D flight (`simulate.py --plot` with a 3-D controller).

In the replay plot's style (`mavlink_bridge.replay.style`: state solid, commands dashed,
reference dotted): a top view, North up and East right, of the vehicle's and the load's
paths with the reference; and over time the swing magnitude (the cable's angle from hanging,
the 5 deg band shaded), the swing azimuth (compass bearing of the load from the vehicle),
the horizontal position error, roll and pitch (commands dashed) and the thrust command.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from slung_load_model import FloatArray
from slung_load_model.layout3d import S3, swing_azimuth_rad, swing_magnitude_rad

if TYPE_CHECKING or __package__:  # imported as tools.<name> (console scripts)
    from .closed_loop3d import ClosedLoop3dResult
else:  # run as a script (python tools/<name>.py) or imported by the tests
    from closed_loop3d import ClosedLoop3dResult

AZIMUTH_SHOWN_ABOVE_DEG = 0.5  # the azimuth of a hanging cable is meaningless


def swing_deg(states3: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(magnitude, compass bearing in [0, 360)) [deg] of each state's cable direction; the
    bearing is NaN where the swing is under AZIMUTH_SHOWN_ABOVE_DEG."""
    q = states3[:, S3.QX : S3.QZ + 1]
    mag = np.degrees([swing_magnitude_rad(v) for v in q])
    bearing = np.mod(-np.degrees([swing_azimuth_rad(v) for v in q]), 360.0)
    return mag, np.where(mag >= AZIMUTH_SHOWN_ABOVE_DEG, bearing, np.nan)


def plot_result3d(
    result: ClosedLoop3dResult, path: Path, cable_m: float, hover_n: float | None = None
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavlink_bridge.replay import style

    t, xs = result.t_s, result.states3
    north, east = xs[:, S3.X], -xs[:, S3.Y]
    load = xs[:, S3.X : S3.Z + 1] + cable_m * xs[:, S3.QX : S3.QZ + 1]
    mag, bearing = swing_deg(xs)
    e_xy = np.linalg.norm(xs[:, S3.X : S3.Y + 1] - result.p_ref_m[:, :2], axis=1)
    with style.figure_style():
        fig = plt.figure(figsize=(13, 9))
        grid = fig.add_gridspec(5, 2, width_ratios=(1.0, 1.2))
        top = fig.add_subplot(grid[:, 0])
        top.plot(-result.p_ref_m[:, 1], result.p_ref_m[:, 0], label="reference",
                 **style.REFERENCE_LINE)  # fmt: skip
        top.plot(east, north, label="vehicle", **style.STATE_LINE)
        top.plot(-load[:, 1], load[:, 0], label="load", color=style.LOAD, linewidth=0.8)
        top.plot(east[:1], north[:1], "o", color=style.STATE, label="start")
        top.plot(-result.p_ref_m[-1:, 1], result.p_ref_m[-1:, 0], "x", color=style.REFERENCE,
                 label="reference at the end")  # fmt: skip
        top.set_xlabel("East [m]")
        top.set_ylabel("North [m]")
        top.set_aspect("equal", adjustable="datalim")
        top.set_title("top view (North up)")
        top.legend(loc="upper right")
        ax = [fig.add_subplot(grid[i, 1]) for i in range(5)]
        for a in ax[1:]:
            a.sharex(ax[0])
        ax[0].axhspan(0.0, 5.0, color=style.APPLIED, alpha=0.08)
        ax[0].plot(t, mag, label="swing magnitude", **style.STATE_LINE)
        ax[0].set_ylabel("swing [deg]")
        ax[1].plot(t, bearing, ".", markersize=1.5, color=style.STATE, label="swing azimuth")
        ax[1].set_ylim(0.0, 360.0)
        ax[1].set_yticks([0, 90, 180, 270, 360])
        ax[1].set_ylabel("azimuth [deg]\n(compass)")
        ax[2].plot(t, e_xy, label="|horizontal error|", **style.STATE_LINE)
        ax[2].set_ylabel("xy error [m]")
        att, cmd = np.degrees(result.attitude_rad), np.degrees(result.command)
        ax[3].plot(t, att[:, 0], label="roll", **style.STATE_LINE)
        ax[3].plot(t, cmd[:, 0], label="roll command", **style.SETPOINT_LINE)
        ax[3].plot(t, att[:, 1], label="theta", **{**style.STATE_LINE, "color": style.LOAD})
        ax[3].plot(t, cmd[:, 1], label="theta command",
                   **{**style.SETPOINT_LINE, "color": style.PREDICTION})  # fmt: skip
        ax[3].set_ylabel("tilt [deg]")
        if hover_n is not None:
            ax[4].axhline(hover_n, label="hover thrust", **style.REFERENCE_LINE)
        ax[4].plot(t, result.command[:, 3], label="thrust command", **style.SETPOINT_LINE)
        ax[4].set_ylabel("thrust [N]")
        ax[4].set_xlabel("t since engagement [s]")
        for a in ax:
            style.mark_engagement(a)
            a.legend(loc="upper right")
        fig.suptitle(f"{result.scenario.name} / {result.controller} (in-process, 3-D)")
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
        plt.close(fig)
    return path
