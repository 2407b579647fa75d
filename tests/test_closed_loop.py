"""The whole loop, as separate processes on real topics: sim -> vision -> servo -> sim.

- both seed scenarios converge in lockstep through rendered images and the vision node;
- in the pure rotation the edges of legs 3 and 4 (on the C4 part) stay near their goal;
- killing the vision process makes the servo halt the robot within its watchdog time, and a
  restarted vision node lets the run converge;
- the bag of a run replays into a fresh servo node, which answers with the recorded commands.
"""

from __future__ import annotations

import math
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from par4_bag.decode import deserialize
from par4_bag.reader import open_bag
from par4_bringup.demo import DemoConfig, run_demo
from par4_bringup.node_config import node_process
from par4_description import names
from par4_interfaces.msg import LegEdges, ServoStatus
from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, prepare_restart, ros_args, wait_for
from par4_runtime.ros_env import ros_env
from par4_sim.testing import SLOW_REALTIME_SIM

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def statuses(bag: Path) -> list[ServoStatus]:
    b = open_bag(bag)
    return [deserialize(m.type_name, m.data) for m in b.messages(["/" + names.SERVO_STATUS])]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """One lockstep run per seed scenario (shared by the tests below)."""
    out = tmp_path_factory.mktemp("runs")
    return {
        s: run_demo(DemoConfig(scenario=s, mode="lockstep", timeout=150.0, output=str(out), quiet=True, report=False))
        for s in ("rotation", "general")
    }


@pytest.mark.parametrize("scenario", ["rotation", "general"])
def test_seed_scenario_converges_through_the_vision_node(runs, scenario):
    r = runs[scenario]
    assert r.outcome in ("converged", "settled"), r
    assert not r.dead_processes, r
    # From 20 deg (and 150 mm in the general scenario) to the goal, measured on the ground truth
    # (s* taught by showing: measured 0.008 mm / 0.003 deg and 0.05 mm / 0.006 deg).
    assert r.position_error_mm < 0.1, r
    assert r.theta_error_deg < 0.01, r
    assert r.final_error_norm < 1e-3, r


def test_model_goal_stops_at_the_vision_bias(tmp_path):
    """With s* from the model, the tracker's sub-pixel bias is not cancelled: the pose error stays
    at a few tenths of a mm along the optical axis (measured 0.34 mm), but the loop still settles."""
    r = run_demo(DemoConfig(scenario="general", goal_source="model", timeout=150.0, output=str(tmp_path),
                            quiet=True, report=False))
    assert r.outcome in ("converged", "settled"), r
    assert r.position_error_mm < 1.0 and r.theta_error_deg < 0.1, r


def test_rotation_leaves_the_edges_of_legs_3_and_4_near_their_goal(runs):
    st = statuses(Path(runs["rotation"].run_dir) / "bag")
    servoing = [s for s in st if s.state == ServoStatus.STATE_SERVOING]
    assert len(servoing) > 50
    e = np.array([s.edge_error_sq for s in servoing])  # (n, 8) leg-major
    legs12, legs34 = e[:, :4].max(), e[:, 4:].max()
    assert legs12 > 2e-5  # legs 1 and 2 start far from their goal (peak measured: 6.5e-5)
    assert legs34 < 5e-3 * legs12, (legs12, legs34)


def test_the_bag_holds_the_run_from_its_first_frame(runs):
    bag = open_bag(Path(runs["rotation"].run_dir) / "bag")
    first = {}
    for topic in ("/" + names.IMAGE, "/" + names.SERVO_STATUS):
        m = next(iter(bag.messages([topic])))
        stamp = deserialize(m.type_name, m.data).header.stamp
        first[topic] = stamp.sec * 10**9 + stamp.nanosec
    # Lockstep frame 0 waits for the recorder (and 2 s for every subscription to match): the bag
    # starts with the run. DDS matching of the servo's status publisher with the recorder is not
    # observable from here; allow 25 frames (0.1 s) of it (measured: 0, and 106 frames with 1 s).
    assert 0 <= first["/" + names.SERVO_STATUS] - first["/" + names.IMAGE] <= 100_000_000, first


