"""Exception root of `plant_sim`: everything it raises on purpose derives from `PlantError`."""


class PlantError(Exception):
    """Base class of the errors raised by the plant simulator."""


class PlantConfigError(PlantError, ValueError):
    """A simulator option or parameter value is not usable (says which and why)."""


class PhysicsError(PlantError):
    """The physics cannot go on: a non-finite command, or the state diverged."""
