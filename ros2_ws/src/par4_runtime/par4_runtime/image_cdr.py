"""sensor_msgs/Image in its CDR form: read and write the bytes DDS carries, with no ROS import.

rclpy's conversion of an Image between Python and C costs 0.1-0.4 ms per 640 x 480 frame on the
project's machine, more than the edge extraction: the sim publishes these bytes
(``Publisher.publish(bytes)``) and the vision subscribes raw and reads the pixels in place.

Layout (OMG CDR, XCDR1 as ROS 2's rmw implementations write it): a 4-byte encapsulation header
(``00 01`` little-endian, ``00 00`` big-endian, two option bytes), then, aligned on the field's
size from the end of that header: ``header.stamp.sec`` int32, ``header.stamp.nanosec`` uint32,
``header.frame_id`` string (uint32 length with the terminating NUL, the bytes, the NUL),
``height`` uint32, ``width`` uint32, ``encoding`` string, ``is_bigendian`` uint8, ``step`` uint32,
``data`` (uint32 count, the bytes). Checked against ``rclpy.serialization`` in the tests.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from .stamps import stamp_ns

__all__ = ["CdrImage", "ImageCdrError", "decode_image", "encode_image_prefix", "STAMP_OFFSET"]

STAMP_OFFSET = 4  # bytes: header.stamp (sec, nanosec) right after the encapsulation header


class ImageCdrError(ValueError):
    """The bytes are not a CDR sensor_msgs/Image."""


@dataclass(frozen=True)
class CdrImage:
    """The fields of a sensor_msgs/Image read from its CDR bytes; ``data`` is a view of them."""

    sec: int
    nanosec: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: np.ndarray  # uint8, read-only view into the message bytes

    @property
    def stamp_ns(self) -> int:
        return stamp_ns(self)


class _Reader:
    def __init__(self, buf: memoryview, little: bool) -> None:
        self.buf, self.pos, self.end = buf, 4, len(buf)
        self.e = "<" if little else ">"

    def _take(self, n: int, what: str) -> int:
        start = self.pos
        if start + n > self.end:
            raise ImageCdrError(f"truncated at {what} (needs {n} bytes at {start}, message has {self.end})")
        self.pos = start + n
        return start

    def u32(self, what: str, fmt: str = "I") -> int:
        self.pos += -(self.pos - 4) % 4
        return struct.unpack_from(self.e + fmt, self.buf, self._take(4, what))[0]

    def u8(self, what: str) -> int:
        return self.buf[self._take(1, what)]

    def string(self, what: str) -> str:
        n = self.u32(what + " length")
        if n == 0:  # some writers send an empty string as length 0
            return ""
        start = self._take(n, what)
        raw = bytes(self.buf[start:start + n])
        if raw[-1] != 0:
            raise ImageCdrError(f"{what} is not NUL-terminated")
        try:
            return raw[:-1].decode()
        except UnicodeDecodeError:
            raise ImageCdrError(f"{what} is not UTF-8") from None


def decode_image(data: bytes | bytearray | memoryview) -> CdrImage:
    """CDR bytes of a sensor_msgs/Image -> :class:`CdrImage` (pixels not copied); ImageCdrError."""
    buf = memoryview(data).cast("B")
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise ImageCdrError("no CDR encapsulation header (expected 00 00 or 00 01)")
    r = _Reader(buf, little=buf[1] == 1)
    sec = r.u32("header.stamp.sec", "i")
    nanosec = r.u32("header.stamp.nanosec")
    frame_id = r.string("header.frame_id")
    height = r.u32("height")
    width = r.u32("width")
    encoding = r.string("encoding")
    is_bigendian = r.u8("is_bigendian")
    step = r.u32("step")
    n = r.u32("data length")
    start = r._take(n, "data")
    pixels = np.frombuffer(buf, dtype=np.uint8, count=n, offset=start)
    return CdrImage(sec, nanosec, frame_id, height, width, encoding, is_bigendian, step, pixels)


def encode_image_prefix(frame_id: str, height: int, width: int, encoding: str, step: int,
                        is_bigendian: int = 0) -> bytes:
    """Everything of a little-endian CDR Image before its pixel bytes, the stamp zero.

    The message is ``prefix + pixels`` (``step * height`` bytes); the stamp is two little-endian
    int32/uint32 at :data:`STAMP_OFFSET`.
    """
    out = bytearray(b"\x00\x01\x00\x00")

    def align4() -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % 4))

    def string(s: str) -> None:
        b = s.encode() + b"\x00"
        align4()
        out.extend(struct.pack("<I", len(b)) + b)

    out.extend(struct.pack("<iI", 0, 0))
    string(frame_id)
    align4()
    out.extend(struct.pack("<II", height, width))
    string(encoding)
    out.append(1 if is_bigendian else 0)
    align4()
    out.extend(struct.pack("<I", step))
    out.extend(struct.pack("<I", step * height))
    return bytes(out)
