"""Stamps in integer nanoseconds, and the "closest stamp not after" pairing every node uses (no rclpy).

A builtin_interfaces/Time (or anything with ``sec`` and ``nanosec``) is one integer of ns here, so
comparisons are exact. The vision pairs an image, the servo its edges, the re-processing a bag's
messages with the joint state whose stamp is the closest not after theirs (docs/architecture.md,
"Stamp rules"): :class:`StampedBuffer`.
"""

from __future__ import annotations

import bisect
from typing import Any

__all__ = ["NS_PER_S", "StampedBuffer", "set_stamp", "stamp_ns"]

NS_PER_S = 1_000_000_000


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def set_stamp(stamp: Any, ns: int) -> Any:
    """Write integer nanoseconds into a builtin_interfaces/Time (returned, for chaining)."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp


class StampedBuffer:
    """(stamp [ns], value) pairs kept sorted by stamp; :meth:`at_or_before` gives the closest not after
    a stamp. Messages may arrive out of order (several publishers, replays); a second value of the
    same stamp replaces the first. ``capacity`` None keeps everything (a whole bag), else the
    smallest stamps go first."""

    def __init__(self, capacity: int | None = 200) -> None:
        self.capacity = None if capacity is None else int(capacity)
        self._stamps: list[int] = []
        self._values: list[Any] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, value: Any) -> None:
        i = bisect.bisect_right(self._stamps, stamp_ns)
        if i > 0 and self._stamps[i - 1] == stamp_ns:  # same stamp: the newer message wins
            self._values[i - 1] = value
            return
        self._stamps.insert(i, stamp_ns)
        self._values.insert(i, value)
        if self.capacity is not None and len(self._stamps) > self.capacity:
            del self._stamps[0], self._values[0]

    def newest_stamp(self) -> int:
        """The largest stamp held (IndexError when empty)."""
        return self._stamps[-1]

    def at_or_before(self, stamp_ns: int) -> tuple[int, Any] | None:
        """(stamp, value) of the largest stamp <= ``stamp_ns``, or None."""
        i = bisect.bisect_right(self._stamps, stamp_ns)
        if i == 0:
            return None
        return self._stamps[i - 1], self._values[i - 1]
