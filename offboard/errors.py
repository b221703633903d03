"""Exception root of `offboard`: everything it raises on purpose derives from `OffboardError`."""


class OffboardError(Exception):
    """Base class of the errors raised by the offboard process and its controllers."""


class ConfigurationError(OffboardError, ValueError):
    """An option, mission or controller configuration is not usable (says which and why)."""
