"""The CDR form of sensor_msgs/Image against rclpy's own serialisation (the oracle)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from par4_runtime.image_cdr import STAMP_OFFSET, ImageCdrError, decode_image, encode_image_prefix

serialization = pytest.importorskip("rclpy.serialization")
sensor_msgs = pytest.importorskip("sensor_msgs.msg")

CASES = [  # frame_id, encoding, width, height, bytes per pixel (every string length mod 4)
    ("camera_optical", "mono8", 640, 480, 1),
    ("", "bgr8", 3, 2, 3),
    ("abc", "mono16", 5, 1, 2),
    ("ab", "rgb8", 7, 3, 3),
    ("a", "", 0, 0, 1),
]


def _image(frame_id, encoding, w, h, bpp, rng, sec=-5, nanosec=123_456_789):
    msg = sensor_msgs.Image(height=h, width=w, encoding=encoding, step=w * bpp, is_bigendian=0)
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.data = rng.integers(0, 256, w * bpp * h, dtype=np.uint8).tobytes()
    return msg


@pytest.mark.parametrize("case", CASES)
def test_decode_reads_what_rclpy_writes(case):
    msg = _image(*case, np.random.default_rng(1))
    d = decode_image(serialization.serialize_message(msg))
    assert (d.sec, d.nanosec, d.frame_id, d.height, d.width, d.encoding, d.is_bigendian, d.step) == (
        -5, 123_456_789, msg.header.frame_id, msg.height, msg.width, msg.encoding, 0, msg.step)
    assert d.data.tobytes() == bytes(msg.data)
    assert d.stamp_ns == -5 * 10**9 + 123_456_789


@pytest.mark.parametrize("case", CASES)
def test_prefix_plus_pixels_is_an_image_for_rclpy(case):
    frame_id, encoding, w, h, bpp = case
    pixels = np.random.default_rng(2).integers(0, 256, w * bpp * h, dtype=np.uint8).tobytes()
    buf = bytearray(encode_image_prefix(frame_id, h, w, encoding, w * bpp) + pixels)
    struct.pack_into("<iI", buf, STAMP_OFFSET, 1_797_000_000, 999_999_999)
    msg = serialization.deserialize_message(bytes(buf), sensor_msgs.Image)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_797_000_000, 999_999_999)
    assert (msg.header.frame_id, msg.height, msg.width, msg.encoding, msg.step) == (frame_id, h, w, encoding, w * bpp)
    assert bytes(msg.data) == pixels


def test_big_endian_cdr():
    def s(text: str) -> bytes:
        b = text.encode() + b"\0"
        return struct.pack(">I", len(b)) + b

    body = struct.pack(">iI", 7, 8) + s("cam")  # 8 + 8 bytes: aligned
    body += struct.pack(">II", 1, 2) + s("mono8")  # 8 + 10 bytes
    body += b"\x01"  # is_bigendian, at 34
    body += b"\0" + struct.pack(">I", 2) + struct.pack(">I", 2) + b"\x05\x06"  # align 4: step at 36
    d = decode_image(b"\x00\x00\x00\x00" + body)
    assert (d.sec, d.nanosec, d.frame_id, d.height, d.width, d.encoding, d.is_bigendian, d.step) == (
        7, 8, "cam", 1, 2, "mono8", 1, 2)
    assert d.data.tolist() == [5, 6]


def test_malformed_bytes_raise_a_clear_error():
    good = serialization.serialize_message(_image(*CASES[0], np.random.default_rng(3)))
    with pytest.raises(ImageCdrError, match="encapsulation"):
        decode_image(b"\x01\x02\x00\x00" + good[4:])
    with pytest.raises(ImageCdrError, match="truncated at data"):
        decode_image(good[:-1])
    with pytest.raises(ImageCdrError, match="truncated"):
        decode_image(good[:10])
    bad = bytearray(good)
    bad[16 + 14] = ord("x")  # the NUL ending frame_id "camera_optical" (encapsulation, stamp, length first)
    with pytest.raises(ImageCdrError, match="NUL"):
        decode_image(bytes(bad))
    with pytest.raises(ImageCdrError):
        decode_image(b"")


def test_pixels_are_a_view_not_a_copy():
    buf = bytearray(encode_image_prefix("c", 2, 2, "mono8", 2) + b"\x01\x02\x03\x04")
    d = decode_image(buf)
    buf[-1] = 9
    assert d.data.tolist() == [1, 2, 3, 9]
