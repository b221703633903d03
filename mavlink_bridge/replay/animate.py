"""`animate FILE --out F.gif|F.mp4`: the flight as an animation.

Left, the side view (x north, z up) of the vehicle body and its rotors, the cable, the load
(with its recent track), the reference and, where the log has it, the NMPC's predicted path of
the vehicle and the load; right, the load angle against time with a moving cursor. A 3-D log
(a 3-D plant's truth with `y_m`, or an offboard log with `state3`) gains a top view between
them (east right, north up: the vehicle, the cable and the load seen from above, the load's
recent track, the reference path and point), and its angle panel shows the swing magnitude
(the cable's angle from the downward vertical); a planar log is drawn as before. Time is the
flight time, t = 0 at engagement (as in `plot`), on the vehicle's boot clock where the log has
one, so a lockstep log plays at flight speed (`--speed` scales it).

Reads what the Foxglove conversion reads (`mavlink_bridge.foxglove.sources`): a plant log's
`/sim/truth` or an offboard log's `/offboard/diagnostics`, the attached `params.toml` for the
cable and arm lengths, and (`--offboard`) an offboard log's predictions beside a plant log.
GIFs are written with Pillow (comes with matplotlib); MP4 needs ffmpeg on PATH.
"""

from __future__ import annotations

import bisect
import math
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

from ..errors import FlightLogError
from ..flight_log import FlightLog, open_flight_log
from ..foxglove.sources import (
    DIAGNOSTICS_TOPIC,
    SIM_EVENTS_TOPIC,
    TRUTH_TOPIC,
    SceneInputs,
    Stamp,
    VehicleSample,
    scene_inputs,
    with_offboard,
)
from . import style
from .progress import Progress

FORMATS = (".gif", ".mp4")
TRACK_S = 2.0  # how much of the load's past track is drawn
FIGSIZE_IN = (8.0, 3.6)
FIGSIZE_3D_IN = (11.0, 3.6)  # side view, top view, swing


def is_3d_log(log: FlightLog) -> bool:
    """A 3-D plant's truth (it has `y_m`) or a 3-D offboard's diagnostics (`state3`)."""
    for m in log.messages([TRUTH_TOPIC]):
        return "y_m" in m.json()
    for m in log.messages([DIAGNOSTICS_TOPIC]):
        return isinstance(m.json().get("state3"), list)
    return False


def swing_deg(v: VehicleSample, cable_m: float) -> float:
    """The swing magnitude [deg]: the angle of the vehicle-to-load line from the downward
    vertical (model frame: y West, z up)."""
    dx, dy = v.load_xz_m[0] - v.x_m, v.load_y_m - v.y_m
    dz = v.load_xz_m[1] - v.z_m
    return math.degrees(math.atan2(math.hypot(dx, dy), -dz)) if cable_m > 0 else 0.0


class AnimationError(FlightLogError):
    """The animation cannot be written as asked (format, missing ffmpeg)."""


def check_output(out: Path) -> None:
    """Raises AnimationError unless `out` is a .gif, or an .mp4 with ffmpeg on PATH."""
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise AnimationError(f"{out}: the animation must be a .gif or an .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise AnimationError(
            f"{out}: writing MP4 needs ffmpeg, which is not on PATH: write a .gif instead "
            "(--out flight.gif) or install ffmpeg"
        )


@dataclass(frozen=True)
class AnimationResult:
    frames: int
    duration_s: float  # flight time shown
    warnings: list[str]


def _use_boot(stamps: list[Stamp]) -> bool:
    return bool(stamps) and all(s.boot_s is not None for s in stamps)


def _time_s(stamp: Stamp, boot: bool) -> float:
    if boot and stamp.boot_s is not None:
        return stamp.boot_s
    return stamp.wall_ns / 1e9


