"""Edge annotations for the bags: ``foxglove_msgs/msg/ImageAnnotations`` as CDR bytes (no rclpy,
no foxglove_msgs install needed).

Foxglove draws this type on an image panel; ``ros2 bag`` and rosbags read it like any ROS type
(the schema record holds its full ``ros2msg`` text). The recorder derives one message per
``leg_edges`` message (topic ``vision/edge_annotations``, same stamp): the valid detected edges as a
green line list and the last desired edges (``servo/desired_edges``) as an orange one, each line
clipped to the image.

The definitions are those of foxglove_msgs 3.4.3 (the Jazzy release of foxglove-sdk's
``ros/src/foxglove_msgs/ros2``), fields only; :data:`TYPE_HASH` is the RIHS01 hash of that type
description, checked in the tests against rosbags' computation from the same text.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from par4_bag.msgdefs import SEPARATOR, MessageDefinition
from par4_runtime.cdr import CdrWriter
from par4_runtime.edges_cdr import EdgesCdrError, leg_edge_lines
from par4_runtime.stamps import stamp_ns

TYPE_NAME = "foxglove_msgs/msg/ImageAnnotations"
_MSGS = {
    "foxglove_msgs/ImageAnnotations": "builtin_interfaces/Time timestamp\nfoxglove_msgs/CircleAnnotation[] circles\n"
    "foxglove_msgs/PointsAnnotation[] points\nfoxglove_msgs/TextAnnotation[] texts\n"
    "foxglove_msgs/KeyValuePair[] metadata",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "foxglove_msgs/CircleAnnotation": "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\n"
    "float64 diameter\nfloat64 thickness\nfoxglove_msgs/Color fill_color\nfoxglove_msgs/Color outline_color\n"
    "foxglove_msgs/KeyValuePair[] metadata",
    "foxglove_msgs/Point2": "float64 x\nfloat64 y",
    "foxglove_msgs/Color": "float64 r\nfloat64 g\nfloat64 b\nfloat64 a",
    "foxglove_msgs/KeyValuePair": "string key\nstring value",
    "foxglove_msgs/PointsAnnotation": "builtin_interfaces/Time timestamp\nuint8 UNKNOWN=0\nuint8 POINTS=1\n"
    "uint8 LINE_LOOP=2\nuint8 LINE_STRIP=3\nuint8 LINE_LIST=4\nuint8 type\nfoxglove_msgs/Point2[] points\n"
    "foxglove_msgs/Color outline_color\nfoxglove_msgs/Color[] outline_colors\nfoxglove_msgs/Color fill_color\n"
    "float64 thickness\nfoxglove_msgs/KeyValuePair[] metadata",
    "foxglove_msgs/TextAnnotation": "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\n"
    "string text\nfloat64 font_size\nfoxglove_msgs/Color text_color\nfoxglove_msgs/Color background_color\n"
    "foxglove_msgs/KeyValuePair[] metadata",
}
TEXT = _MSGS["foxglove_msgs/ImageAnnotations"] + "\n" + "\n".join(
    f"{SEPARATOR}\nMSG: {name}\n{text}" for name, text in _MSGS.items() if name != "foxglove_msgs/ImageAnnotations"
) + "\n"
TYPE_HASH = "RIHS01_bc4e578b1ef80953415d6f966a4cab305c8a44c8b64fc405312b6f06a08fc45e"
LINE_LIST = 4
DETECTED = (0.1, 0.9, 0.2, 1.0)
DESIRED = (1.0, 0.6, 0.1, 1.0)


def definition() -> MessageDefinition:
    return MessageDefinition(TYPE_NAME, "ros2msg", TEXT, TYPE_HASH)


Segment = tuple[tuple[float, float], tuple[float, float]]


def clip_segment(a: float, b: float, c: float, width: float, height: float) -> Segment | None:
    """The ends of the pixel line a u + b v + c = 0 inside the image rectangle [0, width] x
    [0, height], ordered along the line's direction (-b, a), or None when it misses the image. The
    recorder and the live view clip 8 lines a frame: plain float arithmetic, no numpy."""
    pts = []
    if abs(b) > 1e-12:
        v0, v1 = -c / b, -(a * width + c) / b
        if 0.0 <= v0 <= height:
            pts.append((0.0, v0))
        if 0.0 <= v1 <= height:
            pts.append((width, v1))
    if abs(a) > 1e-12:
        u0, u1 = -c / a, -(b * height + c) / a
        if 0.0 <= u0 <= width:
            pts.append((u0, 0.0))
        if 0.0 <= u1 <= width:
            pts.append((u1, height))
    if len(pts) < 2:
        return None
    # the points lie on the line: its farthest two are the extremes along its direction (-b, a)
    s = [a * v - b * u for u, v in pts]
    return pts[s.index(min(s))], pts[s.index(max(s))]


def image_annotations_cdr(stamp_ns: int, lines: Sequence[tuple[np.ndarray, tuple[float, float, float, float]]],
                          width: int, height: int, thickness: float = 2.0) -> bytes:
    """CDR of an ImageAnnotations with one LINE_LIST per (pixel lines (n, 3), rgba) group."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = CdrWriter()
    w.put("iI", sec, nsec)
    w.put("I", 0)  # circles
    groups = []
    for p_lines, color in lines:
        w_, h_ = float(width), float(height)
        ends = [seg for a, b, c in np.asarray(p_lines, dtype=float).reshape(-1, 3).tolist()
                if (seg := clip_segment(a, b, c, w_, h_))]
        if ends:
            groups.append((ends, color))
    w.put("I", len(groups))
    for ends, color in groups:
        w.put("iI", sec, nsec)
        w.put("B", LINE_LIST)
        w.put("I", 2 * len(ends))
        w.put("dd" * 2 * len(ends), *(x for seg in ends for point in seg for x in point))
        w.put("dddd", *color)  # outline_color
        w.put("I", 0)  # outline_colors
        w.put("dddd", 0.0, 0.0, 0.0, 0.0)  # fill_color
        w.put("d", thickness)
        w.put("I", 0)  # metadata
    w.put("I", 0)  # texts
    w.put("I", 0)  # metadata
    return w.bytes()


