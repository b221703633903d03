"""The one place that selects MAVLink 2 and the dialect.

pymavlink reads the MAVLINK20 environment variable when `mavutil` is first imported, so it is
set here, before that import, and every module of the bridge takes `mavlink` and `mavutil`
from this module instead of importing pymavlink itself.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # must precede the first import of mavutil

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

__all__ = ["mavlink", "mavutil"]