def _engagement_s(log: FlightLog, inputs: SceneInputs, boot: bool) -> float:
    """The engagement on the samples' clock: the plant's "engaged" event, else the first
    sample (an offboard log's first diagnostics record is its engagement)."""
    for m in log.messages([SIM_EVENTS_TOPIC]):
        r = m.json()
        if r.get("kind") != "engaged":
            continue
        boot_ms = r.get("boot_ms")
        if boot and isinstance(boot_ms, int):
            return boot_ms / 1000.0
        return m.log_time_ns / 1e9
    return _time_s(inputs.vehicle[0].stamp, boot)


def _bounds(inputs: SceneInputs) -> tuple[float, float, float, float]:
    xs, zs = [], []
    for v in inputs.vehicle:
        xs += [v.x_m, v.load_xz_m[0]]
        zs += [v.z_m, v.load_xz_m[1]]
    for r in inputs.references:
        xs.append(r.x_m)
        zs.append(r.z_m)
    margin = inputs.drawing.arm_m + 0.3
    x0, x1, z0, z1 = min(xs) - margin, max(xs) + margin, min(zs) - margin, max(zs) + margin
    # equal aspect: widen the narrower side so the side view is not squashed
    w, h = x1 - x0, z1 - z0
    if w < 1.6 * h:
        c = 0.5 * (x0 + x1)
        x0, x1 = c - 0.8 * h, c + 0.8 * h
    else:
        c = 0.5 * (z0 + z1)
        z0, z1 = c - w / 3.2, c + w / 3.2
    return x0, x1, z0, z1


def _top_bounds(inputs: SceneInputs) -> tuple[float, float, float, float]:
    """East and north extents (east = -y, north = x) of the vehicle, load and reference,
    squared so the top view is not squashed."""
    es, ns = [], []
    for v in inputs.vehicle:
        es += [-v.y_m, -v.load_y_m]
        ns += [v.x_m, v.load_xz_m[0]]
    for r in inputs.references:
        es.append(-r.y_m)
        ns.append(r.x_m)
    margin = inputs.drawing.arm_m + 0.3
    e0, e1, n0, n1 = min(es) - margin, max(es) + margin, min(ns) - margin, max(ns) + margin
    half = 0.5 * max(e1 - e0, n1 - n0)
    ce, cn = 0.5 * (e0 + e1), 0.5 * (n0 + n1)
    return ce - half, ce + half, cn - half, cn + half


