"""The CDR the live view reads and writes itself (no rclpy): a par4_interfaces/ServoStatus read
into the few fields the view shows, and a sensor_msgs/Image written smaller.

rclpy's deserialisation of a ServoStatus costs about 60 us on the project's machine, and a
message object's fields as many again; :func:`servo_status_fields` reads the same values from
the bytes with a handful of ``struct`` calls. Layout: XCDR1 as rmw writes it, every field
aligned on its size from the end of the 4-byte encapsulation header (as in
:mod:`par4_runtime.image_cdr` and :mod:`par4_runtime.cdr`); checked against
``rclpy.serialization.serialize_message`` in the tests.
"""

from __future__ import annotations

import struct

import numpy as np

from par4_runtime.edges_cdr import leg_edge_lines
from par4_runtime.image_cdr import STAMP_OFFSET, CdrImage, encode_image_prefix

__all__ = ["ServoCdrError", "servo_status_fields", "scaled_image_cdr", "leg_edge_lines", "BYTES_PER_PIXEL"]

# bytes per pixel of the sensor_msgs/image_encodings the view can downscale
BYTES_PER_PIXEL = {"mono8": 1, "8UC1": 1, "mono16": 2, "16UC1": 2, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}
_FIXED = struct.Struct("<8d8B24d9d")  # edge_error_sq, edge_used, error, error_norm, twist, joint_velocities


class ServoCdrError(ValueError):
    """The bytes are not a little-endian CDR par4_interfaces/ServoStatus."""


def servo_status_fields(data: bytes) -> tuple[int, int, int, str, float, tuple[float, ...], tuple[float, ...]]:
    """CDR bytes of a ServoStatus -> (sec, nanosec, state, reason, error_norm, twist[4],
    joint_velocities[4]); ServoCdrError for short or malformed bytes."""
    n = len(data)
    if n < 16 or data[0] != 0 or data[1] != 1:  # what rmw writes on every platform ROS 2 runs on
        raise ServoCdrError("not little-endian CDR")
    e = "<"
    sec, nanosec, length = struct.unpack_from(e + "iII", data, 4)
    pos = 16 + length  # frame_id's bytes
    if pos + 1 > n:
        raise ServoCdrError("truncated at header.frame_id")
    state = data[pos]
    pos += 1
    reason = ""
    for what in ("reason", "feature_space"):
        pos += -(pos - 4) % 4
        if pos + 4 > n:
            raise ServoCdrError(f"truncated at {what}")
        (length,) = struct.unpack_from(e + "I", data, pos)
        pos += 4
        if pos + length > n:
            raise ServoCdrError(f"truncated at {what}")
        if what == "reason" and length > 1:
            reason = bytes(data[pos:pos + length - 1]).decode("utf-8", errors="replace")
        pos += length
    pos += -(pos - 4) % 8
    if pos + _FIXED.size + 28 > n:  # then condition_number, gain, compute_time, the reasons' count
        raise ServoCdrError(f"truncated ServoStatus ({n} bytes)")
    # edge_used's 8 bytes end on an 8-byte boundary: error follows with no padding
    v = struct.unpack_from(e + _FIXED.format[1:], data, pos)
    return sec, nanosec, state, reason, v[40], v[41:45], v[45:49]


def scaled_image_cdr(img: CdrImage, scale: int) -> bytes:
    """A little-endian CDR sensor_msgs/Image of ``img`` with each side divided by ``scale``
    (every ``scale``-th row and column; :data:`BYTES_PER_PIXEL` encodings), same stamp and frame."""
    bpp = BYTES_PER_PIXEL.get(img.encoding)
    if bpp is None:
        raise ValueError(f"cannot downscale an image of encoding {img.encoding!r}")
    if img.step < img.width * bpp or img.data.size < img.step * img.height:
        raise ValueError(f"{img.width}x{img.height} {img.encoding} image with step {img.step} "
                         f"and {img.data.size} bytes")
    rows = img.data[:img.step * img.height].reshape(img.height, img.step)[::scale, :img.width * bpp]
    small = np.ascontiguousarray(rows.reshape(rows.shape[0], img.width, bpp)[:, ::scale])
    h, w = small.shape[:2]
    prefix = bytearray(encode_image_prefix(img.frame_id, h, w, img.encoding, w * bpp, img.is_bigendian))
    struct.pack_into("<iI", prefix, STAMP_OFFSET, img.sec, img.nanosec)
    return bytes(prefix) + small.tobytes()
