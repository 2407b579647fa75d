"""Message conversions of the vision node (ROS message types only, no rclpy): checked, never raising.

Each ``*_from_msg`` returns ``(value, "")`` or ``(None, reason)`` with a one-line reason for the log.
"""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from par4_interfaces.msg import LegEdge, LegEdges
from par4_runtime.edges_cdr import encode_leg_edges
from par4_runtime.image_cdr import decode_image

from .edges import EdgeSet, EdgeStatus

__all__ = [
    "SUPPORTED_ENCODINGS",
    "CdrImageMsg",
    "image_msg_from_cdr",
    "image_from_msg",
    "camera_from_msg",
    "distortion_from_msg",
    "edges_to_msg",
    "edges_to_cdr",
    "bgr8_msg",
]

SUPPORTED_ENCODINGS = ("mono8", "8UC1", "mono16", "16UC1", "bgr8", "rgb8")


@dataclass(frozen=True)
class CdrImageMsg:
    """An Image read from its CDR bytes: the fields of sensor_msgs/Image, ``data`` a view of the bytes."""

    header: Header
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: np.ndarray


def image_msg_from_cdr(data: bytes) -> CdrImageMsg:
    """CDR bytes of a sensor_msgs/Image -> :class:`CdrImageMsg` (no pixel copy); ImageCdrError."""
    d = decode_image(data)
    header = Header(frame_id=d.frame_id)
    header.stamp.sec, header.stamp.nanosec = d.sec, d.nanosec
    return CdrImageMsg(header, d.height, d.width, d.encoding, d.is_bigendian, d.step, d.data)


def image_from_msg(msg: Image | CdrImageMsg) -> tuple[np.ndarray | None, str]:
    """sensor_msgs/Image -> (H, W) grey array (uint8, or uint16 for 16-bit) or (None, reason).

    Accepts mono8/8UC1, mono16/16UC1 and bgr8/rgb8 (converted to grey); checks step and data size.
    """
    enc = msg.encoding
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if enc not in SUPPORTED_ENCODINGS:
        return None, f"unsupported image encoding '{enc}' (expected one of {', '.join(SUPPORTED_ENCODINGS)})"
    if h <= 0 or w <= 0:
        return None, f"empty image ({w} x {h})"
    channels = 3 if enc in ("bgr8", "rgb8") else 1
    depth = 2 if enc in ("mono16", "16UC1") else 1
    row = w * channels * depth
    if step < row:
        return None, f"image step {step} is smaller than a row ({row} bytes for {w} px {enc})"
    data = msg.data
    n = len(data)
    if n < step * h:
        return None, f"image data has {n} bytes, expected {step * h} ({h} rows of {step})"
    buf = np.frombuffer(data, dtype=np.uint8, count=step * h).reshape(h, step)[:, :row]
    if depth == 2:
        dt = np.dtype(">u2" if msg.is_bigendian else "<u2")
        return np.ascontiguousarray(buf).view(dt).reshape(h, w).astype(np.uint16), ""
    if channels == 3:
        rgb = buf.reshape(h, w, 3).astype(np.float32)
        r, g, b = (rgb[..., 0], rgb[..., 1], rgb[..., 2]) if enc == "rgb8" else (rgb[..., 2], rgb[..., 1], rgb[..., 0])
        return np.clip(np.rint(0.299 * r + 0.587 * g + 0.114 * b), 0, 255).astype(np.uint8), ""
    return buf if step == row else np.ascontiguousarray(buf), ""


def camera_from_msg(msg: CameraInfo) -> tuple[tuple[np.ndarray, int, int] | None, str]:
    """sensor_msgs/CameraInfo -> ((K (3, 3), width, height), "") or (None, reason)."""
    k = np.asarray(msg.k, dtype=float)
    if k.size != 9 or not np.all(np.isfinite(k)):
        return None, "camera_info: K is not 9 finite numbers"
    K = k.reshape(3, 3)
    if not (K[0, 0] > 0.0 and K[1, 1] > 0.0 and K[2, 2] != 0.0):
        return None, f"camera_info: K has no positive focal lengths ({K.ravel().tolist()})"
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        return None, f"camera_info: empty image size {msg.width} x {msg.height}"
    return (K / K[2, 2], int(msg.width), int(msg.height)), ""


