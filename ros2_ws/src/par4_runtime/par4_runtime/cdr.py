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

    def aligned_end(self, n: int) -> int:
        """Pad to a multiple of ``n`` and return the position the next value is written at."""
        self._align(n)
        return len(self.buf)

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


def servo_status_cdr(sec: int, nanosec: int, frame_id: str, state: int, reason: str, feature_space: str,
                     edge_error_sq: Sequence[float], edge_used: Sequence[bool], error: Sequence[float],
                     error_norm: float, twist: Sequence[float], joint_velocities: Sequence[float],
                     condition_number: float, gain: float, compute_time: float, reasons: Sequence[int]) -> bytes:
    """CDR bytes of a par4_interfaces/ServoStatus (fields in the message's order; edge_error_sq 8,
    edge_used 8, error 24, twist and joint_velocities 4 values)."""
    w = CdrWriter()
    w.put("iI", sec, nanosec)
    w.string(frame_id)
    w.put("B", state)
    w.string(reason)
    w.string(feature_space)
    w.put("8d", *edge_error_sq)
    w.put("8?", *edge_used)
    w.put("24d", *error)
    w.put("9d", error_norm, *twist, *joint_velocities)
    w.put("3d", condition_number, gain, compute_time)
    w.put("I", len(reasons))
    w.buf += bytes(reasons)
    return w.bytes()


def float64_multiarray_cdr(label: str, data: Sequence[float]) -> bytes:
    """CDR bytes of a std_msgs/Float64MultiArray with one dimension ``label`` (size = stride =
    len(data)), data_offset 0: the servo's command."""
    w = CdrWriter()
    w.put("I", 1)
    w.string(label)
    w.put("II", len(data), len(data))
    w.put("I", 0)
    w.put("I", len(data))
    w.put(f"{len(data)}d", *data)
    return w.bytes()


class TfCdrTemplate:
    """:func:`tf_message_cdr` for a fixed list of (parent, child) frames, written into a copy of
    the message built once (the same bytes): per frame only the stamps and the 7 numbers of each
    transform are packed."""

    def __init__(self, frames: Sequence[tuple[str, str]]) -> None:
        self.frames = tuple(frames)
        w = CdrWriter()
        w.put("I", len(self.frames))
        self._at: list[tuple[int, int]] = []
        for parent, child in self.frames:
            w.put("iI", 0, 0)
            stamp_at = len(w.buf) - 8
            w.string(parent)
            w.string(child)
            w.put("ddd", 0.0, 0.0, 0.0)
            self._at.append((stamp_at, len(w.buf) - 24))
            w.put("dddd", 0.0, 0.0, 0.0, 0.0)  # right after the translation: 8-byte aligned already
        self._template = bytes(w.buf)

    def encode(self, stamp_ns: int, transforms: Sequence[Transform]) -> bytes:
        """The TFMessage of ``transforms`` (their frames those of the template, in order), stamped ``stamp_ns``."""
        if len(transforms) != len(self.frames) or any((t.parent, t.child) != f
                                                      for t, f in zip(transforms, self.frames, strict=True)):
            return tf_message_cdr(stamp_ns, transforms)
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        buf = bytearray(self._template)
        for (stamp_at, value_at), t in zip(self._at, transforms, strict=True):
            _STAMP.pack_into(buf, stamp_at, sec, nsec)
            _SEVEN.pack_into(buf, value_at, *t.translation, *t.rotation)
        return bytes(buf)


_STAMP = struct.Struct("<iI")
_SEVEN = struct.Struct("<7d")


class StampedCdr:
    """A message serialised once (``serialize_message``) whose stamp (a Header first: bytes 4-11)
    and one block of float64 values at a fixed place are patched per publish: camera_info (no
    block), the ground-truth pose (the 7 numbers at its end), a joint state (position and velocity,
    fixed lengths). ``blocks``: (offset, count) of each float64 block."""

    def __init__(self, data: bytes, blocks: Sequence[tuple[int, int]] = ()) -> None:
        self._buf = bytearray(data)
        self._blocks = [(at, struct.Struct(f"<{n}d")) for at, n in blocks]

    def encode(self, stamp_ns: int, *values: Sequence[float]) -> bytes:
        """The bytes stamped ``stamp_ns``, block k set to ``values[k]``."""
        _STAMP.pack_into(self._buf, 4, *divmod(int(stamp_ns), 1_000_000_000))
        for (at, s), v in zip(self._blocks, values, strict=True):
            s.pack_into(self._buf, at, *v)
        return bytes(self._buf)


def float64_block(data: bytes, values: Sequence[float]) -> int:
    """Offset of the float64 values ``values`` (distinct sentinels) in serialised bytes ``data``: where a
    :class:`StampedCdr` block goes. ValueError when they are not there exactly once."""
    pattern = struct.pack(f"<{len(values)}d", *values)
    at = data.find(pattern)
    if at < 0 or data.find(pattern, at + 1) >= 0:
        raise ValueError("float64 block not found exactly once")
    return at
