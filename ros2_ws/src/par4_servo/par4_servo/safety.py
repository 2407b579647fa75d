"""Safety filters on the joint-velocity command (moveit_servo style), pure functions.

Every filter returns a *scale* in [0, 1] applied to all four joints at once, so the direction of
qdot (hence of the twist V = D qdot) is kept; 0 means halt.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ramp_scale", "saturation_scale", "joint_limit_scale", "Watchdog"]


def ramp_scale(value: float, slowdown: float, halt: float) -> float:
    """1 before ``slowdown``, 0 at and beyond ``halt``, linear in between.

    Works both ways: ``halt > slowdown`` (cond(N): larger is worse) or ``halt < slowdown``
    (|y_p . u|: smaller is worse). A NaN value gives 0.
    """
    if not math.isfinite(value):
        return 0.0
    if halt > slowdown:
        if value <= slowdown:
            return 1.0
        if value >= halt:
            return 0.0
        return (halt - value) / (halt - slowdown)
    if value >= slowdown:
        return 1.0
    if value <= halt:
        return 0.0
    return (value - halt) / (slowdown - halt)


def saturation_scale(qdot: np.ndarray, max_velocity: float) -> float:
    """Scale so that max |qdot_i| <= max_velocity (1 if already below)."""
    peak = max(abs(v) for v in qdot.tolist())
    return 1.0 if peak <= max_velocity else max_velocity / peak


def joint_limit_scale(q: np.ndarray, qdot: np.ndarray, limits, horizon: float) -> float:
    """Scale so that no joint moving towards a limit reaches it within ``horizon`` seconds.

    limits: (min, max) [rad], the same for every joint.
    For qdot_i > 0 the bound is (q_max - q_i) / horizon, for qdot_i < 0 it is (q_i - q_min) / horizon;
    a joint at or past a limit and commanded further out gives 0 (halt). A joint outside its range
    may always move back in. Applied every cycle, the approach to a limit is at most exponential
    with time constant ``horizon``, so a command held for less than ``horizon`` never passes it.
    """
    lo, hi = float(limits[0]), float(limits[1])
    scale = 1.0
    for qi, vi in zip(q.tolist(), qdot.tolist(), strict=True):
        if vi > 0.0:
            room = hi - qi
        elif vi < 0.0:
            room = qi - lo
        else:
            continue
        if room <= 0.0:
            return 0.0
        scale = min(scale, room / (horizon * abs(vi)))
    return scale


class Watchdog:
    """Staleness of the inputs, from receive times on a steady clock [ns] and from the edges' stamps.

    ``stale`` is true when an input was received once and nothing newer came for ``timeout`` minus
    ``margin`` (the margin is the watchdog timer's period, so the zero goes out within ``timeout``).
    The edges are also stale when, given ``clock_ns`` (now on the clock their stamps are on), the
    newest stamp received is older than that: the zero then goes out within ``timeout`` of the last
    frame's stamp (the time its image was taken), not of its late arrival.
    Inputs never received are not stale (the servo is then idle, waiting).
    """

    def __init__(self, timeout: float, margin: float = 0.0) -> None:
        if not timeout > 0.0 or not 0.0 <= margin < timeout:
            raise ValueError(f"watchdog: need timeout > 0 and 0 <= margin < timeout, got {timeout}, {margin}")
        self.limit_ns = int((timeout - margin) * 1e9)
        self.last_edges_ns: int | None = None
        self.last_joints_ns: int | None = None
        self.newest_edges_stamp_ns: int | None = None

    def edges_received(self, now_ns: int, stamp_ns: int | None = None) -> None:
        self.last_edges_ns = now_ns
        if stamp_ns is not None and (self.newest_edges_stamp_ns is None or stamp_ns > self.newest_edges_stamp_ns):
            self.newest_edges_stamp_ns = stamp_ns

    def joints_received(self, now_ns: int) -> None:
        self.last_joints_ns = now_ns

    def edges_stale(self, now_ns: int, clock_ns: int | None = None) -> bool:
        if self.last_edges_ns is None:
            return False
        if now_ns - self.last_edges_ns > self.limit_ns:
            return True
        stamp = self.newest_edges_stamp_ns
        return clock_ns is not None and stamp is not None and clock_ns - stamp > self.limit_ns

    def joints_stale(self, now_ns: int) -> bool:
        return self.last_joints_ns is not None and now_ns - self.last_joints_ns > self.limit_ns