def distortion_from_msg(msg: CameraInfo) -> tuple[np.ndarray | None, str]:
    """The lens distortion of a CameraInfo: -> (D (5,) plumb_bob k1 k2 p1 p2 k3, "") -- zeros when D
    is empty or all zero, whatever the model name -- or (None, reason) for another model or bad values."""
    d = np.asarray(msg.d, dtype=float).reshape(-1)
    if d.size == 0 or (np.all(np.isfinite(d)) and not np.any(d)):
        return np.zeros(5), ""
    model = str(msg.distortion_model)
    if model != "plumb_bob":
        return None, f"camera_info: distortion model {model!r} is not handled (plumb_bob only)"
    if d.size != 5 or not np.all(np.isfinite(d)):
        return None, f"camera_info: plumb_bob D must be 5 finite numbers, got {d.tolist()}"
    return d, ""


_LEGS = (1, 1, 2, 2, 3, 3, 4, 4)
_EDGE_NUMBERS = (1, 2, 1, 2, 1, 2, 1, 2)


def _sanitised(edges: EdgeSet) -> tuple[np.ndarray, np.ndarray, list[float], list[int], list[bool], list[int]]:
    """(normal_pixel, normal_camera (8, 3) float64, residual, num_samples, valid, status) as published:
    an edge whose normals or residual are not finite is invalid with status BAD_IMAGE (as
    EdgeSet.sanitised), invalid normals are zero, a non-finite residual is 0."""
    npx = np.asarray(edges.normal_pixel, dtype=np.float64).reshape(8, 3)
    ncm = np.asarray(edges.normal_camera, dtype=np.float64).reshape(8, 3)
    res = np.asarray(edges.residual, dtype=np.float64).reshape(8)
    fin = np.isfinite(np.concatenate((npx, ncm, res[:, None]), axis=1))
    valid = np.asarray(edges.valid, dtype=bool).reshape(8) & fin.all(axis=1)
    zero = ~valid[:, None]
    npx = np.where(zero, 0.0, npx)
    ncm = np.where(zero, 0.0, ncm)
    r = np.where(fin[:, 6], res, 0.0).tolist()
    ns = np.maximum(np.asarray(edges.num_samples, dtype=np.int64).reshape(8), 0).tolist()
    claimed = np.asarray(edges.valid, dtype=bool).reshape(8)
    status = np.where(claimed & ~valid, int(EdgeStatus.BAD_IMAGE), np.asarray(edges.status).reshape(8))
    return npx, ncm, r, ns, valid.tolist(), status.tolist()


def edges_to_msg(edges: EdgeSet, header) -> LegEdges:
    """EdgeSet -> LegEdges with ``header``, 8 entries leg-major; invalid edges zero; never a NaN.

    An edge whose normals or residual are not finite is published invalid (as EdgeSet.sanitised);
    the normals are handed to the message as float64 rows (no per-element conversion).
    """
    npx, ncm, r, ns, ok, status = _sanitised(edges)
    return LegEdges(
        header=header,
        edges=[
            LegEdge(
                leg=_LEGS[k],
                edge=_EDGE_NUMBERS[k],
                normal_pixel=npx[k],
                normal_camera=ncm[k],
                residual=r[k],
                num_samples=ns[k],
                valid=ok[k],
                status=status[k],
            )
            for k in range(8)
        ],
    )


def edges_to_cdr(edges: EdgeSet, header) -> bytes:
    """The CDR bytes of ``edges_to_msg(edges, header)`` (:mod:`par4_runtime.edges_cdr`), for
    ``Publisher.publish``: the same message at a fifth of the cost."""
    npx, ncm, r, ns, ok, status = _sanitised(edges)
    return encode_leg_edges(int(header.stamp.sec), int(header.stamp.nanosec), header.frame_id, npx, ncm, r, ns, ok,
                            status)


def bgr8_msg(image: np.ndarray, header) -> Image:
    """(H, W, 3) uint8 BGR array -> sensor_msgs/Image bgr8 with ``header``."""
    h, w = image.shape[:2]
    msg = Image(height=h, width=w, encoding="bgr8", is_bigendian=0, step=3 * w)
    msg.header = header
    msg.data = array.array("B", np.ascontiguousarray(image, dtype=np.uint8).tobytes())
    return msg
