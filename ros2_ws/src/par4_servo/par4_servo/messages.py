"""Message <-> array conversions for the servo (message types only, no node, no executor).

LegEdges carries 8 edges leg-major ((1,1), (1,2), ..., (4,2)); arrays are (4, 2, ...) [leg, edge].
The node's per-frame path reads LegEdges from its CDR bytes (:func:`received_edges_from_cdr`,
rclpy's message only for what is not the vision's 8-edge layout) and writes its status and command as
CDR bytes (:func:`status_cdr`, :func:`command_cdr`): the same messages as :func:`status_msg` and
:func:`command_msg` without rclpy's conversions, which cost more than the control step.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension

from par4_description import names
from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus
from par4_runtime.cdr import float64_multiarray_cdr, servo_status_cdr
from par4_runtime.edges_cdr import EdgesCdrError, decode_leg_edges

from .control import ServoOutput
from .status import Reason

__all__ = [
    "edges_to_arrays",
    "edges_quality",
    "arrays_to_edges",
    "joints_msg",
    "pose_from_msg",
    "command_msg",
    "status_msg",
    "status_cdr",
    "command_cdr",
    "ReceivedEdges",
    "received_edges",
    "received_edges_from_cdr",
]


class ReceivedEdges:
    """One LegEdges as the servo uses it: header, arrays ((n_c, n_p, valid) or None when malformed,
    with reason and detail as :func:`edges_to_arrays`), residual and num_samples (4, 2) or None."""

    __slots__ = ("header", "arrays", "reason", "detail", "residual", "num_samples")

    def __init__(self, header, arrays, reason: Reason, detail: str, residual, num_samples) -> None:
        self.header, self.arrays, self.reason, self.detail = header, arrays, reason, detail
        self.residual, self.num_samples = residual, num_samples


def received_edges(msg: LegEdges) -> ReceivedEdges:
    """From a LegEdges message (:func:`edges_to_arrays`, :func:`edges_quality`)."""
    arrays, reason, detail = edges_to_arrays(msg)
    residual, samples = edges_quality(msg) if arrays is not None else (None, None)
    return ReceivedEdges(msg.header, arrays, reason, detail, residual, samples)


def received_edges_from_cdr(data: bytes) -> ReceivedEdges:
    """From the CDR bytes of a LegEdges: the vision's 8 leg-major edges read in place
    (:func:`par4_runtime.edges_cdr.decode_leg_edges`), anything else through rclpy's message
    (ValueError and friends when the bytes do not decode at all)."""
    try:
        sec, nanosec, frame_id, e = decode_leg_edges(data)
    except EdgesCdrError:
        return received_edges(deserialize_message(data, LegEdges))
    header = Header(frame_id=frame_id)
    header.stamp.sec, header.stamp.nanosec = sec, nanosec
    arrays = (np.ascontiguousarray(e["normal_camera"]).reshape(4, 2, 3),
              np.ascontiguousarray(e["normal_pixel"]).reshape(4, 2, 3), e["valid"].reshape(4, 2) != 0)
    return ReceivedEdges(header, arrays, Reason.NONE, "", np.ascontiguousarray(e["residual"]).reshape(4, 2),
                         e["num_samples"].reshape(4, 2).astype(np.int64))


def edges_to_arrays(msg: LegEdges) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray] | None, Reason, str]:
    """LegEdges -> ((n_c, n_p, valid), NONE, '') or (None, MALFORMED_EDGES, detail).

    Needs exactly 8 edges labelled leg-major. Values are not checked here (see features.check_edges).
    """
    edges = msg.edges
    if len(edges) != 8:
        return None, Reason.MALFORMED_EDGES, f"{len(edges)} edges"
    n_c = np.empty((4, 2, 3))
    n_p = np.empty((4, 2, 3))
    valid = np.empty((4, 2), dtype=bool)
    for k, e in enumerate(edges):
        i, j = divmod(k, 2)
        if int(e.leg) != i + 1 or int(e.edge) != j + 1:
            return None, Reason.MALFORMED_EDGES, f"entry {k} is leg {e.leg} edge {e.edge}, expected {i + 1}, {j + 1}"
        n_c[i, j] = e.normal_camera
        n_p[i, j] = e.normal_pixel
        valid[i, j] = bool(e.valid)
    return (n_c, n_p, valid), Reason.NONE, ""


def edges_quality(msg: LegEdges) -> tuple[np.ndarray, np.ndarray]:
    """LegEdges with 8 edges -> (residual (4, 2) [px], num_samples (4, 2)), leg-major."""
    residual = np.array([float(e.residual) for e in msg.edges]).reshape(4, 2)
    samples = np.array([int(e.num_samples) for e in msg.edges]).reshape(4, 2)
    return residual, samples


def arrays_to_edges(n_c: np.ndarray, n_p: np.ndarray, valid: np.ndarray, stamp=None,
                    frame_id: str = names.CAMERA_FRAME) -> LegEdges:
    """(4, 2, 3), (4, 2, 3), (4, 2) -> LegEdges (invalid edges get zero normals)."""
    msg = LegEdges()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for i in range(4):
        for j in range(2):
            ok = bool(valid[i, j])
            e = LegEdge(leg=i + 1, edge=j + 1, valid=ok)
            e.normal_camera = [float(v) for v in (n_c[i, j] if ok else (0.0, 0.0, 0.0))]
            e.normal_pixel = [float(v) for v in (n_p[i, j] if ok else (0.0, 0.0, 0.0))]
            msg.edges.append(e)
    return msg


def joints_msg(q: np.ndarray, stamp) -> JointState:
    """(4,) joint positions [rad] -> JointState named names.JOINT_NAMES."""
    msg = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in q])
    msg.header.stamp = stamp
    msg.header.frame_id = names.BASE_FRAME
    return msg


def pose_from_msg(msg: PoseStamped) -> np.ndarray:
    """PoseStamped of C4 -> (x, y, z, theta) with theta the yaw of the orientation [rad].

    The orientation must be a rotation about z (the nacelle has one rotational dof); a tilted or
    non-unit quaternion raises ValueError.
    """
    p, o = msg.pose.position, msg.pose.orientation
    quat = np.array([o.x, o.y, o.z, o.w], dtype=float)
    X = np.array([p.x, p.y, p.z], dtype=float)
    if not (np.isfinite(quat).all() and np.isfinite(X).all()):
        raise ValueError("goal pose has a NaN or infinite value")
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        raise ValueError(f"goal orientation is not a unit quaternion (|q| = {norm:.4g})")
    if math.hypot(o.x, o.y) > 1e-3 * norm:
        raise ValueError("goal orientation is not a rotation about z (theta = yaw only)")
    theta = 2.0 * math.atan2(o.z, o.w)
    return np.array([*X, math.remainder(theta, 2.0 * math.pi)])


def command_msg(qdot: np.ndarray) -> Float64MultiArray:
    """Four joint velocities [rad/s] (ros2_control forward-command convention)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="joints", size=4, stride=4)]
    msg.data = [float(v) for v in qdot]
    return msg


