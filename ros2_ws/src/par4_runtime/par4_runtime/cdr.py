"""A little-endian CDR (XCDR1) writer, for messages the nodes publish as bytes (no rclpy), and
tf2_msgs/TFMessage written with it.

Alignment is relative to the end of the 4-byte encapsulation header, as rmw's serialisation does;
the tests compare each user's bytes with rclpy's ``serialize_message`` or rosbags'.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from par4_description.tf import Transform


class CdrWriter:
    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def _align(self, n: int) -> None:
        self.buf += b"\x00" * ((-(len(self.buf) - 4)) % n)

    def put(self, fmt: str, *values: float | int) -> None:
        """Values of one struct format made of one type (``"dd"``, ``"iI"``: aligned on the last)."""
        self._align(struct.calcsize(fmt[-1]))
        self.buf += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.put("I", len(data))
        self.buf += data

    def bytes(self) -> bytes:
        return bytes(self.buf)


def tf_message_cdr(stamp_ns: int, transforms: Sequence[Transform]) -> bytes:
    """CDR bytes of a tf2_msgs/TFMessage, every transform stamped ``stamp_ns`` (rclpy's
    serialisation costs ~0.3 ms for 5 transforms; this a few tens of us)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = CdrWriter()
    w.put("I", len(transforms))
    for t in transforms:
        w.put("iI", sec, nsec)
        w.string(t.parent)
        w.string(t.child)
        w.put("ddd", *t.translation)
        w.put("dddd", *t.rotation)
    return w.bytes()