class _Listener:
    """Commands and statuses with their receive times, in this process."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("par4_loop_test", context=self.context)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.commands: list[tuple[float, np.ndarray]] = []
        self.edges: list[float] = []
        self.status: list[ServoStatus] = []
        self.joints: list[tuple[float, np.ndarray]] = []
        self.node.create_subscription(Float64MultiArray, names.SERVO_COMMANDS, self._cmd, qos)
        self.node.create_subscription(LegEdges, names.LEG_EDGES, self._edges, qos)
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, self._status, qos)
        self.node.create_subscription(JointState, names.JOINT_STATES, self._joints, qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:
                return

    def _cmd(self, m) -> None:
        with self.lock:
            self.commands.append((time.monotonic(), np.array(m.data)))

    def _edges(self, m) -> None:
        with self.lock:
            self.edges.append(time.monotonic())

    def _status(self, m) -> None:
        with self.lock:
            self.status.append(m)

    def _joints(self, m) -> None:
        with self.lock:
            self.joints.append((time.monotonic(), np.array(m.velocity)))

    def close(self) -> None:
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


def _node(name: str, params: dict, log_dir: Path) -> NodeProcess:
    """The node as `par4 demo --mode realtime` runs it, ``params`` on top."""
    return node_process(name, params, log_dir, ros_env())


# the law commanding or at the goal (a held cycle reports ||e|| 0, a stalled one is not reaching)
_REACHING = (ServoStatus.STATE_SERVOING, ServoStatus.STATE_CONVERGED, ServoStatus.STATE_SETTLED)


def test_killed_vision_halts_the_robot_and_a_restarted_one_resumes(tmp_path):
    watchdog = 0.1  # the realtime files' 0.05 s, doubled: a busy test machine delays edges by tens of ms
    goal = [0.1, -0.1, -0.85, 20.0]
    listener = _Listener()
    group = ProcessGroup()
    try:
        group.add(_node("servo", {"goal_pose": goal, "watchdog_timeout": watchdog}, tmp_path))
        group.add(_node("vision", {}, tmp_path))
        group.add(_node("sim", {**SLOW_REALTIME_SIM, "max_command_age": watchdog}, tmp_path))

        def moving() -> bool:
            with listener.lock:
                return sum(np.abs(c).max() > 1e-3 for _, c in listener.commands[-20:]) >= 10

        assert wait_for(moving, timeout=60.0), [n.log_text()[-2000:] for n in group.nodes]
        vision = next(n for n in group.nodes if n.name == "vision")
        t_kill = time.monotonic()
        vision.send(signal.SIGKILL)
        vision.proc.wait(timeout=5.0)
        time.sleep(1.0)
        with listener.lock:
            # The last edges this listener saw (the kill time if its subscription has not matched yet).
            last_edges = max([t for t in listener.edges if t <= t_kill + 0.05], default=t_kill)
            after = [(t, c) for t, c in listener.commands if t > last_edges]
            held = [s for s in listener.status if s.state == ServoStatus.STATE_HOLDING]
        # The halt: the zeros after the last non-zero command (a zero before it, the servo holding
        # for a moment on a loaded machine while the vision still ran, is not the watchdog's).
        last_moving = max((t for t, c in after if c.any()), default=-np.inf)
        halt = [t for t, c in after if t > last_moving]
        assert halt, "no zero command after the vision was killed"
        # The watchdog answers within its timeout (plus one timer period and delivery), and the robot
        # stays halted: no non-zero command after that.
        assert halt[0] - last_edges < watchdog + 0.15, halt[0] - last_edges
        first_zero = halt[0]
        assert any("edges" in s.reason for s in held), [s.reason for s in held[-3:]]

        def joints_still() -> bool:  # the simulator obeys: joint velocities at zero
            with listener.lock:
                later = [v for t, v in listener.joints if t > first_zero + 0.2]
            return len(later) >= 10 and all(np.abs(v).max() < 1e-9 for v in later[-10:])

        assert wait_for(joints_still, timeout=10.0), "joints still moving (or no joint_states)"
        assert prepare_restart(lambda: listener.node.count_publishers(names.LEG_EDGES) == 0)
        group.add(_node("vision", {}, tmp_path))

        def settled() -> bool:
            with listener.lock:
                recent = [s for s in listener.status[-50:] if s.state in _REACHING]
            return len(recent) >= 20 and max(s.error_norm for s in recent) < 1e-3

        assert wait_for(settled, timeout=90.0, period=0.2), [n.log_text()[-2000:] for n in group.nodes]
    finally:
        group.stop(timeout=8.0)
        listener.close()


def test_bag_replays_into_a_fresh_servo_with_the_recorded_commands(runs, tmp_path):
    run = runs["general"]
    bag = Path(run.run_dir) / "bag"
    recorded = {(s.header.stamp.sec, s.header.stamp.nanosec): np.array(s.joint_velocities) for s in statuses(bag)}
    listener = _Listener()
    goal = {"goal_edges_file": str(Path(run.run_dir) / "goal_edges.yaml"), "watchdog_timeout": 0.5,
            "edge_clock": "joints"}  # the bag's stamps: the edges' age by the replayed joint states
    # the node's defaults and the run's goal file: each edges message answered, as the recording servo did
    servo = NodeProcess("servo", [find_executable("servo_node"), *ros_args(goal)], ros_env(), tmp_path).start()
    try:
        replay = subprocess.run(
            [find_executable("par4"), "replay", str(bag), "--topics", "/" + names.JOINT_STATES, "/" + names.LEG_EDGES,
             "--no-keys", "--wait-subscribers", "20", "--rate", "0.25"],
            env=ros_env(), capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert replay.returncode == 0, replay.stderr[-2000:]
        wait_for(lambda: False, timeout=1.0)
    finally:
        servo.stop()
        listener.close()
    with listener.lock:
        answers = {(s.header.stamp.sec, s.header.stamp.nanosec): np.array(s.joint_velocities) for s in listener.status}
    common = [k for k in answers if k in recorded]
    assert len(common) > 0.9 * min(len(answers), len(recorded)), (len(common), len(answers), len(recorded))
    same = [k for k in common if np.allclose(answers[k], recorded[k], rtol=1e-9, atol=1e-12)]
    # Each command depends only on the edges and the joint state paired with them: replayed with
    # the same pairing, the fresh servo must answer (almost) every frame exactly as recorded. The
    # replay runs at a quarter speed: two topics have no mutual order in DDS, and at full speed a
    # joint state sometimes reached the fresh servo after the edges it belongs to (each frame waits
    # joint_sync_timeout for it). A servo behind the replay (a loaded host) must take every joint
    # state waiting before it pairs: beside four busy processes, 1414 of 1414 frames as recorded,
    # against 1321 when it takes one joint state per wake-up (80-96 % in clean-clone CI runs).
    assert len(same) >= 0.99 * len(common), (len(same), len(common))
    moving = [k for k in same if np.abs(recorded[k]).max() > 1e-3]
    assert len(moving) > 100
    assert math.isfinite(float(np.abs(np.array([answers[k] for k in common])).max()))


def test_the_bag_holds_the_goal_and_reprocessing_it_gives_the_recorded_commands(runs):
    """The taught goal reaches the bag (servo/desired_edges and its q* on servo/desired_joints), and
    `par4 reprocess --stage servo` with it gives the recorded commands."""
    from par4_bringup.reprocess import run as reprocess

    run = runs["general"]
    bag = open_bag(Path(run.run_dir) / "bag")
    desired = [deserialize(m.type_name, m.data) for m in bag.messages(["/" + names.SERVO_DESIRED_EDGES])]
    assert desired and all(d.edges == desired[0].edges for d in desired)
    result = reprocess(bag, "servo")
    assert any(names.SERVO_DESIRED_EDGES in n for n in result.notes), result.notes
    assert result.matched > 100 and result.overall["state agrees [%]"] == 100.0
    # As in the replay above: a frame whose joint state reached the live servo after its edges was
    # paired with the one before; every other frame gives the very same command.
    assert result.overall["same command (1e-9 rad/s) [%]"] >= 98.0, result.overall


def test_ctrl_c_stops_the_demo_and_keeps_a_readable_bag(tmp_path):
    demo = subprocess.Popen(
        [find_executable("par4"), "demo", "--scenario", "general", "--output", str(tmp_path), "--no-report"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ros_env(),
    )  # fmt: skip
    lines: list[str] = []
    assert demo.stdout is not None
    for line in demo.stdout:  # progress lines: wait until the servo is running
        lines.append(line)
        if "state servoing" in line:
            break
    demo.send_signal(signal.SIGINT)
    rest, _ = demo.communicate(timeout=60)
    out = "".join(lines) + rest
    assert demo.returncode == 1, out
    assert "outcome: interrupted" in out, out
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    bag = open_bag(run_dir / "bag")
    assert (run_dir / "bag" / "metadata.yaml").is_file()
    assert bag.topic("/" + names.SERVO_STATUS).count > 0 and bag.topic("/" + names.IMAGE).count > 0
    # Every node was stopped: none is left on this run's domain.
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(run_dir) not in ps, ps
