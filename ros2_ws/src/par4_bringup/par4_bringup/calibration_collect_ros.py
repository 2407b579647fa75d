"""Calibration collection over ROS topics: drive the robot through the configurations, record each still.

`par4 calibrate collect --ros` calls :func:`collect_over_ros`. A client node in this process talks
to whatever publishes ``joint_states`` and ``camera/image_raw`` and takes ``servo/commands_stamped``
or ``servo/commands`` (par4_description.names): the simulator started here with ``--world``, or a real robot's driver
and camera. For each configuration k of M, the target is the encoder readings the model gives it
(q_read = q - dq_model, as :func:`par4_bringup.calibration_collect.collect_in_process` does); on
every joint state the :class:`~par4_bringup.calibration_collect_mover.JointMover` gives the
bounded velocity command, published on both, as the servo does (stamped with the joint state it
comes from). Once the robot has held still for the
settle time, the first image stamped after the hold began is taken with the joint readings of that
moment (they must still be within the hold's spread, else the hold starts again) and tracked by
the vision's tracker on the model (:class:`~par4_bringup.calibration_collect.ObservationRecorder`,
the same code as the in-process collection). The observations hold the readings measured, not
the targets: where the robot actually stopped is what is calibrated.

Safety: zero velocity is published when the joint states go stale (none for ``stale_after``),
when a reading is refused, on any error, on a stop asked (``stop``: set by the command's SIGINT and
SIGTERM handler, checked between the driver's spins, so that nothing is raised inside rclpy's
callbacks) and on exit; stale for ``give_up_after``, or a
configuration not reached within ``config_timeout``, ends the collection with a CollectError
naming why. The sensor subscriptions are best effort (they match a camera driver's sensor-data QoS
and a reliable publisher alike); the commands are reliable, as the simulator and the servo use.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from par4_bringup.calibration_collect import ObservationRecorder
from par4_bringup.calibration_collect_mover import JointMover, MoverSettings
from par4_description import names
from par4_description.calibration import Observations
from par4_description.params import Par4Params

__all__ = ["CollectError", "CollectionInterruptedError", "RosCollectConfig", "collect_over_ros"]


class CollectError(RuntimeError):
    """The ROS collection stopped (one sentence: which configuration and why)."""


class CollectionInterruptedError(Exception):
    """A stop was asked (``collect_over_ros``'s ``stop`` set): the robot is sent zero velocity on the way out."""


@dataclass
class RosCollectConfig:
    """mover: the bounds and the hold; stale_after [s]: zero velocity when no joint state came for
    this long; give_up_after [s]: stale this long ends the collection; config_timeout [s]: to reach
    and hold one configuration; start_timeout [s]: for the first joint state and image; world_file:
    start the simulator on this world (None: a robot already publishes the topics); sim: extra sim
    node parameters; camera_rate, joint_state_rate [Hz] of that simulator; log_dir: its log;
    part_clearance [px]: edge sites this near another part are left out (0: none; :data:`PART_CLEARANCE`)."""

    mover: MoverSettings = field(default_factory=MoverSettings)
    stale_after: float = 0.3
    give_up_after: float = 10.0
    config_timeout: float = 120.0
    start_timeout: float = 60.0
    world_file: str | None = None
    params_file: str | None = None
    sim: dict[str, object] = field(default_factory=dict)
    camera_rate: float = 10.0
    joint_state_rate: float = 100.0
    log_dir: str | None = None
    domain_id: int | None = None  # with world_file: None draws a free domain; without: the environment's
    part_clearance: float = 0.0  # [px] ObservationRecorder's (PART_CLEARANCE for a second pass)


class _Driver:
    """The client node: latest joint state, image and ground truth; publishes the commands."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Image, JointState
        from std_msgs.msg import Float64MultiArray

        from par4_runtime.joint_command import JointCommandCdr
        from par4_runtime.joint_states import joints_from_msg
        from par4_runtime.stamps import stamp_ns
        from par4_vision.messages import image_from_msg

        self._rclpy, self._joints_from_msg, self._stamp_ns = rclpy, joints_from_msg, stamp_ns
        self._image_from_msg = image_from_msg  # the vision node's rule: mono8/16, bgr8, rgb8 -> grey
        self.Float64MultiArray = Float64MultiArray
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("par4_calibrate_collect", context=self.context)
        sensor = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.node.create_publisher(Float64MultiArray, names.SERVO_COMMANDS, reliable)
        self.pub_stamped = self.node.create_publisher(JointState, names.SERVO_COMMANDS_STAMPED, reliable)
        self._command_stamped = JointCommandCdr()
        self._data_stamp_ns = 0  # stamp of the newest joint state (the data a command comes from)
        self.joint: tuple[float, np.ndarray] | None = None  # (stamp [s], readings), the newest not yet used
        self.last_joint_wall: float | None = None
        self.refused = ""
        self.image: tuple[float, np.ndarray] | None = None
        self.image_refused = ""
        self.pose: tuple[float, np.ndarray] | None = None
        self.node.create_subscription(JointState, names.JOINT_STATES, self._on_joints, sensor)
        self.node.create_subscription(Image, names.IMAGE, self._on_image, sensor)
        self.node.create_subscription(PoseStamped, names.GROUND_TRUTH_POSE, self._on_pose, sensor)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands_sent = 0
        self.stop = stop

    def _stamp(self, header) -> float:
        """The message's stamp [s]; an unstamped message (0) gets its receive time, on the host's
        monotonic clock (then every topic should be unstamped, or the hold and the image disagree)."""
        ns = self._stamp_ns(header.stamp)
        return ns * 1e-9 if ns > 0 else time.monotonic()

    def _on_joints(self, msg) -> None:
        q, why = self._joints_from_msg(msg)
        if q is None:
            self.refused = why
            return
        self.joint = (self._stamp(msg.header), q)
        self.last_joint_wall = time.monotonic()
        self._data_stamp_ns = self._stamp_ns(msg.header.stamp) or self.node.get_clock().now().nanoseconds

    def _on_image(self, msg) -> None:
        img, why = self._image_from_msg(msg)
        if img is None:
            self.image_refused = why
            return
        self.image = (self._stamp(msg.header), np.array(img))  # its own pixels, not a view of the message

    def _on_pose(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.pose = (self._stamp(msg.header), np.array([p.x, p.y, p.z, 2.0 * math.atan2(o.z, o.w)]))

    def spin(self, timeout: float = 0.01) -> None:
        """Take what came for up to ``timeout`` s; CollectionInterruptedError once a stop was asked."""
        if self.stop is not None and self.stop.is_set():
            raise CollectionInterruptedError("stop asked")
        self.executor.spin_once(timeout_sec=timeout)

    def command(self, qdot: np.ndarray) -> None:
        stamp = self._data_stamp_ns or self.node.get_clock().now().nanoseconds
        self.pub_stamped.publish(self._command_stamped.encode(stamp, qdot))
        self.pub.publish(self.Float64MultiArray(data=[float(v) for v in qdot]))
        self.commands_sent += 1

    def zero(self, times: int = 1) -> None:
        for _ in range(times):
            self.command(np.zeros(4))

    def close(self) -> None:
        try:
            self.zero(3)
            end = time.monotonic() + 0.2  # let the zeros go out before the node goes
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.02)
        finally:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self._rclpy.try_shutdown(context=self.context)


def _start_sim(config: RosCollectConfig, log_dir: Path):
    from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, ros_args
    from par4_runtime.ros_env import free_domain_id, ros_env

    domain = config.domain_id if config.domain_id is not None else free_domain_id()
    env = ros_env(domain_id=domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")})
    params: dict[str, object] = {
        "world_file": str(config.world_file), "mode": "realtime", "camera_rate": config.camera_rate,
        "joint_state_rate": config.joint_state_rate, "publish_markers": False,
        **({"params_file": config.params_file} if config.params_file else {}), **config.sim,
    }
    group = ProcessGroup()
    group.add(NodeProcess("calibrate_sim", [find_executable("sim_node"), *ros_args(params)], env, log_dir))
    return group


def collect_over_ros(model: Par4Params, q_model: np.ndarray, config: RosCollectConfig | None = None,
                     tracker: dict | None = None, progress: Callable[[int, int, str], None] | None = None,
                     on_command: Callable[[np.ndarray], None] | None = None,
                     images: str | Path | None = None, stop: threading.Event | None = None) -> Observations:
    """Drive through the model's joint configurations q_model (M, 4) [rad] and track each still
    image (module docstring) -> Observations (X_true when a ground truth pose is published).
    on_command: called with every command published; images: also write the still images there
    (:meth:`~par4_bringup.calibration_collect.ObservationRecorder.save_images`); stop: once set,
    the collection ends at the driver's next spin. Raises CollectError, CollectionInterruptedError."""
    config = config or RosCollectConfig()
    q_model = np.asarray(q_model, dtype=float)
    lo, hi = model.joint_limits
    bad = [k for k, q in enumerate(q_model) if np.any(q < lo) or np.any(q > hi) or not np.isfinite(q).all()]
    if bad:
        raise CollectError(f"configurations {[k + 1 for k in bad]} are outside the model's joint limits")
    limit = model.hardware_limits.max_joint_velocity
    if config.mover.max_velocity > limit:
        raise CollectError(f"max velocity {config.mover.max_velocity:g} rad/s is over the robot's "
                           f"hardware_limits.max_joint_velocity {limit:g} rad/s")
    recorder = ObservationRecorder(model, tracker, keep_images=images is not None,  # bad settings: before any process
                                   part_clearance=config.part_clearance)
    group = None
    if config.world_file:
        log_dir = Path(config.log_dir) if config.log_dir else Path(os.getcwd()) / "calibrate_logs"
        group = _start_sim(config, log_dir)
    try:
        driver = _Driver(stop)
    except BaseException:
        if group is not None:
            group.stop(timeout=8.0)
        raise
    M = len(q_model)

    def send(qdot: np.ndarray) -> None:
        driver.command(qdot)
        if on_command is not None:
            on_command(qdot)

    def check_sim() -> None:
        if group is not None and group.dead():
            n = group.dead()[0]
            raise CollectError(f"the simulator exited ({n.returncode()}, see {n.log_path})")

    try:
        end = time.monotonic() + config.start_timeout
        while driver.joint is None or driver.image is None:
            check_sim()
            if time.monotonic() > end:
                missing = [t for t, v in ((names.JOINT_STATES, driver.joint), (names.IMAGE, driver.image)) if v is None]
                why = "; ".join(w for w in (driver.refused, driver.image_refused) if w)
                raise CollectError(f"nothing on {', '.join(missing)} within {config.start_timeout:g} s"
                                   + (f" (refused: {why})" if why else ""))
            driver.spin(0.05)
        mover = JointMover(config.mover)
        for k, qm in enumerate(q_model):
            target = model.encoders_from_joints(qm)
            q_rec, image, image_stamp = _reach_and_hold(driver, mover, target, f"configuration {k + 1} of {M}",
                                                        config, send, check_sim)
            n_valid = recorder.add(image, q_rec, _pose_at(driver, image_stamp))
            if progress:
                err = np.degrees(np.abs(q_rec - target).max())
                progress(k + 1, M, f"{n_valid} of 8 edges (reached within {err:.4f} deg)")
        obs = recorder.observations({"source": "ROS topics + tracker", "world": config.world_file or "robot topics"})
        if images is not None:
            recorder.save_images(images)
        return obs
    finally:
        try:
            driver.close()
        finally:
            if group is not None:
                group.stop(timeout=8.0)


def _reach_and_hold(driver: _Driver, mover: JointMover, target: np.ndarray, where: str, config: RosCollectConfig,
                    send: Callable[[np.ndarray], None],
                    check_sim: Callable[[], None]) -> tuple[np.ndarray, np.ndarray, float]:
    """Drive to ``target`` (a command per joint state, zero velocity while the readings are stale),
    hold still, take the image -> (readings, image, its stamp [s]); CollectError naming ``where``."""
    mover.set_target(target)
    deadline = time.monotonic() + config.config_timeout
    last_step = -math.inf
    stale_since: float | None = None
    error = np.full(4, np.nan)
    while True:
        check_sim()
        now = time.monotonic()
        if now > deadline:
            raise CollectError(f"{where} not reached and held within {config.config_timeout:g} s "
                               f"(error {np.abs(error).max():.3g} rad)")
        if driver.last_joint_wall is None or now - driver.last_joint_wall > config.stale_after:
            if stale_since is None:
                stale_since = now
                mover.stop()
            if now - stale_since > config.give_up_after:
                why = f" (refused: {driver.refused})" if driver.refused else ""
                raise CollectError(f"no joint_states for {config.give_up_after:g} s at {where}{why}")
            if now - last_step >= 0.05:
                send(np.zeros(4))
                last_step = now
            driver.spin(0.01)
            continue
        stale_since = None
        if driver.joint is not None and now - last_step >= 0.005:
            t, q = driver.joint
            driver.joint = None
            step = mover.step(q, t)
            error = step.error
            send(step.qdot)
            last_step = now
            if step.still:
                shot = _take_still(driver, t, q, send, config, deadline, check_sim)
                if shot is not None:
                    return shot
                mover.set_target(target)  # it moved during the hold: hold again
        driver.spin(0.01)


def _take_still(driver: _Driver, still_at: float, q_still: np.ndarray,
                send: Callable[[np.ndarray], None], config: RosCollectConfig, deadline: float,
                check_sim: Callable[[], None]) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Hold (zero velocity on every joint state) until an image stamped after ``still_at`` comes ->
    (the joint readings then, the image, its stamp [s]), or None when a reading left the hold's spread."""
    tol = config.mover.still_tolerance
    q_last = q_still
    while time.monotonic() < deadline:
        check_sim()
        if driver.last_joint_wall is None or time.monotonic() - driver.last_joint_wall > config.stale_after:
            send(np.zeros(4))
            return None
        if driver.joint is not None:
            q_last = driver.joint[1]
            driver.joint = None
            send(np.zeros(4))
            if np.max(np.abs(q_last - q_still)) > tol:
                return None
        if driver.image is not None and driver.image[0] >= still_at:
            return q_last, driver.image[1], driver.image[0]
        driver.spin(0.01)
    return None


def _pose_at(driver: _Driver, stamp: float, wait: float = 1.0) -> np.ndarray | None:
    """The ground truth pose stamped at or after ``stamp`` (the sim publishes one with each image),
    waiting up to ``wait`` s for it; None when none is published (a real robot)."""
    if driver.pose is None:
        return None
    end = time.monotonic() + wait
    while driver.pose[0] < stamp and time.monotonic() < end:
        driver.spin(0.01)
    return driver.pose[1] if driver.pose[0] >= stamp else None
