"""The processes of a `par4 demo` run: each node's parameters, starting and stopping them, and
watching the run from this process until its outcome is decided."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from par4_bag.recorder_params import par4_topics
from par4_bringup.demo_args import DemoConfig, pose_deg, servo_rt_priority, view_rt_priority
from par4_bringup.demo_summary import STATE_NAMES
from par4_bringup.foxglove_view import VIEW_NICENESS
from par4_bringup.node_config import load_node_parameters
from par4_bringup.outcome_watch import OutcomeWatch
from par4_description import names
from par4_description.params import Par4Params
from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, ros_args
from par4_runtime.ros_main import REALTIME_PRIORITY
from par4_runtime.ros_spin import DirectSpinner
from par4_runtime.stamps import stamp_ns
from par4_sim.node_params import realtime_joint_state_rate

__all__ = ["DemoMonitor", "EXECUTABLES", "WORLD_CHECKS", "node_parameters", "start_nodes", "stop_nodes",
           "view_image_every", "watch_run"]

# A world unlike the model: the model is not calibrated to it, so the checks of the edges against
# the joints must allow its errors (at `par4 world`'s default magnitudes the true edges are up to
# 62 mm from the predicted arm end and the leg directions up to 45 mm from closing; the defaults are
# for a calibrated model, par4_vision.config.TrackerConfig), and so must the tracker's distance from
# its prediction before it re-initialises a leg: the true edges of 20 drawn worlds (k1 = 0) at the
# general goal and 60 random poses are up to 34.3 px from the model's predicted lines at the axis
# ends (99th percentile 30.3 px, median 12.1 px; the default 15 px re-initialises such legs at every
# frame). A re-initialisation must then search as far (the default +-20 px misses such a leg): with
# the twin bar of the parallelogram 40-60 px away, the search tells the two apart by the pair
# (par4_vision.init_search), not by which is nearer the prediction. The goal captured there leaves out
# a leg 2 or 3 whose edge fit is far rougher than the image's other edges (goal_max_spread_ratio,
# par4_servo.goal.rough_legs): over 946 edges taught at 119 goals in 20 drawn worlds (k1 = 0) the
# ratio to the goal's median edge is 11.4 at the 99.5th percentile, legs 2 and 3 at most 10.2 but one
# (50.5: a leg 39 px long, tracked with a path-dependent 0.07-0.51 px error, the servo settling 1.48 mm off).
WORLD_CHECKS: dict[str, dict[str, object]] = {
    "vision": {"tracker.max_arm_error": 0.075, "tracker.max_closure_error": 0.07, "tracker.max_prediction_gap": 40.0,
               "tracker.init_search_range": 40.0},
    "servo": {"max_closure_error": 0.07, "goal_max_spread_ratio": 20.0, "rough_edge_ratio": 2.0},
}
def node_parameters(config: DemoConfig, params: Par4Params, start: np.ndarray, goal: np.ndarray, bag: Path,
                    goal_file: Path | None = None):
    """The ROS parameters of each node for this run (written to run.json as they were used): the files
    the launch file uses (:func:`par4_bringup.node_config.load_node_parameters`), then this run's
    options as explicit overrides."""
    nodes = load_node_parameters(config.mode)
    common: dict[str, object] = {"params_file": config.params_file} if config.params_file else {}
    for values in nodes.values():
        values.update(common)
    nodes["sim"].update(camera_rate=float(config.camera_rate), initial_pose=pose_deg(start),
                        noise_sigma=float(config.noise))  # rclpy refuses an int for a double
    if config.mode == "realtime":
        nodes["sim"]["joint_state_rate"] = realtime_joint_state_rate(config.camera_rate)
    if config.mode == "lockstep":
        if config.record:  # servo/status: the files' subscribers and this process's monitor
            nodes["sim"]["min_status_subscribers"] = int(nodes["sim"].get("min_status_subscribers", 1)) + 1
        else:  # no recorder to wait for
            nodes["sim"].update(min_image_subscribers=1, min_status_subscribers=1, lockstep_start_delay=0.0)
    servo = nodes["servo"]
    if goal_file is not None:
        servo.pop("goal_pose", None)  # a goal pose would win over the file
        servo["goal_edges_file"] = str(goal_file)
    else:
        servo["goal_pose"] = pose_deg(goal)
    servo["feature_space"] = config.feature_space
    nodes["recorder"].update(
        output_dir=str(bag),
        topics=par4_topics(),  # subscribe before the other nodes start: the bag holds the run from frame 0
        custom_data="goal=" + " ".join(f"{v:.9g}" for v in pose_deg(goal)),
        image_every=config.record_image_every,
    )
    if config.view_port is not None:
        nodes["view"] = {"port": config.view_port, "image_every": view_image_every(config),
                         "image_scale": config.view_image_scale, "niceness": view_niceness(config)}
        if rt := view_rt_priority(config):
            nodes["view"][REALTIME_PRIORITY] = rt
        if config.mode == "lockstep":  # the simulator's /clock, as the files give the other nodes
            nodes["view"]["use_sim_time"] = True
    if config.mode == "realtime" and config.rt_priority:
        for name in ("sim", "vision"):
            nodes[name][REALTIME_PRIORITY] = config.rt_priority
        nodes["servo"][REALTIME_PRIORITY] = servo_rt_priority(config.rt_priority)
    for name, extra in config.extra.items():
        nodes.setdefault(name, {}).update(extra)
    return nodes


def view_image_every(config: DemoConfig) -> int:
    """One image in how many the view sends (:attr:`DemoConfig.view_image_every`)."""
    if config.view_image_every is not None:
        return config.view_image_every
    if config.mode != "realtime":
        return 1
    return max(1, math.ceil(config.camera_rate / VIEW_FULL_RATE - 1e-9))


def view_niceness(config: DemoConfig) -> int:
    """The view node's nice value (:attr:`DemoConfig.view_niceness`)."""
    if config.view_niceness is not None:
        return config.view_niceness
    return 0 if config.mode == "realtime" and config.rt_priority > 0 else VIEW_NICENESS


