"""Marker descriptions of the robot for Foxglove / RViz, and their visualization_msgs/MarkerArray as
CDR bytes (numpy and :mod:`par4_runtime.cdr` only, no rclpy).

Everything is in the base frame F_b. Cylinders (arms, legs, crossbars, rod) are markers whose z
axis runs along the solid; the nacelle plates are triangle lists; the camera is a small box with
an arrow along its optical axis z_c; the end effector is a flat box turned by beta = kappa theta.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from par4_description.params import Par4Params
from par4_runtime.cdr import CdrWriter

from .scene import Appearance, RobotSolids

__all__ = ["MarkerSpec", "robot_marker_specs", "marker_array_cdr", "quaternion_z_to", "quaternion_about_z"]

CYLINDER, CUBE, ARROW, TRIANGLE_LIST = "cylinder", "cube", "arrow", "triangle_list"
MARKER_TYPES = {ARROW: 0, CUBE: 1, CYLINDER: 3, TRIANGLE_LIST: 11}
"""visualization_msgs/Marker's type constants of each kind."""
MARKER_ADD = 0


@dataclass
class MarkerSpec:
    """One marker: ns/id, kind, pose (position, quaternion x y z w), scale, rgba, points (triangles, arrows)."""

    ns: str
    id: int
    kind: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]
    points: list[tuple[float, float, float]] = field(default_factory=list)


def quaternion_z_to(d: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) turning z_b onto the direction d (3,)."""
    d = np.asarray(d, dtype=float)
    d = d / np.linalg.norm(d)
    axis = np.array([-d[1], d[0], 0.0])  # z x d
    s = float(np.linalg.norm(axis))
    c = float(d[2])
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0) if c > 0 else (1.0, 0.0, 0.0, 0.0)
    half = 0.5 * math.atan2(s, c)
    ax = axis / s * math.sin(half)
    return (float(ax[0]), float(ax[1]), float(ax[2]), math.cos(half))


def quaternion_about_z(angle: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation by ``angle`` [rad] about z."""
    return (0.0, 0.0, math.sin(0.5 * angle), math.cos(0.5 * angle))


def _grey(level: float, alpha: float = 1.0) -> tuple[float, float, float, float]:
    g = level / 255.0
    return (g, g, g, alpha)


def _cylinder(ns: str, i: int, p0: np.ndarray, p1: np.ndarray, radius: float, color) -> MarkerSpec:
    d = p1 - p0
    return MarkerSpec(
        ns=ns,
        id=i,
        kind=CYLINDER,
        position=tuple(float(v) for v in 0.5 * (p0 + p1)),
        orientation=quaternion_z_to(d),
        scale=(2.0 * radius, 2.0 * radius, float(np.linalg.norm(d))),
        color=color,
    )


def robot_marker_specs(
    params: Par4Params, solids: RobotSolids, appearance: Appearance | None = None
) -> list[MarkerSpec]:
    """The markers of one robot state: arms, 8 legs, crossbars, rod, plates, motors, tool, camera."""
    a = appearance or Appearance()
    legs_color = (0.85, 0.85, 0.80, 1.0)
    observed_color = (1.0, 0.75, 0.2, 1.0)  # the observed legs i1
    out: list[MarkerSpec] = []
    for i in range(4):
        out.append(_cylinder("arms", i, solids.arms[i, 0], solids.arms[i, 1], a.arm_radius, _grey(a.arm_edge)))
        out.append(
            _cylinder(
                "crossbars",
                i,
                solids.crossbars[i, 0],
                solids.crossbars[i, 1],
                a.crossbar_radius,
                _grey(a.crossbar_edge),
            )
        )
        for j in range(2):
            out.append(
                _cylinder(
                    "legs",
                    2 * i + j,
                    solids.legs[i, j, 0],
                    solids.legs[i, j, 1],
                    params.robot.leg_radius,
                    observed_color if j == 0 else legs_color,
                )
            )
        out.append(
            MarkerSpec(
                "motors",
                i,
                CUBE,
                tuple(float(v) for v in solids.arms[i, 0]),
                quaternion_about_z(float(params.robot.alpha[i])),
                (0.06, 0.05, 0.05),
                _grey(90),
            )
        )
    out.append(_cylinder("nacelle", 0, solids.rod[0], solids.rod[1], a.rod_radius, _grey(a.rod_edge)))
    for k, plate in enumerate(solids.plates):
        tri = []
        for m in range(1, len(plate) - 1):  # fan over the convex outline
            tri += [tuple(float(v) for v in p) for p in (plate[0], plate[m], plate[m + 1])]
        grey = a.plate_c4 if k == 0 else a.plate_c1
        out.append(
            MarkerSpec(
                "nacelle",
                1 + k,
                TRIANGLE_LIST,
                (0.0, 0.0, 0.0),
                (0.0, 0.0, 0.0, 1.0),
                (1.0, 1.0, 1.0),
                _grey(grey),
                tri,
            )
        )
    c4 = solids.rod[0] - np.array([0.0, 0.0, 0.03])
    out.append(
        MarkerSpec(
            "tool",
            0,
            CUBE,
            tuple(float(v) for v in c4),
            quaternion_about_z(solids.tool_angle),
            (0.08, 0.015, 0.01),
            (0.3, 0.6, 1.0, 1.0),
        )
    )
    cam = params.camera
    btc = np.asarray(cam.btc, dtype=float)
    z_c = np.asarray(cam.bRc, dtype=float)[:, 2]
    out.append(
        MarkerSpec(
            "camera",
            0,
            CUBE,
            tuple(float(v) for v in btc),
            quaternion_z_to(z_c),
            (0.08, 0.06, 0.05),
            (0.2, 0.2, 0.25, 1.0),
        )
    )
    out.append(
        MarkerSpec(
            "camera",
            1,
            ARROW,
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
            (0.01, 0.02, 0.03),
            (0.2, 0.8, 0.3, 1.0),
            [tuple(float(v) for v in btc), tuple(float(v) for v in btc + 0.3 * z_c)],
        )
    )
    return out