def animate(
    path: Path,
    out: Path,
    offboard_path: Path | None = None,
    fps: int = 20,
    speed: float = 1.0,
    stream: TextIO | None = None,
) -> AnimationResult:
    """Write the animation of the log at `path` to `out` (.gif or .mp4)."""
    if not fps > 0 or not speed > 0:
        raise AnimationError(f"fps and speed must be > 0, got fps {fps}, speed {speed}")
    check_output(out)
    log = open_flight_log(path)
    inputs = scene_inputs(log)
    if offboard_path is not None:
        with_offboard(inputs, open_flight_log(offboard_path))
    if not inputs.vehicle:
        raise FlightLogError(f"{path}: no usable vehicle samples to animate")
    boot = _use_boot([v.stamp for v in inputs.vehicle])
    t0 = _engagement_s(log, inputs, boot)
    t_v = [_time_s(v.stamp, boot) - t0 for v in inputs.vehicle]
    t_p = [_time_s(p.stamp, boot) - t0 for p in inputs.predictions]
    t_r = [_time_s(r.stamp, boot) - t0 for r in inputs.references]
    three_d = is_3d_log(log)
    d = inputs.drawing
    if three_d:
        phi_deg = [swing_deg(v, d.cable_m) for v in inputs.vehicle]
    else:
        phi_deg = [math.degrees(v.phi_rad) for v in inputs.vehicle]
    span = max(t_v[-1] - t_v[0], 0.0)
    n_frames = max(1, math.floor(span / speed * fps) + 1)

    with style.figure_style():
        if three_d:
            fig, (side, top, angle) = plt.subplots(
                1, 3, figsize=FIGSIZE_3D_IN, gridspec_kw={"width_ratios": [1.6, 1.0, 1.0]}
            )
            top_artists = _top_view(top, inputs)
        else:
            fig, (side, angle) = plt.subplots(
                1, 2, figsize=FIGSIZE_IN, gridspec_kw={"width_ratios": [1.6, 1.0]}
            )
            top_artists = None
        x0, x1, z0, z1 = _bounds(inputs)
        side.set_xlim(x0, x1)
        side.set_ylim(z0, z1)
        side.set_aspect("equal", adjustable="box")
        side.set_xlabel("x north [m]")
        side.set_ylabel("z up [m]")
        side.set_title("side view")
        if inputs.references:
            side.plot([r.x_m for r in inputs.references], [r.z_m for r in inputs.references],
                      label="reference", **style.REFERENCE_LINE)  # fmt: skip
        (pred_vehicle,) = side.plot([], [], label="NMPC prediction", **style.PREDICTION_LINE)
        (pred_load,) = side.plot([], [], **{**style.PREDICTION_LINE, "linestyle": ":"})
        (track,) = side.plot([], [], color=style.LOAD, linewidth=0.8, alpha=0.5)
        (cable,) = side.plot([], [], color=style.CABLE, linewidth=1.2)
        (body,) = side.plot([], [], color=style.VEHICLE, linewidth=3.0, solid_capstyle="round")
        (rotors,) = side.plot([], [], color=style.ROTOR, linewidth=2.0)
        (load,) = side.plot([], [], "o", color=style.LOAD, markersize=7, label="load")
        (ref_dot,) = side.plot([], [], "x", color=style.REFERENCE, markersize=6)
        clock = side.text(0.02, 0.95, "", transform=side.transAxes, va="top")
        side.legend(loc="lower right")

        angle.plot(t_v, phi_deg, **style.STATE_LINE)
        style.mark_engagement(angle, 0.0, label=True)
        angle.set_xlabel("t since engagement [s]")
        angle.set_ylabel("swing magnitude [deg]" if three_d else "load angle phi [deg]")
        angle.set_title("swing" if three_d else "load angle")
        cursor = angle.axvline(t_v[0], color=style.SETPOINT, linewidth=1.0)
        (cursor_dot,) = angle.plot([], [], "o", color=style.SETPOINT, markersize=4)
        angle.legend(loc="upper right")
        fig.tight_layout()

        track_n = max(1, round(TRACK_S / max(span / max(len(t_v) - 1, 1), 1e-6)))
        has_pred = bool(inputs.predictions)

        def draw(k: int) -> list[Artist]:
            t = t_v[0] + k * speed / fps
            i = max(0, min(len(t_v) - 1, bisect.bisect_right(t_v, t) - 1))
            v = inputs.vehicle[i]
            c, s = math.cos(v.theta_rad), math.sin(v.theta_rad)
            # R_y(theta) in the x-z plane: the nose (1, 0) goes to (cos, -sin)
            nose = (v.x_m + d.arm_m * c, v.z_m - d.arm_m * s)
            tail = (v.x_m - d.arm_m * c, v.z_m + d.arm_m * s)
            body.set_data([tail[0], nose[0]], [tail[1], nose[1]])
            up = (0.04 * s, 0.04 * c)  # rotor discs just above the arm ends, along the thrust
            r = d.rotor_radius_m
            rx, rz = [], []
            for hub in (nose, tail):
                hx, hz = hub[0] + up[0], hub[1] + up[1]
                rx += [hx - r * c, hx + r * c, math.nan]
                rz += [hz + r * s, hz - r * s, math.nan]
            rotors.set_data(rx, rz)
            cable.set_data([v.x_m, v.load_xz_m[0]], [v.z_m, v.load_xz_m[1]])
            load.set_data([v.load_xz_m[0]], [v.load_xz_m[1]])
            lo = max(0, i - track_n)
            track.set_data([w.load_xz_m[0] for w in inputs.vehicle[lo : i + 1]],
                           [w.load_xz_m[1] for w in inputs.vehicle[lo : i + 1]])  # fmt: skip
            if has_pred:
                j = bisect.bisect_right(t_p, t) - 1
                p = inputs.predictions[j] if j >= 0 else None
                pred_vehicle.set_data(*_xz(p.vehicle_xz_m if p else []))
                pred_load.set_data(*_xz(p.load_xz_m if p else []))
            if t_r:
                j = max(0, bisect.bisect_right(t_r, t) - 1)
                ref_dot.set_data([inputs.references[j].x_m], [inputs.references[j].z_m])
            clock.set_text(f"t = {t_v[i]:5.2f} s")
            cursor.set_xdata([t_v[i], t_v[i]])
            cursor_dot.set_data([t_v[i]], [phi_deg[i]])
            drawn: list[Artist] = [body, rotors, cable, load, track, pred_vehicle, pred_load,
                                   ref_dot, clock]  # fmt: skip
            if top_artists is not None:
                jr = max(0, bisect.bisect_right(t_r, t) - 1) if t_r else None
                drawn += top_artists.draw(inputs, i, lo, jr)
            return drawn

        anim = FuncAnimation(fig, draw, frames=n_frames, blit=False)
        writer = PillowWriter(fps=fps) if out.suffix.lower() == ".gif" else FFMpegWriter(fps=fps)
        progress = Progress(f"animate {out.name}", n_frames, stream or sys.stderr)
        try:
            anim.save(str(out), writer=writer,
                      progress_callback=lambda done, _n: progress.update(done + 1))  # fmt: skip
        except OSError as exc:
            raise FlightLogError(f"cannot write animation {out}: {exc}") from exc
        finally:
            plt.close(fig)
    return AnimationResult(n_frames, span, list(inputs.warnings))


