"""`SampleReservoir`: per-cycle figures (solve times, latencies, periods) in bounded memory.

The first `capacity` values are kept exactly, so for a flight of up to `capacity` cycles
(65 536: 21.8 min at 50 Hz) every percentile is the exact one of all values. After that a
uniform random sample of `capacity` values is kept (Vitter's algorithm R, seeded, so a run is
reproducible) and percentiles are estimates from it; count, min, max, mean and standard
deviation stay exact (streaming, Welford). Memory: at most `capacity` float64 (512 kB).
"""

from __future__ import annotations

import math
import random

import numpy as np

from slung_load_model import FloatArray

DEFAULT_CAPACITY = 65536
_SEED = 20240601


class SampleReservoir:
    """`append(value)` per cycle; exact count / min / max / mean / std, percentiles from the
    kept values (exact while `count <= capacity`)."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._kept = np.empty(min(capacity, 1024), dtype=float)
        self._n_kept = 0
        self.count = 0  # every value appended, finite or not
        self.finite_count = 0
        self._mean = 0.0
        self._m2 = 0.0
        self.min = math.inf
        self.max = -math.inf
        self._rng = random.Random(_SEED)

    def append(self, value: float) -> None:
        v = float(value)
        self.count += 1
        if math.isfinite(v):
            self.finite_count += 1
            delta = v - self._mean
            self._mean += delta / self.finite_count
            self._m2 += delta * (v - self._mean)
            self.min = min(self.min, v)
            self.max = max(self.max, v)
        if self._n_kept < self.capacity:
            if self._n_kept == self._kept.size:
                grown = np.empty(min(self.capacity, 2 * self._kept.size), dtype=float)
                grown[: self._n_kept] = self._kept
                self._kept = grown
            self._kept[self._n_kept] = v
            self._n_kept += 1
            return
        slot = self._rng.randrange(self.count)  # keep it with probability capacity / count
        if slot < self.capacity:
            self._kept[slot] = v

    def __len__(self) -> int:
        return self.count

    @property
    def exact(self) -> bool:
        """True while every value is kept (percentiles are exact)."""
        return self.count <= self.capacity

    def values(self) -> FloatArray:
        """The kept values (all of them while `exact`), in arrival order until then."""
        return self._kept[: self._n_kept].copy()

    def finite_values(self) -> FloatArray:
        kept = self._kept[: self._n_kept]
        return kept[np.isfinite(kept)]

    def percentile(self, q: float) -> float | None:
        """The q-th percentile (numpy's linear interpolation) of the finite values; None if
        there is none. q = 100 is the exact maximum even after sampling began."""
        finite = self.finite_values()
        if finite.size == 0:
            return None
        if q >= 100.0:
            return self.max
        return float(np.percentile(finite, q))

    @property
    def mean(self) -> float | None:
        return self._mean if self.finite_count else None

    @property
    def std(self) -> float | None:
        """Population standard deviation (numpy's default ddof = 0) of the finite values."""
        return math.sqrt(self._m2 / self.finite_count) if self.finite_count else None

    def nbytes(self) -> int:
        return int(self._kept.nbytes)
