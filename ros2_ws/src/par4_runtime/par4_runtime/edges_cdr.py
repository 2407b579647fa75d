"""par4_interfaces/LegEdges in its CDR form, written without rclpy's message classes (no ROS import).

Building 8 ``LegEdge`` objects and converting them for ``Publisher.publish`` cost about 0.1 ms per
frame on the project's machine; :func:`encode_leg_edges` packs the same bytes in about 0.02 ms, and
the vision publishes them (``Publisher.publish(bytes)``). Checked byte for byte against
``rclpy.serialization.serialize_message`` in the tests.

Layout (XCDR1, little-endian, aligned from the end of the 4-byte encapsulation header, as in
:mod:`par4_runtime.image_cdr`): ``header`` (stamp int32 + uint32, frame_id string), ``edges``
(uint32 count, then per edge: ``leg`` uint8, ``edge`` uint8, ``normal_pixel`` and
``normal_camera`` float64[3] and ``residual`` float64 on an 8-byte boundary, ``num_samples``
uint32, ``valid`` bool, ``status`` uint8).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

__all__ = ["encode_leg_edges"]

_LEGS = (1, 1, 2, 2, 3, 3, 4, 4)
_EDGE_NUMBERS = (1, 2, 1, 2, 1, 2, 1, 2)
_ROW = struct.Struct("<7dI?B")  # normal_pixel, normal_camera, residual, num_samples, valid, status


def _template(frame_id: str) -> tuple[bytearray, tuple[int, ...]]:
    """The message with zero values and the offsets of each edge's float64 block."""
    out = bytearray(b"\x00\x01\x00\x00")

    def align(n: int) -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    out.extend(struct.pack("<iI", 0, 0))
    name = frame_id.encode() + b"\x00"
    out.extend(struct.pack("<I", len(name)) + name)
    align(4)
    out.extend(struct.pack("<I", 8))
    rows = []
    for k in range(8):
        out.extend(bytes((_LEGS[k], _EDGE_NUMBERS[k])))
        align(8)
        rows.append(len(out))
        out.extend(bytes(_ROW.size))
    return out, tuple(rows)


_TEMPLATES: dict[str, tuple[bytearray, tuple[int, ...]]] = {}


def encode_leg_edges(
    sec: int,
    nanosec: int,
    frame_id: str,
    normal_pixel: np.ndarray,
    normal_camera: np.ndarray,
    residual: Sequence[float],
    num_samples: Sequence[int],
    valid: Sequence[bool],
    status: Sequence[int] = (0,) * 8,
) -> bytes:
    """A CDR LegEdges: 8 edges leg-major ((1,1), (1,2), ..., (4,2)); normals (8, 3) float64; status:
    the LegEdge.STATUS_* code of each edge."""
    if frame_id not in _TEMPLATES:
        _TEMPLATES[frame_id] = _template(frame_id)
    template, rows = _TEMPLATES[frame_id]
    buf = bytearray(template)
    struct.pack_into("<iI", buf, 4, sec, nanosec)
    npx, ncm = normal_pixel.tolist(), normal_camera.tolist()
    for k, at in enumerate(rows):
        _ROW.pack_into(buf, at, *npx[k], *ncm[k], residual[k], num_samples[k], valid[k], status[k])
    return bytes(buf)
