"""A servo killed during a realtime run: the robot is held while it is gone, and the same servo
started again with the same parameters takes the loop back (SERVOING, the robot moving towards the
goal) without being told anything else: its goal comes from its parameters, its inputs from the
running sim and vision. Separate processes, real topics."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from par4_bringup.node_config import node_process
from par4_description import names
from par4_interfaces.msg import ServoStatus
from par4_runtime.processes import NodeProcess, ProcessGroup, prepare_restart, wait_for
from par4_runtime.ros_env import ros_env
from par4_sim.testing import SLOW_REALTIME_SIM

pytestmark = [pytest.mark.ros, pytest.mark.slow]

GOAL = [0.1, -0.1, -0.85, 20.0]
# the realtime files' 0.05 s, doubled on both sides: a busy test machine delays edges by tens of ms
WATCHDOG = 0.1
SERVO = {"goal_pose": GOAL, "watchdog_timeout": WATCHDOG}


class _Listener:
    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("par4_restart_test", context=self.context)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.commands: list[tuple[float, np.ndarray]] = []
        self.status: list[tuple[float, ServoStatus]] = []
        self.joints: list[tuple[float, np.ndarray]] = []
        self.node.create_subscription(Float64MultiArray, names.SERVO_COMMANDS,
                                      lambda m: self._add(self.commands, np.array(m.data)), qos)
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, lambda m: self._add(self.status, m), qos)
        self.node.create_subscription(JointState, names.JOINT_STATES,
                                      lambda m: self._add(self.joints, np.array(m.velocity)), qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _add(self, where: list, item) -> None:
        with self.lock:
            where.append((time.monotonic(), item))

    def _spin(self) -> None:
        while rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:
                return

    def moving_since(self, t0: float) -> bool:
        with self.lock:
            recent = [c for t, c in self.commands if t > t0][-20:]
        return sum(np.abs(c).max() > 1e-3 for c in recent) >= 10

    def close(self) -> None:
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


def _last_servoing_error(listener: _Listener, since: float) -> float:
    """||e|| of the newest SERVOING status received after ``since`` (a held cycle reports 0, which says
    nothing of the goal); inf if there is none."""
    with listener.lock:
        servoing = [s.error_norm for t, s in listener.status if t > since and s.state == ServoStatus.STATE_SERVOING]
    return servoing[-1] if servoing else float("inf")


def _node(name: str, params: dict, log_dir: Path) -> NodeProcess:
    """The node as `par4 demo --mode realtime` runs it, ``params`` on top."""
    return node_process(name, params, log_dir, ros_env())


def test_a_restarted_servo_takes_the_loop_back(tmp_path):
    listener = _Listener()
    group = ProcessGroup()
    try:
        group.add(_node("servo", SERVO, tmp_path))
        group.add(_node("vision", {"max_image_age": 0.03}, tmp_path))
        group.add(_node("sim", {**SLOW_REALTIME_SIM, "max_command_age": WATCHDOG}, tmp_path))
        assert wait_for(lambda: listener.moving_since(0.0), timeout=90.0), [n.log_text()[-2000:] for n in group.nodes]
        servo = next(n for n in group.nodes if n.name == "servo")
        servo.send(signal.SIGKILL)  # soon after the start: the goal is still far
        servo.proc.wait(timeout=5.0)
        t_kill = time.monotonic()
        e_at_kill = _last_servoing_error(listener, 0.0)

        def held() -> bool:  # no servo: the sim's command timeout stops the robot
            with listener.lock:
                later = [v for t, v in listener.joints if t > t_kill + 0.3]
            return len(later) >= 10 and all(np.abs(v).max() < 1e-9 for v in later[-10:])

        assert wait_for(held, timeout=10.0), "the robot kept moving without a servo"
        # dropped by the others within the profile's 3 s lease (Fast DDS's default would take 20 s)
        assert prepare_restart(lambda: listener.node.count_publishers(names.SERVO_STATUS) == 0, timeout=10.0)
        t_restart = time.monotonic()
        group.add(_node("servo", SERVO, tmp_path))
        assert wait_for(lambda: listener.moving_since(t_restart), timeout=90.0), group.nodes[-1].log_text()[-3000:]
        with listener.lock:
            after = [s for t, s in listener.status if t > t_restart]
        assert any(s.state == ServoStatus.STATE_SERVOING for s in after)
        assert e_at_kill > 1e-3  # the restarted servo had work to do, and it does it:
        assert wait_for(lambda: _last_servoing_error(listener, t_restart) < 0.5 * e_at_kill, timeout=60.0)
    finally:
        group.stop(timeout=8.0)
        listener.close()
