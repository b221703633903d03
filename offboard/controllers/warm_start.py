"""The shift of a previous plan onto a new solve's nodes, shared by the planar and the 3-D
predictive controllers (any grid, uniform or not)."""

from __future__ import annotations

from collections.abc import Callable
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


def shift_plan(
    old_states: FloatArray,
    nodes_s: FloatArray,
    elapsed_s: float,
    interval_at: Callable[[float], int],
    x_now: FloatArray,
) -> PlanShift:
    """Sample the old plan at the new nodes' times (held at its end): states linearly with the
    first one replaced by the state now, inputs piecewise constant as they are applied; each
    new node takes the multipliers of the old node nearest in time (on a uniform grid, the
    shift by the whole number of steps elapsed)."""
    n = len(nodes_s) - 1
    tau_s = elapsed_s + nodes_s
    states = np.column_stack(
        [np.interp(tau_s, nodes_s, old_states[:, j]) for j in range(old_states.shape[1])]
    )
    states[0] = x_now
    interval = np.array([interval_at(t) for t in tau_s[:n]])
    keep_node = np.abs(nodes_s[None, :] - tau_s[:, None]).argmin(axis=1)
    return PlanShift(states, interval, keep_node, np.minimum(keep_node[:n], n - 1))
