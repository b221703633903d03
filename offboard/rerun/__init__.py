"""Re-run a controller on a flight log (`slung-rerun`, `python -m offboard.rerun`)."""

from .compare import RerunResult, rerun

__all__ = ["RerunResult", "rerun"]
