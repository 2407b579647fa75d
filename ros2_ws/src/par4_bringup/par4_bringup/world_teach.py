"""Teach by showing in the world, through the nodes: the goal edges as the servo captures them.

``par4 demo --world`` (or ``--teach``) runs this before the loop: the simulator stands the *world*
robot at the goal (``--teach pose``: at the goal pose, as a person would move the real robot there
by hand; ``--teach joint``: at the encoder readings of the model's IGM of the goal, as joint-space
control would put it), the vision tracks the world's image and the servo (no goal yet) answers
with zero velocity; the demo then calls the servo's ``~/capture_goal`` (std_srvs/Trigger) and
keeps the s* the servo publishes on ``servo/desired_edges`` with its q* (``servo/desired_joints``).
With image noise 16 captures on different frames are averaged, as the in-process teaching does.
The result is a goal file for the servo's ``goal_edges_file`` and the pose the world robot stood
at (its ground truth): the world goal the run's final error is measured against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from par4_description import names
from par4_description.params import Par4Params
from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, ros_args

__all__ = ["TaughtGoal", "TeachError", "teach_in_world", "write_goal_file"]

SERVO_NODE = "servo_node"  # the servo's node name: its capture service is /servo_node/capture_goal
# The goal check refusing the captured edges this many times in a row (each on a new frame) ends the
# teaching: with noise a single frame near the allowance may be refused and the next accepted.
MAX_GOAL_REFUSALS = 3


class TeachError(RuntimeError):
    """Teaching in the world failed (one sentence: what and where to look)."""


@dataclass
class TaughtGoal:
    """goal_file: LegEdges YAML for ``goal_edges_file``; pose: (4,) where the world robot stood
    (ground truth, theta [rad]); q: (4,) the servo's q* of the capture [rad]; captures: how many
    captures were averaged."""

    goal_file: Path
    pose: np.ndarray
    q: np.ndarray
    captures: int


def write_goal_file(path: Path, n_c: np.ndarray, n_p: np.ndarray, q: np.ndarray | None,
                    valid: np.ndarray | None = None) -> Path:
    """Write s* (4, 2, 3) in both spaces, which edges are valid (None: all) and q* as the LegEdges
    YAML ``goal_edges_file`` reads."""
    ok = np.ones((4, 2), dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(4, 2)
    import yaml

    doc = {
        **({"joint_positions": [float(v) for v in q]} if q is not None else {}),
        "edges": [
            {"leg": i + 1, "edge": j + 1, "valid": bool(ok[i, j]),
             "normal_pixel": [float(v) for v in n_p[i, j]],
             "normal_camera": [float(v) for v in n_c[i, j]]}
            for i in range(4) for j in range(2)
        ],
    }  # fmt: skip
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class _Teacher:
    """The demo's client node: leg edges, the servo's desired edges and joints, ground truth, capture."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger

        from par4_interfaces.msg import LegEdges

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("par4_demo_teacher", context=self.context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.edges_seen = 0  # leg_edges messages with all 8 edges valid
        self.desired: list[tuple[float, object]] = []  # (receive time, LegEdges)
        self.desired_q = None
        self.pose: np.ndarray | None = None
        self.node.create_subscription(LegEdges, names.LEG_EDGES, self._on_edges, qos)
        self.node.create_subscription(LegEdges, names.SERVO_DESIRED_EDGES, self._on_desired, latched)
        self.node.create_subscription(JointState, names.SERVO_DESIRED_JOINTS, self._on_desired_q, latched)
        self.node.create_subscription(PoseStamped, names.GROUND_TRUTH_POSE, self._on_pose, qos)
        self.client = self.node.create_client(Trigger, f"/{SERVO_NODE}/capture_goal")
        self.Trigger = Trigger
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_edges(self, msg) -> None:
        if len(msg.edges) == 8 and all(e.valid for e in msg.edges):
            self.edges_seen += 1

    def _on_desired(self, msg) -> None:
        self.desired.append((time.monotonic(), msg))

    def _on_desired_q(self, msg) -> None:
        self.desired_q = np.array(msg.position, dtype=float)

    def _on_pose(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.pose = np.array([p.x, p.y, p.z, 2.0 * math.atan2(o.z, o.w)])

    def spin_until(self, done: Callable[[], bool], timeout: float, alive: Callable[[], bool]) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if done():
                return True
            if not alive():
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def capture(self, timeout: float, alive: Callable[[], bool]) -> tuple[bool, str]:
        if not self.client.wait_for_service(timeout_sec=0.5):
            return False, "capture service not available yet"
        future = self.client.call_async(self.Trigger.Request())
        if not self.spin_until(future.done, timeout, alive):
            return False, "no answer from the capture service"
        r = future.result()
        return bool(r.success), str(r.message)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def teach_in_world(model: Par4Params, nodes: dict[str, dict[str, object]], env: dict[str, str], logs: Path,
                   goal_file: Path, noise: float, say: Callable[..., None], expected_pose: np.ndarray,
                   timeout: float = 90.0) -> TaughtGoal:
    """Run sim (on the world, standing still where ``nodes['sim']`` puts it), vision and servo,
    capture the goal through the servo, write ``goal_file`` and stop the nodes (module docstring).

    nodes: ROS parameters of "sim", "vision", "servo" for this teaching run; expected_pose (4,): where
    that sim puts the robot. The ground truth must be that pose (1e-6 m, 1e-6 rad) through the
    capture: anything else is another robot on the same ROS domain. Raises TeachError.
    """
    from par4_description.camera import CameraModel

    frames = 1 if noise == 0.0 else 16
    group = ProcessGroup()
    teacher = _Teacher()
    try:
        for name, exe in (("servo", "servo_node"), ("vision", "vision_node"), ("sim", "sim_node")):
            argv = [find_executable(exe), *ros_args(nodes[name])]
            group.add(NodeProcess(f"teach_{name}", argv, env, logs))

        def alive() -> bool:
            return not group.dead()

        if not teacher.spin_until(lambda: teacher.edges_seen >= 10 and teacher.pose is not None, timeout, alive):
            dead = ", ".join(f"{n.name} (exit {n.returncode()}, see {n.log_path})" for n in group.dead())
            raise TeachError(f"the vision found no 8 valid edges in the world's image at the goal"
                             f"{' (' + dead + ')' if dead else ''}")
        n_c = np.zeros((4, 2, 3))
        valid = np.ones((4, 2), dtype=bool)  # an edge the servo left out of any capture stays out
        q = None
        end = time.monotonic() + timeout
        captured = refused = 0
        message = ""
        while captured < frames:
            if time.monotonic() > end:
                raise TeachError(f"capture_goal: {captured} of {frames} captures within {timeout:g} s"
                                 f"{' (last answer: ' + message + ')' if message else ''}")
            seen = teacher.edges_seen
            teacher.spin_until(lambda s=seen: teacher.edges_seen >= s + 2, 5.0, alive)  # a new frame
            asked = time.monotonic()
            ok, message = teacher.capture(5.0, alive)
            if not ok:
                refused = refused + 1 if message.startswith(names.CAPTURE_REFUSED) else 0
                if refused >= MAX_GOAL_REFUSALS:
                    raise TeachError(f"capture_goal: {message} ({refused} frames in a row)")
                say(f"  capture_goal: {message}; trying again")
                continue
            refused = 0
            if not teacher.spin_until(lambda a=asked: teacher.desired and teacher.desired[-1][0] >= a, 5.0, alive):
                raise TeachError("capture_goal succeeded but no servo/desired_edges came")
            msg = teacher.desired[-1][1]
            n_c += np.array([list(e.normal_camera) for e in msg.edges]).reshape(4, 2, 3)
            valid &= np.array([bool(e.valid) for e in msg.edges]).reshape(4, 2)
            q = teacher.desired_q
            captured += 1
        norm = np.linalg.norm(n_c, axis=-1, keepdims=True)
        n_c = np.where(valid[..., None], n_c / np.where(norm > 0.0, norm, 1.0), 0.0)
        n_p = np.where(valid[..., None], CameraModel(model.camera).pixel_line_from_camera(
            np.where(valid[..., None], n_c, np.array([0.0, 0.0, 1.0]))), 0.0)  # the model's K, as the servo does
        pose = teacher.pose.copy()
        off = np.abs(pose - np.asarray(expected_pose, dtype=float))
        if not (off[:3].max() < 1e-6 and off[3] < 1e-6):
            raise TeachError(f"the ground truth {np.round(pose, 6).tolist()} is not the robot placed for teaching "
                             f"({np.round(expected_pose, 6).tolist()}): another simulator on ROS domain "
                             f"{env.get('ROS_DOMAIN_ID')}? Run again (another domain is drawn)")
    finally:
        teacher.close()
        group.stop(timeout=8.0)
    write_goal_file(goal_file, n_c, n_p, q, valid)
    return TaughtGoal(goal_file=goal_file, pose=pose, q=np.zeros(4) if q is None else q, captures=frames)