@dataclass(frozen=True)
class _TopArtists:
    """The top view's moving parts (east = -y right, north = x up)."""

    vehicle: Line2D
    cable: Line2D
    load: Line2D
    track: Line2D
    ref_dot: Line2D

    def draw(self, inputs: SceneInputs, i: int, lo: int, j: int | None) -> list[Artist]:
        v = inputs.vehicle[i]
        self.vehicle.set_data([-v.y_m], [v.x_m])
        self.cable.set_data([-v.y_m, -v.load_y_m], [v.x_m, v.load_xz_m[0]])
        self.load.set_data([-v.load_y_m], [v.load_xz_m[0]])
        past = inputs.vehicle[lo : i + 1]
        self.track.set_data([-w.load_y_m for w in past], [w.load_xz_m[0] for w in past])
        if j is not None:
            r = inputs.references[j]
            self.ref_dot.set_data([-r.y_m], [r.x_m])
        return [self.vehicle, self.cable, self.load, self.track, self.ref_dot]


def _top_view(top: Axes, inputs: SceneInputs) -> _TopArtists:
    e0, e1, n0, n1 = _top_bounds(inputs)
    top.set_xlim(e0, e1)
    top.set_ylim(n0, n1)
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_title("top view")
    if inputs.references:
        top.plot([-r.y_m for r in inputs.references], [r.x_m for r in inputs.references],
                 **style.REFERENCE_LINE)  # fmt: skip
    (track,) = top.plot([], [], color=style.LOAD, linewidth=0.8, alpha=0.5)
    (cable,) = top.plot([], [], color=style.CABLE, linewidth=1.2)
    (vehicle,) = top.plot([], [], "s", color=style.VEHICLE, markersize=6)
    (load,) = top.plot([], [], "o", color=style.LOAD, markersize=7)
    (ref_dot,) = top.plot([], [], "x", color=style.REFERENCE, markersize=6)
    return _TopArtists(vehicle, cable, load, track, ref_dot)


def _xz(points: list[tuple[float, float]]) -> tuple[list[float], list[float]]:
    return [p[0] for p in points], [p[1] for p in points]
