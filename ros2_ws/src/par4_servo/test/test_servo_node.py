"""The servo node as a process: lockstep answers, joint-state pairing, watchdog, refused inputs,
lost legs, singularity, saturation, joint limits, goals (topics, service, parameters)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from par4_description import load_params, model_edges, names
from par4_interfaces.msg import LegEdges, ServoStatus
from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env
from par4_servo.messages import arrays_to_edges, edges_to_arrays

pytestmark = pytest.mark.ros
PARAMS = load_params()
ALL = np.ones((4, 2), dtype=bool)
START = model_edges(PARAMS, None, PARAMS.start_pose)
GOAL_X = PARAMS.scenarios["general"]
GOAL_DEG = [float(GOAL_X[0]), float(GOAL_X[1]), float(GOAL_X[2]), math.degrees(GOAL_X[3])]
S = ServoStatus


class Harness:
    """Publishes joint states and edges like the simulator and the vision, collects the answers."""

    def __init__(self, namespace: str = "/") -> None:
        self.node = Node("servo_tester", namespace=namespace)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_edges = self.node.create_publisher(LegEdges, names.LEG_EDGES, qos)
        self.pub_joints = self.node.create_publisher(JointState, names.JOINT_STATES, qos)
        self.pub_goal_pose = self.node.create_publisher(PoseStamped, names.SERVO_GOAL_POSE, qos)
        self.pub_goal_edges = self.node.create_publisher(LegEdges, names.SERVO_GOAL_EDGES, qos)
        self.statuses: list[ServoStatus] = []
        self.commands: list[list[float]] = []
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, self.statuses.append, qos)
        self.node.create_subscription(Float64MultiArray, names.SERVO_COMMANDS,
                                      lambda m: self.commands.append(list(m.data)), qos)
        self.stamped: list[JointState] = []  # servo/commands_stamped
        self.node.create_subscription(JointState, names.SERVO_COMMANDS_STAMPED, self.stamped.append, qos)
        ns = namespace.rstrip("/")
        self.capture = self.node.create_client(Trigger, f"{ns}/servo_node/capture_goal")
        self.set_params_client = self.node.create_client(SetParametersAtomically,
                                                         f"{ns}/servo_node/set_parameters_atomically")
        self.t = 1_000_000_000 * 1_700_000_000  # stamps of the fake run [ns]
        self.frame = 0  # frames of cycle(), for follow
        self.follow, self.last_command = False, np.zeros(4)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.01)

    def spin_until(self, pred, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.01)
        return bool(pred())

    def ready(self) -> bool:
        # Matched endpoints (not just the graph), so the first messages are not lost.
        return self.spin_until(lambda: self.pub_edges.get_subscription_count() > 0
                               and self.pub_joints.get_subscription_count() > 0
                               and self.pub_goal_edges.get_subscription_count() > 0
                               and self.pub_goal_pose.get_subscription_count() > 0
                               and self.node.count_publishers(names.SERVO_STATUS) > 0
                               and self.node.count_publishers(names.SERVO_COMMANDS) > 0
                               and self.node.count_publishers(names.SERVO_COMMANDS_STAMPED) > 0, 20.0
                               ) and self._warm_up()

    def _warm_up(self) -> bool:
        """Frames until the servo has a joint state: a reader that has not matched our writer yet
        drops the first samples (reliable repair waits for the next heartbeat, up to seconds)."""
        for _ in range(40):
            self.t += 10_000_000
            self.joints(START.q, self.t - 1_000_000)
            self.spin(0.02)
            self.pub_edges.publish(self.edges_msg(t_ns=self.t))
            stamp = self.stamp(self.t)
            if self.spin_until(lambda stamp=stamp: any(s.header.stamp == stamp for s in self.statuses), 0.5):
                s = next(s for s in self.statuses if s.header.stamp == stamp)
                if "no joint state" not in s.reason:
                    return True
        return False

    @staticmethod
    def stamp(ns: int) -> Time:
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    def joints(self, q, t_ns: int) -> None:
        js = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in q])
        js.header.stamp = self.stamp(t_ns)
        self.pub_joints.publish(js)

    def edges_msg(self, me=START, valid=ALL, t_ns: int | None = None, n_c=None, n_p=None) -> LegEdges:
        return arrays_to_edges(me.n_c if n_c is None else n_c, me.n_p if n_p is None else n_p, valid,
                               self.stamp(self.t if t_ns is None else t_ns))

    def cycle(self, me=START, valid=ALL, q=None, n_c=None, n_p=None, joints: bool = True) -> ServoStatus:
        """One lockstep frame: joint state (t - 1 ms) then edges (t); wait for the status stamped t.

        With ``follow`` set, the joints move by the last command over the frame and back on the next,
        a robot that follows the law (the outcome monitor names no stall for one that does not)."""
        self.t += 10_000_000
        self.frame += 1
        if q is None and self.follow:
            q = me.q + (self.frame % 2) * 0.01 * self.last_command
        if joints:
            self.joints(me.q if q is None else q, self.t - 1_000_000)
            self.spin(0.03)  # two topics have no mutual order: let the joint state arrive first
        n_before = len(self.commands)
        self.pub_edges.publish(self.edges_msg(me, valid, self.t, n_c, n_p))
        stamp = self.stamp(self.t)
        found = self.spin_until(lambda: any(s.header.stamp == stamp for s in self.statuses)
                                and len(self.commands) > n_before
                                and any(c.header.stamp == stamp for c in self.stamped))
        assert found, "no answer to the edges"
        status = [s for s in self.statuses if s.header.stamp == stamp]
        assert len(status) == 1, "exactly one status per edges message"
        assert list(status[0].joint_velocities) in self.commands[n_before:], "status carries the command"
        # the same command stamped with the edges' (the image's) stamp, joints named in order
        stamped = [c for c in self.stamped if c.header.stamp == stamp]
        assert len(stamped) == 1, "exactly one stamped command per edges message"
        assert list(stamped[0].name) == list(names.JOINT_NAMES) and not stamped[0].position
        assert list(stamped[0].velocity) == list(status[0].joint_velocities)
        self.last_command = np.array(status[0].joint_velocities)
        return status[0]

    def set_params(self, **kw):
        """Set parameters atomically (the node validates them together): -> SetParametersResult."""
        assert self.set_params_client.wait_for_service(10.0)
        msgs = [Parameter(k, value=v).to_parameter_msg() for k, v in kw.items()]
        fut = self.set_params_client.call_async(SetParametersAtomically.Request(parameters=msgs))
        assert self.spin_until(fut.done)
        return fut.result().result


def start_servo(tmp_path, name: str = "servo", namespace: str | None = None, **params) -> NodeProcess:
    remap = {"__ns": namespace} if namespace else None
    # the harness's stamps are its own clock (2023): the edges' age is read on its joint states
    argv = [find_executable("servo_node"), *ros_args({"goal_pose": GOAL_DEG, "edge_clock": "joints", **params},
                                                     remap=remap)]
    return NodeProcess(name, argv, env=ros_env(), log_dir=tmp_path).start()


@pytest.fixture(scope="module")
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture(scope="module")
def servo(ros, tmp_path_factory):
    """One servo process for most tests (watchdog 1 s so a loaded machine does not trip it, on a robot
    file that allows it; the watchdog tests lower it)."""
    proc = start_servo(tmp_path_factory.mktemp("servo"), watchdog_timeout=1.0,
                       **{"hardware_limits.max_command_timeout": 1.0})
    tester = Harness()
    try:
        assert tester.ready(), proc.log_text()
        yield tester
    finally:
        tester.node.destroy_node()
        assert proc.stop() == 0, proc.log_text()


@pytest.fixture()
def fresh(servo):
    """Default safety parameters and the goal back before each test."""
    assert servo.set_params(max_joint_velocity=1.0, cond_slowdown=1e3, cond_halt=1e4, watchdog_timeout=1.0,
                            outcome_window=1.0, stall_hold_time=2.0, goal_pose=[0.0, 0.0, -0.8, 0.0]).successful
    assert servo.set_params(goal_pose=GOAL_DEG).successful
    servo.follow, servo.last_command = False, np.zeros(4)
    return servo


def _zero(status: ServoStatus) -> bool:
    return not any(status.joint_velocities)


def test_every_edges_message_gets_one_command_and_one_status(fresh):
    statuses = [fresh.cycle() for _ in range(5)]
    for s in statuses:
        assert s.state == S.STATE_SERVOING and s.reason == "" and s.feature_space == "camera"
        assert all(s.edge_used) and s.error_norm > 0.1 and s.condition_number > 1.0 and s.compute_time > 0.0
        assert np.isfinite(s.joint_velocities).all() and not _zero(s)
    # Same input, same answer (deterministic).
    assert len({tuple(s.joint_velocities) for s in statuses}) == 1


def test_uses_the_joint_state_closest_not_after_the_edges(fresh):
    wrong = START.q + np.radians(10.0)
    fresh.t += 10_000_000
    fresh.joints(START.q, fresh.t - 2_000_000)  # the right one
    fresh.joints(wrong, fresh.t + 1_000_000)  # after the edges: must be ignored
    fresh.joints(wrong, fresh.t - 5_000_000)  # older: must be ignored
    fresh.spin(0.1)
    fresh.pub_edges.publish(fresh.edges_msg(t_ns=fresh.t))
    stamp = fresh.stamp(fresh.t)
    assert fresh.spin_until(lambda: any(s.header.stamp == stamp for s in fresh.statuses))
    s = next(s for s in fresh.statuses if s.header.stamp == stamp)
    assert s.state == S.STATE_SERVOING, s.reason  # with the wrong q the chains would not close


def test_edges_wait_for_the_joint_state_of_their_frame(fresh):
    """Edges that arrive before their frame's joint state wait for it (joint_sync_timeout); with no
    wait they are paired with the joint state before, here one that does not fit them (HOLDING)."""

    def late_joint_state(delay: float) -> ServoStatus:
        fresh.t += 10_000_000
        t = fresh.t
        fresh.joints(START.q + 0.2, t - 2_000_000)  # the previous joint state: inconsistent with START
        fresh.spin(0.05)
        fresh.pub_edges.publish(fresh.edges_msg(t_ns=t))
        fresh.spin(delay)
        fresh.joints(START.q, t)  # the frame's own joint state, published after its edges
        stamp = fresh.stamp(t)
        assert fresh.spin_until(lambda: any(s.header.stamp == stamp for s in fresh.statuses)), "no answer"
        return next(s for s in fresh.statuses if s.header.stamp == stamp)

    assert fresh.set_params(joint_sync_timeout=1.0).successful
    assert late_joint_state(0.05).state == S.STATE_SERVOING
    assert fresh.set_params(joint_sync_timeout=0.0).successful
    s = late_joint_state(0.3)
    assert s.state == S.STATE_HOLDING and _zero(s), s.reason
    assert fresh.set_params(joint_sync_timeout=0.005).successful


def test_watchdog_commands_zero_when_edges_stop(fresh):
    """The edges stop, the joint states go on (every 10 ms of their clock and of the wall clock)."""
    assert fresh.set_params(watchdog_timeout=0.2).successful
    fresh.cycle()
    t_last = time.monotonic()
    n, m, k = len(fresh.statuses), len(fresh.commands), len(fresh.stamped)

    def holding() -> bool:
        fresh.t += 10_000_000
        fresh.joints(START.q, fresh.t)
        fresh.spin(0.01)
        return any(s.state == S.STATE_HOLDING for s in fresh.statuses[n:])

    assert fresh.spin_until(holding, 5.0)
    waited = time.monotonic() - t_last
    s = next(s for s in fresh.statuses[n:] if s.state == S.STATE_HOLDING)
    assert "edges stale" in s.reason and _zero(s)
    assert "ms old by their stamp, received" in s.reason  # which rule fired: both ages given
    assert fresh.spin_until(lambda: [0.0] * 4 in fresh.commands[m:], 5.0)
    # the watchdog's zero goes on the stamped topic too, stamped with the servo's clock at its publish
    assert fresh.spin_until(lambda: any(not any(c.velocity) for c in fresh.stamped[k:]), 5.0)
    zero = next(c for c in fresh.stamped[k:] if not any(c.velocity))
    assert zero.header.stamp == s.header.stamp
    assert waited > 0.15  # not before the watchdog timeout (0.2 s)


def test_stale_joint_states_hold(fresh):
    assert fresh.set_params(watchdog_timeout=0.2).successful
    fresh.cycle()
    fresh.spin(0.3)  # > watchdog_timeout without joint states (edges keep coming below)
    s = fresh.cycle(joints=False)
    assert s.state == S.STATE_HOLDING and "joint states stale" in s.reason and _zero(s)
    # A joint state stamped long before the edges is stale too, even if just received.
    fresh.t += 2_000_000_000  # earlier joint states are now 2 s older than the edges
    fresh.joints(START.q, fresh.t - 500_000_000)
    fresh.spin(0.05)
    s = fresh.cycle(joints=False)
    assert s.state == S.STATE_HOLDING and "older than the edges" in s.reason
    assert fresh.set_params(watchdog_timeout=1.0).successful
    assert fresh.cycle().state == S.STATE_SERVOING  # recovers with fresh joints


def test_nan_and_malformed_inputs_are_refused(fresh):
    n_c = START.n_c.copy()
    n_c[1, 0, 1] = np.nan
    s = fresh.cycle(n_c=n_c)
    assert s.state == S.STATE_HOLDING and "NaN" in s.reason and _zero(s)
    q = START.q.copy()
    q[0] = np.nan
    s = fresh.cycle(q=q)
    assert s.state == S.STATE_HOLDING and "NaN" in s.reason and _zero(s)
    # Seven edges: malformed, still answered.
    fresh.t += 10_000_000
    fresh.joints(START.q, fresh.t - 1_000_000)
    msg = fresh.edges_msg(t_ns=fresh.t)
    del msg.edges[3]
    fresh.pub_edges.publish(msg)
    stamp = fresh.stamp(fresh.t)
    assert fresh.spin_until(lambda: any(x.header.stamp == stamp for x in fresh.statuses))
    s = next(x for x in fresh.statuses if x.header.stamp == stamp)
    assert s.state == S.STATE_HOLDING and "malformed" in s.reason and _zero(s)
    # Edges inconsistent with the joints (swapped labels of leg 1, which gives the nacelle): refused.
    n_c, n_p = START.n_c.copy(), START.n_p.copy()
    n_c[0], n_p[0] = n_c[0, ::-1].copy(), n_p[0, ::-1].copy()
    s = fresh.cycle(n_c=n_c, n_p=n_p)
    assert s.state == S.STATE_HOLDING and "inconsistent" in s.reason and _zero(s)
    # The same on leg 2: its edges not used, the others servoed.
    n_c, n_p = START.n_c.copy(), START.n_p.copy()
    n_c[1], n_p[1] = n_c[1, ::-1].copy(), n_p[1, ::-1].copy()
    s = fresh.cycle(n_c=n_c, n_p=n_p)
    assert s.state == S.STATE_SERVOING and "leg 2 not used" in s.reason and not _zero(s), s.reason


def test_lost_leg(fresh):
    valid = ALL.copy()
    valid[2] = False
    s = fresh.cycle(valid=valid)
    assert s.state == S.STATE_SERVOING and "dropped out of N" in s.reason
    assert list(s.edge_used) == [True] * 4 + [False] * 2 + [True] * 2
    valid[3] = False  # legs 3 and 4: x_e needs leg 4
    s = fresh.cycle(valid=valid)
    assert s.state == S.STATE_HOLDING and "leg 4" in s.reason and _zero(s)


def test_singularity_and_saturation_parameters(fresh):
    assert fresh.set_params(cond_slowdown=10.0, cond_halt=20.0).successful
    s = fresh.cycle()
    assert s.state == S.STATE_HOLDING and "singularity" in s.reason and _zero(s)
    assert fresh.set_params(cond_slowdown=1e3, cond_halt=1e4, max_joint_velocity=0.01).successful
    s = fresh.cycle()
    assert s.state == S.STATE_SERVOING and "saturated" in s.reason
    assert max(abs(v) for v in s.joint_velocities) == pytest.approx(0.01)


def test_invalid_parameters_are_refused(fresh):
    for kw in ({"feature_space": "metres"}, {"gain": -1.0}, {"cond_halt": 5.0}, {"goal_pose": [0.0, 0.0]},
               {"goal_pose": [0.0, 0.0, -5.0, 0.0]}, {"max_joint_velocity": "fast"}, {"camera.fx": 900.0},
               {"joint_limits_deg": [-10.0, 10.0]}):
        result = fresh.set_params(**kw)
        assert not result.successful and result.reason, kw
    assert fresh.cycle().state == S.STATE_SERVOING  # nothing changed


def test_goal_capture_service(fresh):
    here = model_edges(PARAMS, None, PARAMS.scenarios["rotation"])
    fresh.cycle(me=here)
    assert fresh.capture.wait_for_service(10.0)
    fut = fresh.capture.call_async(Trigger.Request())
    assert fresh.spin_until(fut.done)
    assert fut.result().success, fut.result().message
    s = fresh.cycle(me=here)
    assert s.state == S.STATE_CONVERGED and _zero(s) and s.error_norm < 1e-12
    s = fresh.cycle()  # from the start pose: servo towards the captured configuration
    assert s.state == S.STATE_SERVOING and s.error_norm > 1e-3


def test_goal_topics(fresh):
    g = model_edges(PARAMS, None, PARAMS.scenarios["rotation"])
    fresh.pub_goal_edges.publish(arrays_to_edges(g.n_c, g.n_p, ALL))
    fresh.spin(0.3)
    assert fresh.cycle(me=g).state == S.STATE_CONVERGED
    pose = PoseStamped()
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in GOAL_X[:3])
    pose.pose.orientation.z, pose.pose.orientation.w = math.sin(GOAL_X[3] / 2), math.cos(GOAL_X[3] / 2)
    fresh.pub_goal_pose.publish(pose)
    fresh.spin(0.3)
    assert fresh.cycle(me=model_edges(PARAMS, None, GOAL_X)).state == S.STATE_CONVERGED
    pose.pose.position.z = -5.0  # outside the workspace: FAULT until a valid goal
    fresh.pub_goal_pose.publish(pose)
    fresh.spin(0.3)
    s = fresh.cycle()
    assert s.state == S.STATE_FAULT and "outside the workspace" in s.reason and _zero(s)


def test_the_goal_in_use_is_published_for_late_subscribers(fresh):
    """servo/desired_edges: transient local, so a subscriber that comes after the goal still gets it."""
    g = model_edges(PARAMS, None, PARAMS.scenarios["rotation"])
    fresh.pub_goal_edges.publish(arrays_to_edges(g.n_c, g.n_p, ALL))
    fresh.spin(0.3)
    got: list[LegEdges] = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = fresh.node.create_subscription(LegEdges, names.SERVO_DESIRED_EDGES, got.append, latched)
    try:
        assert fresh.spin_until(lambda: bool(got), 10.0), "no servo/desired_edges"
        arrays, _, _ = edges_to_arrays(got[-1])
        assert arrays is not None and arrays[2].all()
        assert np.allclose(arrays[0], g.n_c, atol=1e-12) and np.allclose(arrays[1], g.n_p, atol=1e-12)
    finally:
        fresh.node.destroy_subscription(sub)


def test_joint_limit_and_startup_errors(ros, tmp_path):
    """A node whose joint limit is the current q of a joint the goal drives upwards refuses the goal; a
    node with an invalid parameter exits with code 2 and one clear line."""
    bad = start_servo(tmp_path, name="bad", namespace="/bad", feature_space="metres")
    assert wait_for(lambda: not bad.alive(), 20.0)
    assert bad.returncode() == 2 and "feature_space" in bad.log_text()
    tester = Harness("/limited")  # its own namespace: the module's servo is still running
    # At the start pose q_2 rises towards the general goal (checked with the core in test_safety_core).
    limit_deg = math.degrees(START.q[1])
    proc = start_servo(tmp_path, name="limited", namespace="/limited", watchdog_timeout=0.2,
                       joint_limits_deg=[-20.0, limit_deg])
    try:
        assert tester.ready(), proc.log_text()
        s = tester.cycle()  # the goal's q2 (40.6 deg) is beyond that limit: refused (the halt: test_safety_core)
        assert s.state == S.STATE_FAULT and "outside the joint limits" in s.reason and _zero(s), (s.reason,
                                                                                                 proc.log_text())
    finally:
        tester.node.destroy_node()
        proc.stop()


def test_goal_edges_file_parameter(fresh, tmp_path):
    """Teach by showing: a recorded LegEdges (YAML, as `ros2 topic echo` prints it) as the goal."""
    import yaml

    g = model_edges(PARAMS, None, PARAMS.scenarios["rotation"])
    doc = {"edges": [{"leg": i + 1, "edge": j + 1, "normal_pixel": g.n_p[i, j].tolist(),
                      "normal_camera": g.n_c[i, j].tolist(), "valid": True} for i in range(4) for j in range(2)]}
    path = tmp_path / "goal.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert fresh.set_params(goal_edges_file=str(path), goal_pose=[]).successful
    assert fresh.cycle(me=g).state == S.STATE_CONVERGED
    assert fresh.cycle().state == S.STATE_SERVOING
    assert not fresh.set_params(goal_edges_file=str(tmp_path / "missing.yaml")).successful
    assert fresh.set_params(goal_edges_file="").successful


def test_stalled_far_from_the_goal_and_settled_at_the_noise_floor(fresh):
    """The servo names the outcome (par4_servo.outcome), with a 0.1 s window so 0.2 s of stamps (20
    frames) decide. The same edges far from the goal: ||e|| does not fall and the edges do not move
    (floor 0): STALLED, the law still commanding. Edges jittering by 1e-4 per frame around the goal
    (s* from the model): ||e|| ~ sqrt(8) 1e-4 is what that noise explains: SETTLED."""
    assert fresh.set_params(outcome_window=0.1).successful
    fresh.follow = True
    statuses = [fresh.cycle() for _ in range(30)]
    states = [s.state for s in statuses]
    assert states[0] == S.STATE_SERVOING and states[-1] == S.STATE_STALLED, states
    k = states.index(S.STATE_STALLED)
    assert 18 <= k <= 22, states  # 2 windows of 10 ms frames
    last = statuses[-1]
    assert "stopped falling above" in last.reason and not _zero(last), last.reason
    goal = model_edges(PARAMS, None, GOAL_X)
    rng = np.random.default_rng(0)
    K_inv_T = np.linalg.inv(PARAMS.camera.K).T
    for _ in range(30):
        d = rng.normal(scale=1e-4 / math.sqrt(2.0), size=(4, 2, 3))
        d -= (d * goal.n_c).sum(axis=-1, keepdims=True) * goal.n_c
        n_c = goal.n_c + d
        n_c /= np.linalg.norm(n_c, axis=-1, keepdims=True)
        n_p = n_c @ K_inv_T.T  # the same lines in pixels (c_n = K^T p_n / |K^T p_n|)
        n_p /= np.linalg.norm(n_p, axis=-1, keepdims=True)
        s = fresh.cycle(me=goal, n_c=n_c, n_p=n_p)
    assert s.state == S.STATE_SETTLED, (s.state, s.reason, s.error_norm)
    assert "at the floor the image noise explains" in s.reason


def test_a_stall_holds_the_robot_until_a_new_goal(fresh):
    """STALLED for stall_hold_time: zero velocity, HOLDING with reason STALLED (its level and how long
    in the reason); a refused frame in between does not release it, a new goal does."""
    assert fresh.set_params(outcome_window=0.1, stall_hold_time=0.05).successful
    fresh.follow = True
    statuses = [fresh.cycle() for _ in range(40)]
    states = [s.state for s in statuses]
    k = states.index(S.STATE_STALLED)
    assert not _zero(statuses[k]), "the law commands while STALLED"
    h = states.index(S.STATE_HOLDING)
    assert 4 <= h - k <= 7, states  # 0.05 s of 10 ms frames
    assert all(s == S.STATE_HOLDING for s in states[h:]), states
    held = statuses[-1]
    assert _zero(held) and list(held.reasons) == [S.REASON_STALLED], (held.reasons, held.joint_velocities)
    assert "holding: ||e_c|| stalled at" in held.reason and "for 0.0" in held.reason, held.reason
    lost = fresh.cycle(valid=np.array([[False, False], [True, True], [True, True], [True, True]]))
    assert lost.state == S.STATE_HOLDING and S.REASON_STALLED not in list(lost.reasons), lost.reason
    again = fresh.cycle()
    assert again.state == S.STATE_HOLDING and list(again.reasons) == [S.REASON_STALLED] and _zero(again)
    assert fresh.set_params(goal_pose=[0.0, 0.0, -0.8, 0.0]).successful  # a new goal releases it
    after = fresh.cycle()
    assert after.state == S.STATE_SERVOING and not _zero(after), (after.state, after.reason)
