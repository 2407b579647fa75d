"""What the simulator node publishes: its publishers, their QoS and the messages, built once (ROS glue).

Sized for a 500 Hz camera: every outgoing message is built once and updated in place; the image
goes out as its CDR bytes (:mod:`par4_runtime.image_cdr`, ``Publisher.publish(bytes)``): the
renderer draws straight into the pixel part of that buffer and the stamp is patched in, so rclpy's
Image conversion is skipped (the vision reads the same bytes in place). camera_info, the joint
state, the ground-truth pose and /tf are CDR bytes too (:class:`par4_sim.frame_messages.FrameMessages`).
camera_info (K and plumb_bob D) is the model's camera, the calibration a camera driver would
publish; the image, the joint states and the ground truth are the world's.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from par4_description import names
from par4_description.params import CameraParams, Par4Params
from par4_description.tf import Transform, camera_transform
from par4_runtime.image_cdr import STAMP_OFFSET, encode_image_prefix
from par4_runtime.stamps import NS_PER_S, set_stamp
from par4_sim.frame_messages import FrameMessages
from par4_sim.markers import MarkerArrayCdr, robot_marker_specs
from par4_sim.render import Renderer
from par4_sim.scene import robot_solids

__all__ = ["SimOutputs", "camera_info_msg"]


def camera_info_msg(cam: CameraParams) -> CameraInfo:
    """The CameraInfo of a camera (plumb_bob, no rectification), frame ``CAMERA_FRAME``."""
    msg = CameraInfo(
        width=cam.width,
        height=cam.height,
        distortion_model="plumb_bob",
        d=[float(v) for v in cam.D],
        k=[float(v) for v in np.asarray(cam.K).ravel()],
        r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p=[cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
    msg.header.frame_id = names.CAMERA_FRAME
    return msg


class SimOutputs:
    """The sim's publishers on ``node`` and the last messages sent (see the module docstring).

    ``world``: the robot and camera simulated; ``model_camera``: the camera of camera_info;
    ``catch_up``: [s] the longest burst a publisher's history must hold (the realtime catch-up
    limit); ``lockstep``: publish /clock. ``frames`` and ``joint_states`` count what was published.
    """

    def __init__(self, node: Node, world: Par4Params, model_camera: CameraParams, renderer: Renderer,
                 camera_rate: float, joint_state_rate: float, catch_up: float, lockstep: bool,
                 q: np.ndarray, X: np.ndarray) -> None:  # fmt: skip
        self.node, self.world, self.renderer = node, world, renderer
        self.camera_info = camera_info_msg(model_camera)
        cam = world.camera  # the world's sensor makes the image
        prefix = encode_image_prefix(names.CAMERA_FRAME, cam.height, cam.width, "mono8", cam.width)
        self._image_cdr = bytearray(prefix + bytes(cam.width * cam.height))  # a whole CDR sensor_msgs/Image
        self._image_bytes = bytes(self._image_cdr)  # the last one published (lockstep offers it again)
        # The renderer writes into this view of the pixel bytes (the buffer is never resized).
        self.pixels = np.frombuffer(self._image_cdr, dtype=np.uint8, offset=len(prefix)).reshape(cam.height, cam.width)
        # camera_info, joint states, pose and /tf as CDR bytes (serialised once, patched per publish)
        self._msgs = FrameMessages(self.camera_info, world.robot, q, X)
        self._markers = MarkerArrayCdr()  # the last markers, restamped while the robot is at rest
        self._info_bytes = self._js_bytes = self._pose_bytes = b""

        # QoS: reliable (lockstep needs every message), a history that holds the burst published
        # after a stall of ``catch_up``: a reliable writer drops its oldest unacknowledged sample
        # when its history is full, so a shorter one loses messages the schedule delivers late.
        def reliable(rate: float) -> QoSProfile:
            return QoSProfile(depth=max(10, math.ceil(catch_up * rate) + 2), reliability=ReliabilityPolicy.RELIABLE)

        camera_qos = reliable(camera_rate)
        self.pub_js = node.create_publisher(JointState, names.JOINT_STATES, reliable(joint_state_rate))
        self.pub_image = node.create_publisher(Image, names.IMAGE, camera_qos)
        self.pub_info = node.create_publisher(CameraInfo, names.CAMERA_INFO, camera_qos)
        self.pub_pose = node.create_publisher(PoseStamped, names.GROUND_TRUTH_POSE, camera_qos)
        self.pub_markers = node.create_publisher(MarkerArray, names.ROBOT_MARKERS, QoSProfile(depth=2))
        self._init_tf_and_clock(lockstep)
        self.frames = 0
        self.joint_states = 0
        self.last_js_ns = -1  # the stamp of the last joint state

    # -- per joint state and per frame ----------------------------------------------------------
    def joint_state(self, stamp_ns: int, q_measured: np.ndarray, qdot: np.ndarray) -> None:
        """The encoders' reading, stamped ``stamp_ns`` (lockstep: after /clock, so no node sees a
        stamp ahead of its time)."""
        self._js_bytes = self._msgs.joint_state(stamp_ns, q_measured, qdot)
        self.clock(stamp_ns)
        self.pub_js.publish(self._js_bytes)
        self.joint_states += 1
        self.last_js_ns = stamp_ns

    def frame(self, stamp_ns: int, t: float, q: np.ndarray, X: np.ndarray, qdot: np.ndarray) -> None:
        """The image of the robot at (q, X) rendered for time t [s], its camera_info, the ground truth
        pose and /tf, all stamped ``stamp_ns``."""
        self.renderer.render(q, X, t, out=self.pixels, qdot=qdot)  # into the message
        struct.pack_into("<iI", self._image_cdr, STAMP_OFFSET, *divmod(stamp_ns, NS_PER_S))
        self._image_bytes = bytes(self._image_cdr)
        self.pub_image.publish(self._image_bytes)
        self._info_bytes = self._msgs.camera_info(stamp_ns)
        self.pub_info.publish(self._info_bytes)
        self._pose_bytes = self._msgs.pose(stamp_ns, X)
        self.pub_pose.publish(self._pose_bytes)
        self.pub_tf.publish(self._msgs.tf(stamp_ns, q, X))  # closed-form transforms, no message conversion
        self.frames += 1

    def repeat(self) -> None:
        """The last joint state and frame again, the very same messages (no new image or encoder
        noise draw): lockstep offers a frame again this way."""
        self.pub_js.publish(self._js_bytes)
        self.pub_image.publish(self._image_bytes)
        self.pub_info.publish(self._info_bytes)
        self.pub_pose.publish(self._pose_bytes)

    def markers(self, q: np.ndarray, X: np.ndarray) -> None:
        """The robot's markers at (q, X), stamped with the state the simulation is in."""
        appearance = self.renderer.appearance  # frozen: a new one when the sim's options change

        def build() -> tuple[str, list]:
            return names.BASE_FRAME, robot_marker_specs(self.world, robot_solids(self.world, q, X, appearance),
                                                        appearance)

        key = (np.asarray(q, dtype=float).tobytes(), np.asarray(X, dtype=float).tobytes(), appearance)
        self.pub_markers.publish(self._markers(self._state_stamp_ns(), key, build))

    # -- TF and /clock ------------------------------------------------------------------------
    def _init_tf_and_clock(self, lockstep: bool) -> None:
        """/tf_static (the camera pose of the world, latched), /tf (ground truth at each frame) and,
        in lockstep, /clock (the simulated time every other node then runs on)."""
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_tf_static = self.node.create_publisher(TFMessage, names.TF_STATIC, latched)
        self.pub_tf = self.node.create_publisher(TFMessage, names.TF, QoSProfile(depth=100))
        self.pub_clock = self.node.create_publisher(Clock, names.CLOCK, QoSProfile(depth=10)) if lockstep else None
        self._clock_msg, self._clock_ns = Clock(), -1
        static = TFMessage(transforms=[_transform_msg(camera_transform(self.world.camera))])
        set_stamp(static.transforms[0].header.stamp, self.node.get_clock().now().nanoseconds)
        self.pub_tf_static.publish(static)

    def clock(self, stamp_ns: int) -> None:
        """/clock at ``stamp_ns`` (lockstep only; never backwards)."""
        if self.pub_clock is None or stamp_ns <= self._clock_ns:
            return
        self._clock_ns = stamp_ns
        set_stamp(self._clock_msg.clock, stamp_ns)
        self.pub_clock.publish(self._clock_msg)

    def _state_stamp_ns(self) -> int:
        """The stamp of the state the simulation is in (its last joint state), else the last /clock,
        else now."""
        ns = self.last_js_ns if self.last_js_ns >= 0 else self._clock_ns
        return ns if ns >= 0 else self.node.get_clock().now().nanoseconds


def _transform_msg(t: Transform) -> TransformStamped:
    msg = TransformStamped()
    msg.header.frame_id, msg.child_frame_id = t.parent, t.child
    v, r = msg.transform.translation, msg.transform.rotation
    v.x, v.y, v.z = t.translation
    r.x, r.y, r.z, r.w = t.rotation
    return msg
