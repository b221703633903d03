"""`plot FILE [-o PNG]`: the flight at a glance (x, z, load angle, pitch, thrust vs time).

t = 0 is the engagement (marked); the reference is drawn on every axis where it is known
(x and z from the mission, the load's reference is hanging still, phi = 0); thrust is shown
in newtons, applied (the autopilot's ATTITUDE_TARGET) beside the setpoint, where the log
gives the hover throttle, else normalised. The colours and fonts are `style.py`'s.

A 3-D log (`FlightSeries.is_3d`: the 3-D load LOAD3, or motion off the x-z plane) adds y
(West), roll, the swing's magnitude and azimuth (the planar angle phi stays beside the
magnitude: it is the swing's x-z projection) and a top view (North against East).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes

from ..errors import FlightLogError
from ..flight_log import FlightLog
from . import style
from .flight_series import FlightSeries, Series, extract_flight


def _panel(
    ax: Axes,
    ylabel: str,
    state: Series,
    setpoint: Series | None,
    reference: Series | None = None,
    engaged: bool = False,
) -> None:
    if reference is not None and len(reference):
        ax.plot(reference.t_s, reference.values, label=reference.label, **style.REFERENCE_LINE)
    if len(state):
        ax.plot(state.t_s, state.values, label=state.label, **style.STATE_LINE)
    if setpoint is not None and len(setpoint):
        ax.plot(setpoint.t_s, setpoint.values, label=setpoint.label, **style.SETPOINT_LINE)
    if not len(state) and (setpoint is None or not len(setpoint)):
        ax.text(0.5, 0.5, "not in the log", transform=ax.transAxes, ha="center", color="grey")
    if engaged:
        style.mark_engagement(ax)
    ax.set_ylabel(ylabel)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right")


def _hanging(state: Series) -> Series | None:
    if not len(state):
        return None
    return Series("reference (hanging)", (state.t_s[0], state.t_s[-1]), (0.0, 0.0))


def plot_flight(log: FlightLog, output: Path) -> FlightSeries:
    """Write the PNG; raises FlightLogError if the log holds none of the plotted messages."""
    flight = extract_flight(log)
    if not any(len(s) for s in flight.all()):
        raise FlightLogError(
            f"{log.path}: nothing to plot: no LOCAL_POSITION_NED, ATTITUDE, DEBUG_VECT 'LOAD', "
            "SET_ATTITUDE_TARGET or ATTITUDE_TARGET messages in the log"
        )
    if flight.is_3d:
        return _plot_flight3d(log, flight, output)
    e = flight.engaged
    with style.figure_style():
        fig, axes = plt.subplots(5, 1, sharex=True, figsize=(10, 11))
        _panel(axes[0], "x north [m]", flight.x_m, flight.x_setpoint_m, flight.x_reference_m, e)
        _panel(axes[1], "z up [m]", flight.z_m, flight.z_setpoint_m, flight.z_reference_m, e)
        _panel(axes[2], "load phi [deg]", flight.phi_deg, None, _hanging(flight.phi_deg), e)
        _panel(axes[3], "theta [deg]", flight.theta_deg, flight.theta_setpoint_deg, None, e)
        if len(flight.thrust_n) or len(flight.thrust_setpoint_n):
            _panel(axes[4], "thrust [N]", Series("", (), ()), flight.thrust_setpoint_n, None, e)
            if len(flight.thrust_n):
                axes[4].plot(flight.thrust_n.t_s, flight.thrust_n.values,
                             label=flight.thrust_n.label, **style.APPLIED_LINE)  # fmt: skip
                axes[4].legend(loc="upper right")
            axes[4].set_title(f"hover throttle {flight.hover_throttle:.3f}", loc="left")
        else:
            _panel(axes[4], "thrust [0..1]", flight.thrust, flight.thrust_setpoint, None, e)
        _thrust_panel(axes[4], flight)
        _finish(fig, axes[4], log, flight, output)
    return flight


def _thrust_panel(ax: Axes, flight: FlightSeries) -> None:
    e = flight.engaged
    if len(flight.thrust_n) or len(flight.thrust_setpoint_n):
        _panel(ax, "thrust [N]", Series("", (), ()), flight.thrust_setpoint_n, None, e)
        if len(flight.thrust_n):
            ax.plot(flight.thrust_n.t_s, flight.thrust_n.values, label=flight.thrust_n.label,
                    **style.APPLIED_LINE)  # fmt: skip
            ax.legend(loc="upper right")
        ax.set_title(f"hover throttle {flight.hover_throttle:.3f}", loc="left")
    else:
        _panel(ax, "thrust [0..1]", flight.thrust, flight.thrust_setpoint, None, e)


def _finish(fig: Any, last_time_axis: Axes, log: FlightLog, flight: FlightSeries,
            output: Path) -> None:  # fmt: skip
    last_time_axis.set_xlabel(
        "t since engagement (autopilot clock) [s]"
        if flight.engaged
        else "autopilot time since the first message [s] (no engagement in the log)"
    )
    status = " (TRUNCATED)" if log.truncated else ""
    status += " (CORRUPTED)" if log.corrupted else ""
    fig.suptitle(f"{log.path.name}{status}: state (solid), setpoints (dashed), reference (dotted)")
    fig.tight_layout()
    try:
        fig.savefig(output)
    except OSError as exc:
        raise FlightLogError(f"cannot write plot {output}: {exc.strerror}") from exc
    finally:
        plt.close(fig)


def _plot_flight3d(log: FlightLog, flight: FlightSeries, output: Path) -> FlightSeries:
    """The 3-D figure: eight time panels and the top view."""
    e = flight.engaged
    with style.figure_style():
        fig = plt.figure(figsize=(10, 20))
        grid = fig.add_gridspec(10, 1, height_ratios=[1] * 8 + [0.15, 2.2])
        axes = [fig.add_subplot(grid[0])]
        axes += [fig.add_subplot(grid[i], sharex=axes[0]) for i in range(1, 8)]
        _panel(axes[0], "x north [m]", flight.x_m, flight.x_setpoint_m, flight.x_reference_m, e)
        _panel(axes[1], "y west [m]", flight.y_m, None, None, e)
        _panel(axes[2], "z up [m]", flight.z_m, flight.z_setpoint_m, flight.z_reference_m, e)
        _panel(axes[3], "swing [deg]", flight.swing_deg, None, _hanging(flight.swing_deg), e)
        if len(flight.phi_deg):
            axes[3].plot(flight.phi_deg.t_s, flight.phi_deg.values,
                         label="x-z projection phi [deg]", **style.SETPOINT_LINE)  # fmt: skip
            axes[3].legend(loc="upper right")
        _panel(axes[4], "azimuth [deg]", flight.swing_azimuth_deg, None, None, e)
        _panel(axes[5], "roll [deg]", flight.roll_deg, flight.roll_setpoint_deg, None, e)
        _panel(axes[6], "theta [deg]", flight.theta_deg, flight.theta_setpoint_deg, None, e)
        _thrust_panel(axes[7], flight)
        top = fig.add_subplot(grid[9])
        _top_view(top, flight)
        _finish(fig, axes[7], log, flight, output)
    return flight


def _top_view(ax: Axes, flight: FlightSeries) -> None:
    """North against East (a map seen from above): the model's y is West, so East = -y."""
    n = min(len(flight.x_m), len(flight.y_m))
    if n:
        east = [-v for v in flight.y_m.values[:n]]
        ax.plot(east, flight.x_m.values[:n], label="path", **style.STATE_LINE)
        ax.plot(east[:1], flight.x_m.values[:1], "o", color="grey", label="start")
        ax.legend(loc="upper right")
    else:
        ax.text(0.5, 0.5, "not in the log", transform=ax.transAxes, ha="center", color="grey")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("top view", loc="left")
