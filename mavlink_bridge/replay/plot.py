"""`plot FILE [-o PNG]`: the flight at a glance (x, z, load angle, pitch, thrust vs time).

t = 0 is the engagement (marked); the reference is drawn on every axis where it is known
(x and z from the mission, the load's reference is hanging still, phi = 0); thrust is shown
in newtons, applied (the autopilot's ATTITUDE_TARGET) beside the setpoint, where the log
gives the hover throttle, else normalised. The colours and fonts are `style.py`'s.
"""

from __future__ import annotations

from pathlib import Path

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
        axes[4].set_xlabel(
            "t since engagement (autopilot clock) [s]"
            if e
            else "autopilot time since the first message [s] (no engagement in the log)"
        )
        status = " (TRUNCATED)" if log.truncated else ""
        status += " (CORRUPTED)" if log.corrupted else ""
        fig.suptitle(
            f"{log.path.name}{status}: state (solid), setpoints (dashed), reference (dotted)"
        )
        fig.tight_layout()
        try:
            fig.savefig(output)
        except OSError as exc:
            raise FlightLogError(f"cannot write plot {output}: {exc.strerror}") from exc
        finally:
            plt.close(fig)
    return flight
