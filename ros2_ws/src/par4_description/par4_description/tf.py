"""Rigid transforms of the Par4 frames, and a tf2-style lookup over recorded transforms (no rclpy).

A :class:`Transform` is the pose of ``child`` in ``parent`` (geometry_msgs/TransformStamped's
meaning): ``p_parent = R p_child + t``. :func:`camera_transform` gives par4_base ->
par4_camera_optical_frame from the camera pose of a parameter file (bRc, btc); :func:`robot_transforms`
the nacelle and the four arm frames at (q, X). :class:`TfTree` chains transforms the way tf2's
buffer does (static ones at any time, dynamic ones interpolated between their two neighbours in
time, translation linear and rotation slerp, no extrapolation).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from par4_description import names
from par4_description.params import CameraParams, RobotParams


def matrix_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix (3, 3) -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    v = np.array(q)
    v /= np.linalg.norm(v)
    if v[3] < 0.0:
        v = -v
    return float(v[0]), float(v[1]), float(v[2]), float(v[3])


def quaternion_to_matrix(q: tuple[float, float, float, float] | np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> rotation matrix (3, 3)."""
    x, y, z, w = (float(v) for v in np.asarray(q, dtype=float) / np.linalg.norm(q))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class Transform:
    """Pose of ``child`` in ``parent``: translation [m] and rotation quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous matrix parent_T_child."""
        T = np.eye(4)
        T[:3, :3] = quaternion_to_matrix(self.rotation)
        T[:3, 3] = self.translation
        return T


def _transform(parent: str, child: str, R: np.ndarray, t: np.ndarray) -> Transform:
    return Transform(parent, child, tuple(float(v) for v in t), matrix_to_quaternion(R))


def camera_transform(camera: CameraParams) -> Transform:
    """par4_base -> par4_camera_optical_frame: bRc and btc of the parameter file's camera."""
    return _transform(names.BASE_FRAME, names.CAMERA_FRAME, camera.bRc, camera.btc)


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


_RX_MINUS_90 = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))


def robot_transforms(robot: RobotParams, q: np.ndarray, X: np.ndarray) -> list[Transform]:
    """par4_base -> par4_nacelle (C4, axes x_e y_e z_e: Rz(theta)) and -> par4_arm_i (P_i, axes
    x_pi y_pi z_pi: Rz(alpha_i) Rx(-pi/2) Rz(q_i), docs/model.md), in closed form (the simulator
    publishes them with every frame)."""
    x, y, z, theta = (float(v) for v in X)
    out = [Transform(names.BASE_FRAME, names.NACELLE_FRAME, (x, y, z),
                     (0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta)))]
    for i, frame in enumerate(names.ARM_FRAMES):
        a, qi = float(robot.alpha[i]), float(q[i])
        rot = _qmul(_qmul((0.0, 0.0, math.sin(0.5 * a), math.cos(0.5 * a)), _RX_MINUS_90),
                    (0.0, 0.0, math.sin(0.5 * qi), math.cos(0.5 * qi)))
        P = robot.P[i]
        out.append(Transform(names.BASE_FRAME, frame, (float(P[0]), float(P[1]), float(P[2])), rot))
    return out


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    a = math.acos(d)
    return (math.sin((1 - s) * a) * q0 + math.sin(s * a) * q1) / math.sin(a)


class TfLookupError(LookupError):
    """tf2's LookupException / ExtrapolationException: no chain of transforms between the
    frames, or a time outside the recorded ones."""


@dataclass
class _Series:
    parent: str
    stamps: list[int] = field(default_factory=list)
    values: list[Transform] = field(default_factory=list)


class TfTree:
    """Transforms received on /tf_static (any time) and /tf (by stamp), looked up like tf2."""

    def __init__(self) -> None:
        self._static: dict[str, Transform] = {}
        self._dynamic: dict[str, _Series] = {}

    def add(self, transform: Transform, stamp_ns: int, static: bool) -> None:
        if static:
            self._static[transform.child] = transform
            return
        series = self._dynamic.setdefault(transform.child, _Series(transform.parent))
        k = bisect.bisect_left(series.stamps, stamp_ns)
        if k < len(series.stamps) and series.stamps[k] == stamp_ns:
            series.values[k] = transform
        else:
            series.stamps.insert(k, stamp_ns)
            series.values.insert(k, transform)

    def _parent(self, frame: str, stamp_ns: int) -> tuple[str, np.ndarray] | None:
        if frame in self._static:
            t = self._static[frame]
            return t.parent, t.matrix()
        series = self._dynamic.get(frame)
        if series is None:
            return None
        k = bisect.bisect_left(series.stamps, stamp_ns)
        if k < len(series.stamps) and series.stamps[k] == stamp_ns:
            return series.parent, series.values[k].matrix()
        if k == 0 or k == len(series.stamps):
            first, last = series.stamps[0], series.stamps[-1]
            raise TfLookupError(f"{frame} at {stamp_ns} ns: outside the recorded {first}..{last}")
        t0, t1 = series.stamps[k - 1], series.stamps[k]
        a, b = series.values[k - 1], series.values[k]
        s = (stamp_ns - t0) / (t1 - t0)
        T = np.eye(4)
        T[:3, 3] = (1 - s) * np.array(a.translation) + s * np.array(b.translation)
        T[:3, :3] = quaternion_to_matrix(_slerp(np.array(a.rotation), np.array(b.rotation), s))
        return series.parent, T

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        """4x4 target_T_source at ``stamp_ns``: p_target = T @ p_source (tf2's lookupTransform)."""
        def root_path(frame: str) -> dict[str, np.ndarray]:
            out, T, f = {frame: np.eye(4)}, np.eye(4), frame
            while (up := self._parent(f, stamp_ns)) is not None:
                f, T = up[0], up[1] @ T
                if f in out:
                    raise TfLookupError(f"loop in the frames at {f}")
                out[f] = T
            return out

        from_source, from_target = root_path(source), root_path(target)
        common = next((f for f in from_source if f in from_target), None)
        if common is None:
            raise TfLookupError(f"no chain of transforms from {source} to {target}")
        return np.linalg.inv(from_target[common]) @ from_source[common]
