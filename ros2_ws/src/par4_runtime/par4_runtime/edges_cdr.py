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

__all__ = ["EdgesCdrError", "decode_leg_edges", "encode_leg_edges", "leg_edge_lines"]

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


class EdgesCdrError(ValueError):
    """The bytes are not the 8-edge, leg-major LegEdges :func:`decode_leg_edges` reads (the caller
    then reads them the general way, rclpy's ``deserialize_message``)."""


# One edge from its normals on: 7 float64, num_samples, valid, status, then the next edge's leg and
# edge numbers and the padding to its 8-byte boundary: 64 bytes from one edge's normals to the next's.
_EDGE_DTYPE = np.dtype([("normal_pixel", "<f8", (3,)), ("normal_camera", "<f8", (3,)), ("residual", "<f8"),
                        ("num_samples", "<u4"), ("valid", "u1"), ("status", "u1"), ("next_leg", "u1"),
                        ("next_edge", "u1")])
_STRIDE = 64
_LEGS_ARR = np.array(_LEGS, dtype=np.uint8)
_EDGES_ARR = np.array(_EDGE_NUMBERS, dtype=np.uint8)


def decode_leg_edges(data: bytes) -> tuple[int, int, str, np.ndarray]:
    """CDR bytes of a LegEdges with 8 edges labelled leg-major (what the vision publishes) ->
    (sec, nanosec, frame_id, edges): edges a (8,) structured array (``normal_pixel``,
    ``normal_camera`` (3,) float64, ``residual``, ``num_samples``, ``valid``, ``status``), a copy.
    EdgesCdrError for anything else (another count or order of edges, short or malformed bytes)."""
    n = len(data)
    if n < 16 or data[:4] != b"\x00\x01\x00\x00":
        raise EdgesCdrError("not little-endian CDR")
    sec, nanosec, length = struct.unpack_from("<iII", data, 4)
    at = 16 + length  # after the frame_id's bytes
    at += -(at - 4) % 4
    if length == 0 or at + 4 > n or data[15 + length] != 0:
        raise EdgesCdrError("bad frame_id")
    frame_id = bytes(data[16 : 15 + length]).decode("utf-8", errors="replace")
    (count,) = struct.unpack_from("<I", data, at)
    first = at + 4 + 2
    first += -(first - 4) % 8
    end = first + 8 * _STRIDE - 2
    # Fast DDS pads a message object it serialises (rclpy's publish) to a multiple of 4 bytes
    if count != 8 or n not in (end, end + (-end % 4)):
        raise EdgesCdrError(f"{count} edges, {n} bytes")
    legs = np.frombuffer(data, dtype=np.uint8, count=2, offset=at + 4)
    edges = np.frombuffer(bytes(data[first:end]) + b"\x00\x00", dtype=_EDGE_DTYPE, count=8)
    if legs[0] != 1 or legs[1] != 1 or not (np.array_equal(edges["next_leg"][:7], _LEGS_ARR[1:])
                                            and np.array_equal(edges["next_edge"][:7], _EDGES_ARR[1:])):
        raise EdgesCdrError("edges not in leg-major order")
    return sec, nanosec, frame_id, edges


# LegEdges, 8 edges, from the first edge's normal_pixel on (64 bytes an edge): normal_pixel, then
# normal_camera, residual, num_samples skipped, valid, status skipped, the next edge's leg and edge
_EDGES = struct.Struct("<" + "3d32x4x?xBB" * 7 + "3d32x4x?x")
_LEG_MAJOR = (1, 2, 2, 1, 2, 2, 3, 1, 3, 2, 4, 1, 4, 2)  # (leg, edge) of edges 2..8


def leg_edge_lines(data: bytes) -> tuple[int, int, list[tuple[float, float, float]]]:
    """CDR bytes of a LegEdges of 8 edges leg-major, as the vision publishes it -> (sec, nanosec,
    normal_pixel of each valid edge); EdgesCdrError for any other (then decode it the general way).
    One ``struct`` call: :func:`par4_runtime.edges_cdr.decode_leg_edges`' numpy arrays cost 5 times
    as much on a loaded machine, and the view and the recorder's annotations need only these. Up
    to 3 bytes of padding at the end are accepted: Fast DDS pads a message object it serialises to
    a multiple of 4 bytes."""
    n = len(data)
    if n < 16 or data[:2] != b"\x00\x01":
        raise EdgesCdrError("not little-endian CDR")
    sec, nanosec, length = struct.unpack_from("<iII", data, 4)
    at = 16 + length  # after header.frame_id
    at += -(at - 4) % 4
    first = at + 6  # the edge count, the first edge's leg and edge numbers
    first += -(first - 4) % 8
    if not first + _EDGES.size <= n <= first + _EDGES.size + 3 or data[at:at + 6] != b"\x08\x00\x00\x00\x01\x01":
        raise EdgesCdrError(f"not 8 edges leg-major ({n} bytes)")
    v = _EDGES.unpack_from(data, first)
    if v[4:-4:6] + v[5:-4:6] != _LEG_MAJOR[0::2] + _LEG_MAJOR[1::2]:
        raise EdgesCdrError("edges not in leg-major order")
    return sec, nanosec, [v[k:k + 3] for k in range(0, len(v), 6) if v[k + 3]]
