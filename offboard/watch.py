"""Whether the vehicle is still under offboard control, from the heartbeats after the switch.

Control begins when the autopilot acknowledges the switch (`Engagement`); only heartbeats
received after that ACK count (the client numbers acks, heartbeats and bundles in receive
order). PX4 sends its heartbeat at 1 Hz, so the first may come up to a second later.

- a heartbeat showing the vehicle armed in the offboard mode confirms control;
- one showing another mode, or disarmed, means the vehicle left offboard control;
- before the first confirmation, a heartbeat that still shows the mode from before the
  switch is not conclusive: PX4 acknowledges a mode command before it publishes the new
  vehicle status, so one heartbeat sent in between can show the old mode;
- no confirming heartbeat within `confirm_timeout_s` of the ACK also means control is lost.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from mavlink_bridge.vehicle_client import Engagement, VehicleClient

CONFIRM_TIMEOUT_S = 3.0


class OffboardWatch:
    def __init__(
        self,
        client: VehicleClient,
        engagement: Engagement,
        *,
        confirm_timeout_s: float = CONFIRM_TIMEOUT_S,
        wall_clock_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.client = client
        self.engagement = engagement
        self.confirm_timeout_s = confirm_timeout_s
        self._now = wall_clock_s
        self._seen_seq = engagement.ack_seq
        self.confirmed = False

    def check(self) -> str:
        """Why the vehicle is no longer under offboard control; "" while it is."""
        eng = self.engagement
        for seq, hb in self.client.heartbeats_after(self._seen_seq):
            self._seen_seq = seq
            if self.client.shows_engaged(hb):
                self.confirmed = True
            elif self.confirmed or hb.custom_mode_value != eng.mode_before:
                return f"the vehicle left offboard control (now {self.client.describe(hb)})"
        waited = self._now() - eng.wall_s
        if not self.confirmed and waited > self.confirm_timeout_s:
            return (
                f"the vehicle left offboard control: no heartbeat showed {eng.target}, armed "
                f"within {self.confirm_timeout_s:g} s of the acknowledged switch (now "
                f"{self.client.mode}{'' if self.client.armed else ', disarmed'})"
            )
        return ""