VIEW_FULL_RATE = 100.0  # Hz: realtime camera rates up to this send every image to the view by default

EXECUTABLES = {"recorder": "recorder_node", "servo": "servo_node", "vision": "vision_node", "sim": "sim_node",
               "view": "view_node"}


class DemoMonitor:
    """Subscribes to servo/status and ground_truth/pose in this process (its own context), feeding
    ``watch`` with every status."""

    def __init__(self, watch: OutcomeWatch) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from par4_interfaces.msg import ServoStatus

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("par4_demo_monitor", context=self.context)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.last_status = None
        self.first_stamp: float | None = None
        self.status_time = 0.0
        self.count = 0
        self.watch = watch
        self.pose: np.ndarray | None = None
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, self._on_status, qos)
        self.node.create_subscription(PoseStamped, names.GROUND_TRUTH_POSE, self._on_pose, qos)
        self.spinner = DirectSpinner(self.node)  # a status and a pose per frame: the cheap path
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def loop_ready(self) -> bool:
        """The servo and the vision are up: their status and edges publishers are on the graph."""
        return self.node.count_publishers(names.SERVO_STATUS) > 0 and self.node.count_publishers(names.LEG_EDGES) > 0

    def _spin(self) -> None:
        try:
            self.spinner.spin()  # until the context shuts down (close)
        except Exception:  # context shut down while spinning
            return

    def _on_status(self, msg) -> None:
        t = stamp_ns(msg.header.stamp) * 1e-9
        with self.lock:
            if self.first_stamp is None:
                self.first_stamp = t
            self.status_time = t - self.first_stamp
            self.last_status = msg
            self.count += 1
            self.watch.update(self.status_time, int(msg.state), msg.reason, msg.reasons)

    def _on_pose(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        theta = 2.0 * math.atan2(o.z, o.w)
        with self.lock:
            self.pose = np.array([p.x, p.y, p.z, theta])

    def close(self) -> None:
        self._rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)
        if not self.thread.is_alive():
            self.spinner.destroy()