def camera_info_size(data: bytes) -> tuple[int, int]:
    """(height, width) of a sensor_msgs/CameraInfo from its CDR bytes: the two uint32 after the
    header (stamp, frame_id), read in place; rclpy's decoding of the whole message (its D, K, R, P)
    for these two would cost the recorder as much as the rest of a frame's annotation."""
    if len(data) >= 16 and data[:2] == b"\x00\x01":
        (length,) = struct.unpack_from("<I", data, 12)
        at = 16 + length
        at += -(at - 4) % 4
        if at + 8 <= len(data):
            height, width = struct.unpack_from("<II", data, at)
            return int(height), int(width)
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo

    info = deserialize_message(data, CameraInfo)
    return int(info.height), int(info.width)


class EdgeAnnotator:
    """The recorder's derivation: a ``leg_edges`` message (CDR) -> its ImageAnnotations (CDR), with
    the last ``servo/desired_edges`` and the image size of the last ``camera_info``."""

    def __init__(self, width: int = 640, height: int = 480) -> None:
        self.width, self.height = width, height
        self.desired = np.zeros((0, 3))

    @staticmethod
    def _lines(data: bytes) -> tuple[int, np.ndarray]:
        """(stamp [ns], valid edges' pixel lines (n, 3)) of a LegEdges: read from the bytes when it is
        the vision's 8 edges leg-major (:func:`par4_runtime.edges_cdr.leg_edge_lines`), else decoded."""
        try:
            sec, nanosec, lines = leg_edge_lines(data)
            return sec * 1_000_000_000 + nanosec, np.array(lines, dtype=float).reshape(-1, 3)
        except EdgesCdrError:
            pass
        from rclpy.serialization import deserialize_message

        from par4_interfaces.msg import LegEdges

        msg = deserialize_message(data, LegEdges)
        lines = np.array([e.normal_pixel for e in msg.edges if e.valid], dtype=float).reshape(-1, 3)
        return stamp_ns(msg.header.stamp), lines

    def __call__(self, topic: str, data: bytes) -> list[tuple[str, MessageDefinition, bytes]]:
        """What the recorder writes after a message of ``topic`` (same log time)."""
        from par4_description import names

        if topic.endswith("/" + names.CAMERA_INFO):
            height, width = camera_info_size(data)
            self.width, self.height = width or self.width, height or self.height
        elif topic.endswith("/" + names.SERVO_DESIRED_EDGES):
            self.desired = self._lines(data)[1]
        elif topic.endswith("/" + names.LEG_EDGES):
            stamp, detected = self._lines(data)
            out = image_annotations_cdr(stamp, [(self.desired, DESIRED), (detected, DETECTED)], self.width, self.height)
            return [(topic[: -len(names.LEG_EDGES)] + names.EDGE_ANNOTATIONS, definition(), out)]
        return []
