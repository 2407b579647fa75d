"""Old frames never make commands: the vision stopped (SIGSTOP) for 300 ms in a realtime run, then
resumed with a queue of old images; the servo refuses the edges older than its watchdog time by
their stamp (``edge_clock: joints``) and commands only from fresh frames."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from par4_description import names
from par4_interfaces.msg import ServoStatus
from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env
from par4_sim.testing import SLOW_REALTIME_SIM

pytestmark = [pytest.mark.ros, pytest.mark.slow]


class _Statuses:
    """servo/status with its receive time (wall clock, the realtime stamps' clock)."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("par4_stale_test", context=self.context)
        self.lock = threading.Lock()
        self.got: list[tuple[float, ServoStatus]] = []
        qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, self._on, qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on(self, m: ServoStatus) -> None:
        with self.lock:
            self.got.append((time.time(), m))

    def _spin(self) -> None:
        while rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:
                return

    def close(self) -> None:
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


def _node(name: str, params: dict, log_dir: Path) -> NodeProcess:
    exe = {"sim": "sim_node", "vision": "vision_node", "servo": "servo_node"}[name]
    return NodeProcess(name, [find_executable(exe), *ros_args(params)], ros_env(), log_dir)


def _age(t_recv: float, s: ServoStatus) -> float:
    return t_recv - (s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec)


def test_vision_stopped_300_ms_gives_no_command_from_old_frames(tmp_path):
    watchdog = 0.05
    listener = _Statuses()
    group = ProcessGroup()
    try:
        group.add(_node("servo", {"goal_pose": [0.1, -0.1, -0.85, 20.0], "watchdog_timeout": watchdog}, tmp_path))
        group.add(_node("vision", {}, tmp_path))
        group.add(_node("sim", {"mode": "realtime", **SLOW_REALTIME_SIM}, tmp_path))

        def moving() -> bool:
            with listener.lock:
                return sum(any(s.joint_velocities) for _, s in listener.got[-20:]) >= 10

        assert wait_for(moving, timeout=60.0), [n.log_text()[-2000:] for n in group.nodes]
        vision = next(n for n in group.nodes if n.name == "vision")
        t_stop = time.time()
        vision.send(signal.SIGSTOP)
        time.sleep(0.3)
        vision.send(signal.SIGCONT)

        def resumed() -> bool:  # after the old frames: commands again (on a loaded machine, a while)
            with listener.lock:
                return any(any(s.joint_velocities) for t, s in listener.got if t > t_stop + 0.5)

        moved_again = wait_for(resumed, timeout=30.0)
        with listener.lock:
            got = list(listener.got)
        # The frames stamped while the vision was stopped were answered late, and refused.
        old = [(t, s) for t, s in got if t_stop <= s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec <= t_stop + 0.2]
        assert old, "no status for the frames of the stopped window"
        stale = [s for _, s in old if "old by their stamp" in s.reason]
        assert stale, [s.reason for _, s in old[:5]]
        assert all(not any(s.joint_velocities) for s in stale)
        # No non-zero command from a frame older than the watchdog time when it was answered
        # (receive time here minus stamp; 50 ms of slack for the delivery to this listener).
        late_moves = [(round(_age(t, s) * 1e3, 1), s.reason) for t, s in got
                      if any(s.joint_velocities) and _age(t, s) > watchdog + 0.05]
        assert not late_moves, late_moves[:5]
        assert moved_again, "the loop did not resume"
    finally:
        group.stop(timeout=8.0)
        listener.close()
