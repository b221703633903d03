"""The part of an estimated disturbance the controller is fed: the statistically significant part.

An estimate d with one-sigma s is handed to the controller's prediction as

    d_fed = d * d^2 / (d^2 + (k s)^2)        (k = `EkfTuning.disturbance_gate_sigmas`)

a shrinkage toward zero that matters only while the estimate is within a few sigmas of zero:
the first second after the filter starts (the attitude loop's thrust makes the hover thrust
and the wind jump there: docs/estimation.md section 3) and the estimate's own noise around a
zero wind (about 0.5 N against a sigma of about 0.8 N in hover). A force many sigmas from
zero passes nearly whole: the part withheld, d s^2 k^2 / (d^2 + k^2 s^2), is at most k s / 2
(at d = k s) and falls as 1 / d beyond (3.5 N of wind at s = 0.76 N and k = 1: 0.16 N
withheld). The controller's steady offset grows by what is withheld (docs/estimation.md
section 6 has the measured offsets).
A horizontal force (3-D) is gated as a vector, by its length against the mean of its two
variances, so the gate does not depend on the frame's heading. k = 0 feeds the estimate as it
is.
"""

from __future__ import annotations

import math

import numpy as np

from slung_load_model import FloatArray

SQUARE_OVERFLOWS = 1e150  # its square, summed, may pass the float range (1.8e308)


def significance_weight(value_sq: float, variance: float, sigmas: float) -> float:
    """d^2 / (d^2 + k^2 s^2): 1 for k = 0 or s = 0, 0 for d = 0."""
    if sigmas <= 0.0 or not math.isfinite(variance) or variance <= 0.0:
        return 1.0
    if value_sq == math.inf:  # a diverged estimate: passed on as it is (the filter restarts)
        return 1.0
    gate = sigmas * sigmas * variance
    total = value_sq + gate
    return value_sq / total if total > 0.0 else 0.0


def gated_scalar(value: float, sigma: float, sigmas: float) -> float:
    """`value` shrunk by its significance (see the module docstring)."""
    return value * significance_weight(value * value, sigma * sigma, sigmas)


def gated_vector(value: FloatArray, sigma: FloatArray, sigmas: float) -> FloatArray:
    """A force vector shrunk by the significance of its length against its mean variance."""
    v = np.asarray(value, dtype=float)
    s = np.asarray(sigma, dtype=float)
    if s.shape == (2,):  # the 3-D filter's (Fx, Fy), every cycle: the mean in floats
        v0, v1 = v.tolist()
        if abs(v0) > SQUARE_OVERFLOWS or abs(v1) > SQUARE_OVERFLOWS:
            return v  # its length is past the float range: weight 1 (a diverged estimate)
        # (v @ v stays numpy's: its dot may fuse a multiply-add, which plain floats do not)
        s0, s1 = s.tolist()
        return v * significance_weight(float(v @ v), (s0 * s0 + s1 * s1) / 2.0, sigmas)
    with np.errstate(over="ignore"):  # a length past the float range is inf: weight 1
        return v * significance_weight(float(v @ v), float(np.mean(s * s)), sigmas)
