"""The shift of a previous plan onto a new solve's nodes, shared by the planar and the 3-D
predictive controllers (any grid, uniform or not)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slung_load_model import FloatArray


@dataclass(frozen=True)
class PlanShift:
    """How the old plan maps onto the new nodes after `elapsed` seconds."""

    states: FloatArray  # (N + 1, nx): the old states at the new nodes' times, linearly
    interval: np.ndarray  # (N,): the old interval whose input applies at each new interval
    keep_node: np.ndarray  # (N + 1,): the old node nearest in time to each new node
    keep_interval: np.ndarray  # (N,): the same for the intervals (multipliers)


def intervals_at(nodes_s: FloatArray, times_s: FloatArray) -> np.ndarray:
    """The interval that holds each time after the plan's start (clipped to the grid): the
    rule of `Ocp.interval_at`, for many times at once."""
    k = np.searchsorted(nodes_s, np.asarray(times_s) + 1e-9, side="right") - 1
    return np.clip(k, 0, len(nodes_s) - 2)


def shift_plan(
    old_states: FloatArray, nodes_s: FloatArray, elapsed_s: float, x_now: FloatArray
) -> PlanShift:
    """Sample the old plan at the new nodes' times (held at its end): states linearly with the
    first one replaced by the state now, inputs piecewise constant as they are applied; each
    new node takes the multipliers of the old node nearest in time (on a uniform grid, the
    shift by the whole number of steps elapsed)."""
    n = len(nodes_s) - 1
    tau_s = elapsed_s + nodes_s
    # np.interp of every state at once, in its arithmetic (slope * (t - t_j) + y_j, the last
    # node's value from its time on), so the warm start is the same to the last bit.
    j = np.clip(np.searchsorted(nodes_s, tau_s, side="right") - 1, 0, n - 1)
    slope = (old_states[j + 1] - old_states[j]) / (nodes_s[j + 1] - nodes_s[j])[:, None]
    states = slope * (tau_s - nodes_s[j])[:, None] + old_states[j]
    states[tau_s >= nodes_s[-1]] = old_states[-1]
    states[0] = x_now
    interval = intervals_at(nodes_s, tau_s[:n])
    keep_node = np.abs(nodes_s[None, :] - tau_s[:, None]).argmin(axis=1)
    return PlanShift(states, interval, keep_node, np.minimum(keep_node[:n], n - 1))
