"""Which camera frames a realtime sim renders when rendering costs more than the camera period (no rclpy).

A hardware camera exposes every frame whatever the host does; the simulator has to render each one,
and at a camera rate whose period is shorter than its own render time it falls steadily behind its
schedule (frames hundreds of ms late, of no use to a controller) until the catch-up limit throws
half a second away at once. :class:`FramePacer` keeps it on schedule instead: from the measured
CPU time a frame takes to render and publish (exponential average) it renders one frame in ``k`` on the camera's grid,
``k`` the least that leaves ``budget`` of the period per rendered frame, and the others are skipped
and counted. A sim whose frames fit (``k`` 1) is unchanged: after a host stall it still delivers
every frame due, in order (the catch-up of a camera's frame buffer).
"""

from __future__ import annotations

import math

__all__ = ["FramePacer"]


class FramePacer:
    """period [s]; budget (0, 1]: share of the camera period a rendered frame may take; smoothing
    (0, 1]: weight of a new cost in the average."""

    def __init__(self, period: float, budget: float = 0.8, smoothing: float = 0.05) -> None:
        if not (period > 0.0 and 0.0 < budget <= 1.0 and 0.0 < smoothing <= 1.0):
            raise ValueError(f"FramePacer: period {period!r} > 0, budget {budget!r} and smoothing {smoothing!r} "
                             "in (0, 1]")
        self.period, self.budget, self.smoothing = float(period), float(budget), float(smoothing)
        self.cost: float | None = None  # average CPU time a rendered frame takes [s]

    @property
    def every(self) -> int:
        """Render one frame in this many (1: every frame)."""
        if self.cost is None or self.cost <= self.budget * self.period:
            return 1
        return math.ceil(self.cost / (self.budget * self.period))

    def keep(self, index: int) -> bool:
        """Whether frame ``index`` of the camera's grid (counted from its start) is rendered."""
        return index % self.every == 0

    def record(self, cost: float) -> None:
        """The CPU time a rendered frame took [s]."""
        if math.isfinite(cost) and cost >= 0.0:
            self.cost = cost if self.cost is None else self.cost + self.smoothing * (cost - self.cost)
