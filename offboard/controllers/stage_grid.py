"""The multiple-shooting NLP's layout in fatrop's stage order, shared by the planar and the 3-D
OCP: w = [x_0, u_0, s_0, x_1, u_1, s_1, ..., x_N] (s_k: the soft bounds' slacks) and
g = [x_0 - p_x0, (x_{k+1} - F_k, path rows_k) for each stage]."""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from slung_load_model import FloatArray


class StageGrid:
    """Packing, unpacking and sizes of one OCP's decision and constraint vectors. The OCP
    dataclass gives `steps_s`, `nx`, `n_soft`, `n_path` and the class's `n_inputs`."""

    n_inputs: ClassVar[int]
    steps_s: tuple[float, ...]  # length of each interval, k = 0..N-1
    nx: int
    n_soft: int  # slack variables per stage

    if TYPE_CHECKING:

        @property
        def n_path(self) -> int:
            """Soft-bound rows per stage."""
            ...

    def __post_init__(self) -> None:
        # The bounds are the problem's, read-only: a solver may check them once (riccati_ip).
        for name in ("lbw", "ubw", "lbg", "ubg"):
            getattr(self, name).setflags(write=False)

    @property
    def horizon_steps(self) -> int:
        return len(self.steps_s)

    @cached_property
    def node_times_s(self) -> FloatArray:
        """Time of each node from the start of the plan, N + 1 values (computed once: the warm
        start asks for it every step)."""
        times = np.concatenate([[0.0], np.cumsum(self.steps_s)])
        times.setflags(write=False)
        return times

    @property
    def horizon_s(self) -> float:
        return float(sum(self.steps_s))

    @property
    def stage_size(self) -> int:
        return self.nx + self.n_inputs + self.n_soft

    @property
    def n_w(self) -> int:
        return self.horizon_steps * self.stage_size + self.nx

    @property
    def n_g(self) -> int:
        return self.nx + self.horizon_steps * (self.nx + self.n_path)

    @property
    def equality(self) -> list[bool]:
        """Which constraints are equalities (fatrop's structure detection needs it)."""
        stage = [True] * self.nx + [False] * self.n_path
        return [True] * self.nx + stage * self.horizon_steps

    def interval_at(self, t_s: float) -> int:
        """The interval that holds time `t_s` after the plan's start (clipped to the grid)."""
        k = int(np.searchsorted(self.node_times_s, t_s + 1e-9, side="right")) - 1
        return min(max(k, 0), self.horizon_steps - 1)

    def _stages(self, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        n, size = self.horizon_steps, self.stage_size
        flat = np.asarray(w, dtype=float)
        return flat[: n * size].reshape(n, size), flat[n * size :]

    def unpack(self, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """w -> (states (N + 1, nx), inputs (N, n_inputs))."""
        stages, last = self._stages(w)
        states = np.vstack([stages[:, : self.nx], last])
        return states, stages[:, self.nx : self.nx + self.n_inputs].copy()

    def unpack_slacks(self, w: FloatArray) -> FloatArray:
        """w -> slacks (N, n_soft), in the order the OCP lays its soft bounds out."""
        stages, _ = self._stages(w)
        return stages[:, self.nx + self.n_inputs :].copy()

    def pack(
        self, states: FloatArray, inputs: FloatArray, slacks: FloatArray | None = None
    ) -> FloatArray:
        n = self.horizon_steps
        s = np.zeros((n, self.n_soft)) if slacks is None else np.asarray(slacks, dtype=float)
        stages = np.hstack([states[:-1], inputs, s.reshape(n, self.n_soft)]).ravel()
        return np.concatenate([stages, states[-1]])

    def split_g(self, g: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Constraint-sized vector -> (per node: the equality that defines it (N + 1, nx),
        per stage: the soft-bound rows (N, n_path))."""
        flat = np.asarray(g, dtype=float)
        n, nx, npath = self.horizon_steps, self.nx, self.n_path
        stages = flat[nx:].reshape(n, nx + npath)
        return np.vstack([flat[:nx], stages[:, :nx]]), stages[:, nx:].copy()

    def join_g(self, defining: FloatArray, path: FloatArray) -> FloatArray:
        n = self.horizon_steps
        stages = np.hstack([defining[1:], np.asarray(path).reshape(n, self.n_path)])
        return np.concatenate([defining[0], stages.ravel()])
