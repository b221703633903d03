"""One figure style for every plot and animation of the project: the replay plot, the flight
animation, and the tools' figures (simulate, paper report).

Colours name what is drawn, not where: the measured state is always blue, a setpoint always
orange and dashed, the reference always black and dotted, the NMPC's prediction always purple.
`figure_style()` is a matplotlib rc context with the fonts and line widths.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import matplotlib as mpl
from matplotlib.axes import Axes

STATE = "#1f77b4"  # measured / true state
SETPOINT = "#ff7f0e"  # what the controller commanded
APPLIED = "#2ca02c"  # what the autopilot applied (reported back)
REFERENCE = "#000000"  # the mission's reference
PREDICTION = "#9467bd"  # the NMPC's predicted path
VEHICLE = "#333333"
ROTOR = "#d62728"
CABLE = "#7f7f7f"
LOAD = "#8c564b"
ENGAGEMENT = "#17becf"  # the t = 0 marker
# One colour per controller in comparisons (paper figures, simulate).
CONTROLLERS = {"nmpc": STATE, "mpc": SETPOINT, "lqr": APPLIED}
CONTROLLERS.update({"nmpc3d": STATE, "mpc3d": SETPOINT, "lqr3d": APPLIED})  # the 3-D ones

STATE_LINE: dict[str, Any] = {"color": STATE, "linewidth": 1.4}
SETPOINT_LINE: dict[str, Any] = {"color": SETPOINT, "linewidth": 1.1, "linestyle": "--"}
APPLIED_LINE: dict[str, Any] = {"color": APPLIED, "linewidth": 1.1}
REFERENCE_LINE: dict[str, Any] = {"color": REFERENCE, "linewidth": 1.0, "linestyle": ":"}
PREDICTION_LINE: dict[str, Any] = {"color": PREDICTION, "linewidth": 1.2, "linestyle": "--"}
ENGAGEMENT_LINE: dict[str, Any] = {"color": ENGAGEMENT, "linewidth": 1.0, "linestyle": "-."}

RC: dict[str, Any] = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.4,
    "figure.dpi": 100,
    "savefig.dpi": 100,
}


@contextmanager
def figure_style() -> Iterator[None]:
    """Fonts, grid and line widths of every figure; wrap the figure's creation and saving."""
    with mpl.rc_context(RC):  # type: ignore[arg-type]
        yield


def mark_engagement(ax: Axes, t_s: float = 0.0, label: bool = False) -> None:
    """The vertical marker of the engagement (t = 0 of the flight plots)."""
    ax.axvline(t_s, label="engaged" if label else None, **ENGAGEMENT_LINE)