def start_nodes(config: DemoConfig, nodes: dict, env: dict[str, str], logs: Path, group: ProcessGroup,
                loop_ready: Callable[[], bool] | None = None) -> None:
    """Start the run's nodes into ``group`` (which the caller stops, whatever happens here): the view
    first, then the recorder (given 1 s to subscribe before the data starts), the servo, the vision
    and the simulator last. In realtime the simulator starts once ``loop_ready()`` says the servo and
    the vision are up (:func:`wait_for_loop`): a camera that starts before them would only fill the
    bag with frames no one answers, and on a loaded machine the vision's start-up can take longer
    than the demo's hold limit."""
    order = ["recorder", "servo", "vision", "sim"] if config.record else ["servo", "vision", "sim"]
    order = (["view"] if "view" in nodes else []) + order
    for node_name in order:
        if node_name == "sim" and config.mode == "realtime" and loop_ready is not None:
            wait_for_loop(loop_ready, group)
        argv = [find_executable(EXECUTABLES[node_name]), *ros_args(nodes[node_name])]
        nice = 0
        if node_name == "recorder":
            nice = config.recorder_niceness if config.recorder_niceness is not None else (
                10 if config.mode == "realtime" and config.rt_priority == 0 else 0)
        group.add(NodeProcess(node_name, argv, env, logs, niceness=nice))
        if node_name == "recorder":
            time.sleep(1.0)  # let it subscribe before the data starts


LOOP_START_TIMEOUT = 60.0  # s: the longest wait for the servo and the vision before the sim starts


def wait_for_loop(ready: Callable[[], bool], group: ProcessGroup, timeout: float = LOOP_START_TIMEOUT,
                  period: float = 0.1) -> bool:
    """Wait until ``ready()`` (the servo and the vision are up), a started node has died (the run
    then ends on it) or ``timeout`` s have passed (the run starts all the same) -> ready."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ready():
            return True
        if group.dead():
            return False
        time.sleep(period)
    return bool(ready())


def stop_nodes(group: ProcessGroup) -> dict[str, int | None]:
    """Stop the servo first (the simulator then holds the robot), the recorder last -> exit codes."""
    order = [n for name in ("servo", "vision", "sim", "recorder") for n in group.nodes if n.name == name]
    return group.stop(timeout=8.0, order=order)


def watch_run(config: DemoConfig, group: ProcessGroup, monitor: DemoMonitor, watch: OutcomeWatch,
              interrupted: threading.Event, t0: float, say) -> tuple[str, str]:
    """Print progress every 0.5 s until the outcome is decided -> (outcome, reason): the servo's
    (``watch``), a node that exited, Ctrl-C or SIGTERM, or the timeout."""
    outcome, reason = "timeout", f"goal not reached within {config.timeout:g} s"
    last_print = 0.0
    while True:
        now = time.monotonic() - t0
        dead = group.dead()
        if dead:
            return "failed", "process exited: " + ", ".join(f"{n.name} ({n.returncode()}, see {n.log_path})"
                                                            for n in dead)
        if interrupted.is_set():
            return "interrupted", "Ctrl-C or SIGTERM: robot stopped, bag kept"
        with monitor.lock:
            status, t_status, decided = monitor.last_status, monitor.status_time, watch.result
        if decided is not None:
            return decided
        if now > config.timeout:
            with monitor.lock:
                end = watch.at_end()
            return end if end is not None else (outcome, reason)
        if now - last_print >= 0.5:
            last_print = now
            if status is None:
                say(f"  wall {now:6.1f} s  waiting for the servo...")
            else:
                say(f"  t {t_status:7.3f} s  ||e|| {status.error_norm:.3e}  "
                    f"state {STATE_NAMES.get(status.state, status.state):9s} {status.reason}".rstrip())
        time.sleep(0.02)
