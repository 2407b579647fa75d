"""Which frames a realtime node behind its input skips as too old (no rclpy).

A node behind the camera answers the newest frame waiting; :class:`AgeGate` also skips one that
is already too old when the node gets to it (a backlog after a host stall, a catch-up burst), so
its answers stay within a bound of the camera. The bound in camera periods is counted from the
age of the freshest frames the node has been getting (the least age over the last ``span``
frames taken: the sensor's exposure-to-publish time and the transport, which no skipping can
shorten), not from the stamp: at a camera period shorter than that floor, a bound of 2 periods
from the stamp would skip every frame. The bound in seconds (the servo's watchdog behind it)
applies as it is; the smaller of the two decides.
"""

from __future__ import annotations

from collections import deque

__all__ = ["AgeGate"]


class AgeGate:
    """``too_old(age, period)``: whether a frame of this age [s] is skipped.

    max_age: the bound in seconds (0: none); max_periods: the bound in camera periods beyond the
    freshest frames' age (0: none); period: the camera period [s] (0 or less: unknown, the bound in
    periods does not apply). Every frame asked about counts towards the floor, skipped or not.
    """

    def __init__(self, max_age: float = 0.0, max_periods: float = 0.0, span: int = 64) -> None:
        self.max_age = float(max_age)
        self.max_periods = float(max_periods)
        self._ages: deque[float] = deque(maxlen=int(span))
        self.limit = 0.0  # the bound that applied to the last frame [s] (0: none)

    @property
    def floor(self) -> float:
        """The least age over the last ``span`` frames asked about [s] (0 before any)."""
        return max(0.0, min(self._ages)) if self._ages else 0.0

    def too_old(self, age: float, period: float) -> bool:
        self._ages.append(age)
        limit = self.max_age if self.max_age > 0.0 else 0.0
        if self.max_periods > 0.0 and period > 0.0:
            by_periods = self.floor + self.max_periods * period
            limit = min(limit, by_periods) if limit > 0.0 else by_periods
        self.limit = limit
        return limit > 0.0 and age > limit