def status_msg(out: ServoOutput, stamp, feature_space: str, compute_time: float) -> ServoStatus:
    """ServoStatus of one cycle; joint_velocities are exactly ``out.qdot`` (what is commanded)."""
    msg = ServoStatus()
    msg.header.stamp = stamp
    msg.header.frame_id = names.BASE_FRAME
    msg.state = int(out.state)
    msg.reason = out.reason
    msg.reasons = [int(r) for r in out.reasons]
    msg.feature_space = feature_space
    msg.edge_error_sq = [float(v) for v in out.edge_error_sq]
    msg.edge_used = [bool(v) for v in out.used.reshape(8)]
    msg.error = [float(v) for v in out.error.reshape(24)]
    msg.error_norm = float(out.error_norm)
    msg.twist = [float(v) for v in out.twist]
    msg.joint_velocities = [float(v) for v in out.qdot]
    msg.condition_number = float(out.cond)
    msg.gain = float(out.gain)
    msg.compute_time = float(compute_time)
    return msg


def command_cdr(qdot: np.ndarray) -> bytes:
    """The CDR bytes of :func:`command_msg` (qdot)."""
    return float64_multiarray_cdr("joints", [float(v) for v in qdot])


def status_cdr(out: ServoOutput, stamp, feature_space: str, compute_time: float) -> bytes:
    """The CDR bytes of :func:`status_msg` (out, stamp, feature_space, compute_time)."""
    return servo_status_cdr(
        int(stamp.sec), int(stamp.nanosec), names.BASE_FRAME, int(out.state), out.reason, feature_space,
        out.edge_error_sq.tolist(), out.used.reshape(8).tolist(), out.error.reshape(24).tolist(),
        float(out.error_norm), [float(v) for v in out.twist], [float(v) for v in out.qdot], float(out.cond),
        float(out.gain), float(compute_time), [int(r) for r in out.reasons])