def marker_array_cdr(stamp_ns: int, frame_id: str, specs: list[MarkerSpec]) -> bytes:
    """CDR bytes of the visualization_msgs/MarkerArray of ``specs`` (action ADD, every marker stamped
    ``stamp_ns`` in ``frame_id``; no lifetime, colors, texture, text or mesh).

    Written in Python, this takes the GIL in short pieces; rclpy's conversion of the same message
    objects holds it for ~1.3 ms of C at once, which held back the sim's camera thread."""
    return _marker_array(stamp_ns, frame_id, specs)[0]


class MarkerArrayCdr:
    """The robot's MarkerArray bytes at a pose, kept for the next ones: a robot at rest gets the same
    markers restamped (about 0.01 ms) instead of its solids, specs and CDR again (5.6 ms on the
    2-core Xeon, 10 times a second at the sim's default marker_rate)."""

    def __init__(self) -> None:
        self._key: object = None
        self._data = bytearray()
        self._stamps: list[int] = []

    def __call__(self, stamp_ns: int, key: object, build: Callable[[], tuple[str, list[MarkerSpec]]]) -> bytes:
        """The bytes stamped ``stamp_ns``; ``build()`` -> (frame_id, specs) runs only when ``key``
        (what the markers are a function of) differs from the last call's."""
        if key != self._key:
            data, self._stamps = _marker_array(stamp_ns, *build())
            self._data, self._key = bytearray(data), key
            return data
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        for at in self._stamps:
            _STAMP.pack_into(self._data, at, sec, nsec)
        return bytes(self._data)


_STAMP = struct.Struct("<iI")


def _marker_array(stamp_ns: int, frame_id: str, specs: list[MarkerSpec]) -> tuple[bytes, list[int]]:
    """(:func:`marker_array_cdr`'s bytes, the offset of each marker's header stamp in them)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = CdrWriter()
    w.put("I", len(specs))
    stamps = []
    for m in specs:
        stamps.append(w.aligned_end(4))
        w.put("iI", sec, nsec)
        w.string(frame_id)
        w.string(m.ns)
        w.put("iii", m.id, MARKER_TYPES[m.kind], MARKER_ADD)
        w.put("10d", *m.position, *m.orientation, *m.scale)
        w.put("4f", *m.color)
        w.put("iI", 0, 0)  # lifetime 0: forever
        w.put("?", False)  # frame_locked
        w.put("I", len(m.points))
        for point in m.points:
            w.put("3d", *point)
        w.put("I", 0)  # colors
        w.string("")  # texture_resource
        w.put("iI", 0, 0)  # texture: sensor_msgs/CompressedImage, empty
        w.string("")
        w.string("")
        w.put("I", 0)
        w.put("I", 0)  # uv_coordinates
        w.string("")  # text
        w.string("")  # mesh_resource
        w.string("")  # mesh_file: filename, data
        w.put("I", 0)
        w.put("?", False)  # mesh_use_embedded_materials
    return w.bytes(), stamps
