"""Test and benchmark support: start sim_node as a process, and a probe node that records its topics.

Imports rclpy and the message packages lazily (inside :class:`Probe`), so importing this module is
cheap; it is not used by the simulator itself.
"""

from __future__ import annotations

import struct
import threading
import time
import zlib
from collections.abc import Callable

import numpy as np

from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env
from par4_runtime.stamps import NS_PER_S, set_stamp, stamp_ns

# Camera and encoder rates a slow or busy 2-core machine serves, for realtime tests of faults (kills,
# restarts, stops) whose behaviour does not depend on the rate: half the nodes' CPU of 100 / 500 Hz.
# A loop that falls behind the camera refuses its stale frames and never moves.
SLOW_REALTIME_SIM = {"camera_rate": 50.0, "joint_state_rate": 250.0}


class Probe:
    """A node of its own context, spun in a thread, recording what the simulator publishes.

    ``images``: (stamp_ns, crc32 of the pixels, height, width, encoding, step, len(data), frame_id)
    (with ``hash_images`` False only (stamp_ns, receive time [s]), cheaper at high rates; with ``light``
    too, images are taken serialised (the stamp read from the CDR header, no conversion to Python)
    and camera_info, ground-truth pose and markers are not subscribed to, and the probe spins rclpy's
    C++ ``EventsExecutor`` (experimental in Jazzy) instead of the Python one: a benchmark's probe then
    costs little next to the simulator it measures, on a machine whose cores they share);
    ``joints``: (stamp_ns, position, velocity); ``infos``/``poses``: (stamp_ns, msg); ``markers``: counts.
    ``on_image(stamp_ns, msg)`` and ``on_joint(stamp_ns, msg)`` hooks run in the spin thread.
    """

    def __init__(self, name: str = "sim_probe", hash_images: bool = True, light: bool = False) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray

        from par4_description import names
        from par4_interfaces.msg import ServoStatus

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        # deep enough for the burst a sim publishes after a stall (CATCH_UP_LIMIT at 500 Hz joint states)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.images: list[tuple] = []
        self.joints: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.infos: list[tuple[int, object]] = []
        self.poses: list[tuple[int, object]] = []
        self.markers: list[int] = []
        self.on_image: Callable | None = None
        self.on_joint: Callable | None = None
        self.hash_images = hash_images
        n = self.node
        if light:
            n.create_subscription(Image, names.IMAGE, self._raw_image, qos, raw=True)
        else:
            n.create_subscription(Image, names.IMAGE, self._image, qos)
        n.create_subscription(JointState, names.JOINT_STATES, self._joint, qos)
        if not light:
            n.create_subscription(CameraInfo, names.CAMERA_INFO, lambda m: self._keep(self.infos, m), qos)
            n.create_subscription(PoseStamped, names.GROUND_TRUTH_POSE, lambda m: self._keep(self.poses, m), qos)
            n.create_subscription(MarkerArray, names.ROBOT_MARKERS, lambda m: self.markers.append(len(m.markers)), 10)
        self.commands = n.create_publisher(Float64MultiArray, names.SERVO_COMMANDS, qos)
        self.commands_stamped = n.create_publisher(JointState, names.SERVO_COMMANDS_STAMPED, qos)
        self.status = n.create_publisher(ServoStatus, names.SERVO_STATUS, qos)
        self.Float64MultiArray, self.JointState, self.ServoStatus = Float64MultiArray, JointState, ServoStatus
        self.joint_names = list(names.JOINT_NAMES)
        if light:
            from rclpy.experimental import EventsExecutor

            self.executor = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # context shut down
                return

    def _keep(self, where: list, msg) -> None:
        with self.lock:
            where.append((stamp_ns(msg.header.stamp), msg))

    def _raw_image(self, data: bytes) -> None:
        # CDR: 4-byte encapsulation header, then header.stamp (int32 sec, uint32 nanosec), little-endian
        sec, nanosec = struct.unpack_from("<iI", data, 4) if data[1] == 1 else struct.unpack_from(">iI", data, 4)
        with self.lock:
            self.images.append((sec * NS_PER_S + nanosec, time.monotonic()))

    def _image(self, msg) -> None:
        t = stamp_ns(msg.header.stamp)
        if not self.hash_images:
            with self.lock:
                self.images.append((t, time.monotonic()))
            if self.on_image is not None:
                self.on_image(t, msg)
            return
        data = bytes(msg.data)
        with self.lock:
            self.images.append(
                (t, zlib.crc32(data), msg.height, msg.width, msg.encoding, msg.step, len(data), msg.header.frame_id)
            )
        if self.on_image is not None:
            self.on_image(t, msg)

    def _joint(self, msg) -> None:
        t = stamp_ns(msg.header.stamp)
        with self.lock:
            self.joints.append((t, np.array(msg.position), np.array(msg.velocity)))
        if self.on_joint is not None:
            self.on_joint(t, msg)

    def send_command(self, values, stamp_ns: int | None = None) -> None:
        """As the servo commands: ``servo/commands_stamped`` (stamped ``stamp_ns``, default this
        node's clock now; named when 4 values) and ``servo/commands``."""
        msg = self.JointState(velocity=[float(v) for v in values])
        if len(msg.velocity) == len(self.joint_names):
            msg.name = self.joint_names
        set_stamp(msg.header.stamp, self.node.get_clock().now().nanoseconds if stamp_ns is None else stamp_ns)
        self.commands_stamped.publish(msg)
        self.commands.publish(self.Float64MultiArray(data=[float(v) for v in values]))

    def send_status(self, stamp_ns: int, velocities) -> None:
        msg = self.ServoStatus()
        set_stamp(msg.header.stamp, stamp_ns)
        msg.state = msg.STATE_SERVOING
        msg.joint_velocities = [float(v) for v in velocities]
        self.status.publish(msg)
        self.send_command(velocities)

    def snapshot(self) -> tuple[list, list]:
        with self.lock:
            return list(self.images), list(self.joints)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def start_sim(tmp_path, name: str = "sim", **parameters) -> NodeProcess:
    argv = [find_executable("sim_node"), *ros_args(parameters)]
    return NodeProcess(name, argv, env=ros_env(), log_dir=tmp_path).start()


def wait_images(probe: Probe, n: int, timeout: float, proc: NodeProcess | None = None) -> bool:
    def ready() -> bool:
        if proc is not None and not proc.alive():
            return True
        with probe.lock:
            return len(probe.images) >= n

    return wait_for(ready, timeout) and (proc is None or proc.alive())


def rate(stamps_ns: list[int]) -> float:
    """Rate [Hz] from message stamps: (count - 1) / span."""
    s = np.sort(np.asarray(stamps_ns, dtype=np.int64))
    return (len(s) - 1) / ((s[-1] - s[0]) * 1e-9) if len(s) > 1 else 0.0
