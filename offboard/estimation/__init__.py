"""State estimation without a payload sensor (docs/estimation.md): pure, like the controllers.

est = PlanarEkf(params)  # the planar EKF (exact model + wind + hover thrust)
e = est.update(t_s, Measurement(...), CommandInput(...))
controller.step(t_s, e.x, ref, theta_rad=..., disturbance=e.disturbance)
"""

from __future__ import annotations

from .contract import CommandInput, Estimate, Estimator, Measurement
from .planar import PlanarEkf
from .spatial import SpatialEkf
from .tuning import EkfTuning, spatial_tuning

__all__ = [
    "CommandInput",
    "EkfTuning",
    "Estimate",
    "Estimator",
    "Measurement",
    "PlanarEkf",
    "SpatialEkf",
    "spatial_tuning",
]
