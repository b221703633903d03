"""A CasADi Function called through preallocated numpy buffers (CasADi's `FunctionBuffer`).

`BufferedCall(fn)(a, b, ...)` evaluates the same Function as `fn(a, b, ...)`, bit for bit (it
is the same evaluation), but copies the numpy arguments into buffers the Function reads in
place and hands its results back as numpy arrays, instead of converting every argument to a
CasADi matrix and every result back. For the plant's 20-step chunk (a 50 Hz control period at
1 kHz) that conversion was ~80 of the call's ~100 us (docs/campaigns.md, "What a flight
costs"); the evaluation itself is ~20 us.

Only dense inputs and outputs (all the plant's are). Not thread-safe: one caller at a time
(each `PlantPhysics` owns its calls).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from slung_load_model import FloatArray


class BufferedCall:
    """`fn` with numpy in, numpy out, through one preallocated `FunctionBuffer`."""

    def __init__(self, fn: ca.Function) -> None:
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{fn.name()}: input {i} is not dense")
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"{fn.name()}: output {i} is not dense")
        self.function = fn
        self._buffer, self._trigger = fn.buffer()
        self._ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._out_shapes = [fn.size_out(i) for i in range(fn.n_out())]
        for i, a in enumerate(self._ins):
            self._buffer.set_arg(i, a.data)  # type: ignore[call-arg]  # the size is optional
        for i, a in enumerate(self._outs):
            self._buffer.set_res(i, a.data)  # type: ignore[call-arg]

    def __call__(self, *args: ArrayLike) -> tuple[FloatArray, ...]:
        """The results, each shaped as the Function's output (column-major, as CasADi's);
        fresh arrays, so they stay valid after the next call."""
        if len(args) != len(self._ins):
            raise TypeError(f"{self.function.name()}: {len(self._ins)} arguments, got {len(args)}")
        for buf, a in zip(self._ins, args, strict=True):
            # column-major, as CasADi stores a dense matrix; a size mismatch raises here
            buf[:] = np.asarray(a, dtype=float).reshape(-1, order="F")
        self._trigger()
        return tuple(
            out.reshape(shape, order="F").copy()
            for out, shape in zip(self._outs, self._out_shapes, strict=True)
        )
