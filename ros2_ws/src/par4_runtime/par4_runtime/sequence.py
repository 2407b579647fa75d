"""Messages lost between a publisher and a subscription, from the publisher's sequence numbers.

DDS numbers each sample a writer sends (rmw's ``publication_sequence_number`` in the message info);
a hole seen by a reliable reader is a sample the middleware never delivered to it, e.g. its
history (``KEEP_LAST`` depth) overwritten before the node took it. No rclpy import.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


class SequenceGaps:
    """Counts holes in the sequence numbers of one publisher (``publishers`` > 1: not counted, as
    the numbers of several writers interleave)."""

    __slots__ = ("lost", "last", "publishers")

    def __init__(self) -> None:
        self.lost = 0
        self.last: int | None = None
        self.publishers = 1

    def update(self, seq: int | None) -> int:
        """Take the sequence number of a received message; -> messages lost just before it."""
        if seq is None:
            return 0
        last, self.last = self.last, seq
        if last is None or self.publishers != 1 or seq <= last + 1:
            return 0  # first, several writers, or a writer restarted (its numbers start again)
        gap = seq - last - 1
        self.lost += gap
        return gap

    def update_info(self, info: Mapping[str, Any] | None) -> int:
        """:meth:`update` from rclpy's message info dict (None or no number: nothing counted)."""
        return self.update(info.get("publication_sequence_number") if info else None)
