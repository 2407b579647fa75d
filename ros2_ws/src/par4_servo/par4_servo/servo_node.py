"""The servo node (thin): LegEdges + JointState in, joint velocities and ServoStatus out.

Lockstep protocol (docs/architecture.md): every LegEdges message is answered with exactly
one command, on ``servo/commands_stamped`` (stamped with the edges' stamp: a driver refuses it once
that is too old) and ``servo/commands`` (ros2_control's unstamped form), and one ``servo/status``
of the same stamp whose joint_velocities are the command. The joint state used is the one whose stamp is the closest not
after the edges' stamp. A watchdog timer (node steady clock) commands zero with status HOLDING when
the edges or the joint states stop arriving, or when the newest edges' stamp is older than the
watchdog time on the ``edge_clock``: the zero goes out within ``watchdog_timeout`` of the last
frame's stamp if the timer runs on time (in realtime the servo's SCHED_FIFO priority is above the
sim's and the vision's for that). The algorithm is :class:`par4_servo.control.Controller`.

One module of about 500 lines: one node class whose callbacks (goal, parameters, joint states,
edges, watchdog) share its state; the control law, the checks and the schema are in the core.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from par4_description import names
from par4_description.params import ParamError
from par4_interfaces.msg import LegEdges, ServoStatus
from par4_runtime.joint_command import JointCommandCdr
from par4_runtime.joint_states import NON_FINITE, JointStateCdr, JointStateCdrError, read_joint_state
from par4_runtime.node_params import declare_model_parameters
from par4_runtime.param_guard import LOCK_PARAMETER, unset_or_locked
from par4_runtime.ros_main import declare_realtime_priority, run_node
from par4_runtime.ros_spin import take_on_demand, take_queued
from par4_runtime.sequence import SequenceGaps
from par4_runtime.stamps import StampedBuffer, stamp_ns

from .checks import edges_age
from .control import Controller, ServoOutput
from .goal import GoalError, goal_from_edges, goal_from_pose
from .goal_io import GoalFileError, load_goal_edges
from .messages import (
    ReceivedEdges,
    arrays_to_edges,
    command_cdr,
    edges_to_arrays,
    joints_msg,
    pose_from_msg,
    received_edges_from_cdr,
    status_cdr,
)
from .node_params import SCHEMA, SCHEMA_BY_NAME, goal_pose_from_param, outcome_config, servo_config
from .outcome import OutcomeMonitor
from .safety import Watchdog
from .status import Reason, ServoState

_ZERO4 = np.zeros(4)


class ServoNode(Node):
    """Leg-edge visual servo of Par4 (seed eqs. 43-48)."""

    def __init__(self) -> None:
        super().__init__("servo_node")
        # --- parameters ---
        self.model = declare_model_parameters(self)
        declare_realtime_priority(self)
        self.values: dict[str, Any] = {}
        for spec in SCHEMA:
            # Poses and numbers are typed by the schema, not by ROS: `-p gain:=2` (an integer) is fine.
            dynamic = spec.type in (list, float)
            desc = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                       dynamic_typing=dynamic)
            try:
                value = self.declare_parameter(spec.name, None if spec.type is list else spec.default, desc).value
            except Exception as exc:  # rclpy's InvalidParameterTypeException and friends
                raise ParamError(spec.name, f"invalid value ({exc})") from None
            self.values[spec.name] = spec.validate(spec.default if value is None else value)
        self._locked = tuple(s.name for s in SCHEMA if s.group == "safety") if self.values[LOCK_PARAMETER] else ()
        self.config = servo_config(self.values, self.model)
        self.controller = Controller(self.model, self.config)
        self.outcome = OutcomeMonitor(self.model, outcome_config(self.values))  # SETTLED / STALLED
        timeout = self.values["watchdog_timeout"]
        self.watchdog = Watchdog(timeout, margin=1.0 / self.values["watchdog_rate"])
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        # stamp -> (q or None, why refused): a refused joint state is the pairing's answer too (HOLDING)
        self.joints = StampedBuffer(capacity=self.values["joint_history"])
        self.last_publish_ns: int | None = None
        self.last_publish_moving = False  # the last command published was not zero
        self.answered = 0  # edges messages answered (one command and one status each)
        self.edges_lost = SequenceGaps()  # edges messages the middleware never handed over
        self.edges_skipped = 0  # edges messages skipped for newer ones (queue_policy newest)
        self._last_tick_ns: int | None = None  # the watchdog timer's last run (steady clock)
        self.late_ticks = 0  # watchdog runs more than two periods after the one before
        self.worst_tick_gap_ns = 0
        self._joint_reader = JointStateCdr()
        self._newest_joints_ns: int | None = None  # newest joint-state stamp received
        self._pending: tuple[ReceivedEdges, int, int] | None = None  # edges, their stamp, steady receive time
        self.last_state: tuple[ServoState, str] | None = None
        # s* in use: transient local for late subscribers, and again every second for recorders that
        # subscribed (volatile) before this node existed, so a bag always holds the goal.
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_desired = self.create_publisher(LegEdges, names.SERVO_DESIRED_EDGES, latched)
        self.pub_desired_q = self.create_publisher(JointState, names.SERVO_DESIRED_JOINTS, latched)
        self.desired_msg: LegEdges | None = None
        self.desired_q_msg: JointState | None = None
        self._load_initial_goal()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # --- QoS: reliable, depth >= 10 on every loop topic (lockstep protocol) ---
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
        qos_joints = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50)
        # --- publishers, subscriptions, service, timer ---
        self.pub_cmd_stamped = self.create_publisher(JointState, names.SERVO_COMMANDS_STAMPED, qos)
        self._cmd_stamped = JointCommandCdr()
        self.pub_cmd = self.create_publisher(Float64MultiArray, names.SERVO_COMMANDS, qos)
        self.pub_status = self.create_publisher(ServoStatus, names.SERVO_STATUS, qos)
        # raw: stamp and positions read in place (rclpy's JointState conversion, at twice the camera
        # rate, cost more than the rest of a joint state's path)
        self.sub_joints = self.create_subscription(JointState, names.JOINT_STATES, self._on_joints_cdr, qos_joints,
                                                   raw=True)
        # every edges message is answered: room for the burst of frames after a host stall (a 150 ms
        # stall is about 40 frames at 250 Hz)
        qos_edges = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=64)
        # raw: the edges are read from their CDR bytes (rclpy's LegEdges conversion costs about as much
        # as the control step)
        self.sub_edges = self.create_subscription(LegEdges, names.LEG_EDGES, self._on_edges_cdr, qos_edges, raw=True)
        self.create_subscription(LegEdges, names.SERVO_GOAL_EDGES, self._on_goal_edges, qos)
        self.create_subscription(PoseStamped, names.SERVO_GOAL_POSE, self._on_goal_pose, qos)
        self.create_service(Trigger, names.CAPTURE_GOAL, self._on_capture)
        self._joints_on_demand = False
        self._take_joints_on_demand(self.values["queue_policy"] == "newest")
        self.create_timer(1.0 / self.values["watchdog_rate"], self._on_watchdog)
        self.create_timer(1.0, self._republish_desired)
        self.create_timer(1.0, self._count_edges_publishers)
        self.get_logger().info(
            f"servo ready: feature_space {self.config.feature_space}, interaction {self.config.interaction}, "
            f"goal {'none' if self.controller.goal is None else self.controller.goal.source}"
        )

    # --- goals ----------------------------------------------------------------------------------
    def _load_initial_goal(self) -> None:
        pose = goal_pose_from_param(self.values["goal_pose"])
        try:
            if pose is not None:
                self._set_goal(goal_from_pose(self.model, pose, source="goal_pose parameter"))
            elif self.values["goal_edges_file"]:
                self._set_goal(self._goal_from_file(self.values["goal_edges_file"]))
        except (GoalError, GoalFileError) as exc:
            self._reject(str(exc))

    def _goal_from_file(self, path: str):
        msg, q, what = load_goal_edges(path, self.values["goal_edges_topic"], self.values["goal_edges_time"])
        arrays, reason, detail = edges_to_arrays(msg)
        if arrays is None:
            raise GoalError(Reason.INVALID_GOAL, f"goal file {what}: {detail}")
        return goal_from_edges(self.model, *arrays, q=q, source=what, unit_tolerance=self.config.unit_tolerance,
                               spaces_tolerance=self.config.spaces_tolerance,
                               max_closure=self.config.goal_closure)

    def _set_goal(self, goal) -> None:
        self.controller.set_goal(goal)
        self.outcome.reset(goal_measured=goal.pose is None)  # s* from an image, or the model's
        q = "" if goal.q is None else (" (q* estimated from the edges)" if goal.q_estimated else " (q* known)")
        self.get_logger().info(f"new goal from {goal.source}{q}")
        e, stamp = goal.edges, self.get_clock().now().to_msg()
        self.desired_msg = arrays_to_edges(e.n_c, e.n_p, e.valid, stamp)
        self.desired_q_msg = None if goal.q is None else joints_msg(goal.q, stamp)
        self._republish_desired()

    def _republish_desired(self) -> None:
        """The goal in use (again: same messages, same stamp, the time it was set)."""
        if self.desired_msg is None or self.controller.goal is None:
            return
        if self.desired_q_msg is not None:  # first, so a reader has q* when the edges come
            self.pub_desired_q.publish(self.desired_q_msg)
        self.pub_desired.publish(self.desired_msg)

    def _reject(self, why: str) -> None:
        self.controller.reject_goal(why)
        self.get_logger().error(f"goal refused: {why}")

    def _on_goal_edges(self, msg: LegEdges) -> None:
        arrays, _, detail = edges_to_arrays(msg)
        try:
            if arrays is None:
                raise GoalError(Reason.INVALID_GOAL, f"goal edges malformed: {detail}")
            self._set_goal(goal_from_edges(self.model, *arrays, source=names.SERVO_GOAL_EDGES,
                                           unit_tolerance=self.config.unit_tolerance,
                                           spaces_tolerance=self.config.spaces_tolerance,
                                           max_closure=self.config.goal_closure))
        except GoalError as exc:
            self._reject(str(exc))

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        try:
            X = pose_from_msg(msg)
            self._set_goal(goal_from_pose(self.model, X, source=names.SERVO_GOAL_POSE))
        except (GoalError, ValueError) as exc:
            self._reject(str(exc))

    def _on_capture(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        now = self.steady.now().nanoseconds
        edges, q = self.controller.last, self.controller.last_q
        if edges is None or q is None:
            response.success, response.message = False, "no consistent edges and joints received yet"
        elif self.watchdog.edges_stale(now) or self.watchdog.joints_stale(now):
            response.success, response.message = False, "edges or joint states are stale"
        else:
            try:
                residual, num_samples = self.controller.last_fit
                goal = goal_from_edges(self.model, edges.n_c, edges.n_p, edges.valid, q=q, source="capture",
                                       max_closure=self.config.goal_closure, residual=residual,
                                       num_samples=num_samples, max_spread_ratio=self.config.goal_max_spread_ratio,
                                       span=self.config.edge_sample_span)
                self._set_goal(goal)
                response.success = True
                left = f"; left out: {goal.left_out}" if goal.left_out else ""
                response.message = f"goal captured ({int(goal.edges.valid.sum())} edges{left})"
            except GoalError as exc:  # the edges themselves refused, not a transient want of input
                response.success, response.message = False, f"{names.CAPTURE_REFUSED}{exc}"
        return response

    # --- parameters -----------------------------------------------------------------------------
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        refused = unset_or_locked(parameters, self._locked)
        if refused is not None:
            return SetParametersResult(successful=False, reason=refused)
        new = dict(self.values)
        for p in parameters:
            spec = SCHEMA_BY_NAME.get(p.name)
            if spec is None:
                if p.name == "use_sim_time":
                    continue
                # params_file and the model's keys (camera.fx, joint_limits_deg, ...): read at start only.
                return SetParametersResult(successful=False, reason=f"{p.name}: the model is read at start only")
            value, err = spec.problem(p.value)
            if err:
                return SetParametersResult(successful=False, reason=f"{p.name}: {err}")
            new[p.name] = value
        try:
            config = servo_config(new, self.model)
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        goal = None
        try:
            if new["goal_pose"] != self.values["goal_pose"] and goal_pose_from_param(new["goal_pose"]) is not None:
                goal = goal_from_pose(self.model, goal_pose_from_param(new["goal_pose"]), source="goal_pose parameter")
            elif new["goal_edges_file"] and any(new[k] != self.values[k] for k in
                                                ("goal_edges_file", "goal_edges_topic", "goal_edges_time")):
                goal = self._goal_from_file(new["goal_edges_file"])
        except (GoalError, GoalFileError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.values, self.config = new, config
        self.controller.set_config(config)
        self.outcome.reset(config=outcome_config(new))
        self.watchdog = _rearmed(self.watchdog, new["watchdog_timeout"], 1.0 / new["watchdog_rate"])
        self._take_joints_on_demand(new["queue_policy"] == "newest")
        if goal is not None:
            self._set_goal(goal)
        return SetParametersResult(successful=True)

    # --- inputs ---------------------------------------------------------------------------------
    def _take_joints_on_demand(self, on: bool) -> None:
        """queue_policy newest: the joint states wait in their queue and are taken when edges come
        and at each watchdog tick, not each by a wake-up of its own (they come at twice the camera
        rate or more, and a wake-up costs more than reading one); while edges wait for the joint
        state of their frame (joint_sync_timeout) its arrival wakes the node."""
        self._joints_on_demand = on
        take_on_demand(self.sub_joints, on and self._pending is None)

    def _take_joints(self) -> None:
        for js, _ in take_queued(self.sub_joints):
            self._on_joints_cdr(js)

    def _on_joints_cdr(self, data: bytes) -> None:
        try:
            t, q, why = read_joint_state(self._joint_reader, data)
        except JointStateCdrError as exc:
            self.get_logger().warning(f"dropping a joint state that does not decode ({exc})",
                                      throttle_duration_sec=1.0)
            return
        self._on_joints(t, q, why)

    def _on_joints(self, t: int, q: np.ndarray | None, why: str) -> None:
        self.watchdog.joints_received(self.steady.now().nanoseconds)
        if q is not None:  # encoder readings -> joint angles (the model's joint_offsets_deg)
            q = self.model.joints_from_encoders(q)
        self.joints.add(t, (q, why))
        self._newest_joints_ns = t if self._newest_joints_ns is None else max(self._newest_joints_ns, t)
        if self._pending is not None and t >= self._pending[1]:
            self._answer_pending()

    def _joint_state_for(self, t_ns: int) -> tuple[int, np.ndarray | None, str] | None:
        found = self.joints.at_or_before(t_ns)
        return None if found is None else (found[0], *found[1])

    def _count_edges_publishers(self) -> None:
        self.edges_lost.publishers = self.count_publishers(names.LEG_EDGES)

    def _on_edges_cdr(self, data: bytes, info: dict | None) -> None:  # no default: rclpy passes the info
        if self.values["queue_policy"] == "newest":
            # Realtime: the newest edges waiting are answered, those they replace counted.
            replaced = 0
            for newer, newer_info in take_queued(self.sub_edges):
                self._count_lost(info)
                data, info, replaced = newer, newer_info, replaced + 1
            if replaced:
                self.edges_skipped += replaced
                self.get_logger().warning(f"skipping {replaced} edges messages for newer ones: the servo is behind "
                                          f"the vision ({self.edges_skipped} in all)", throttle_duration_sec=1.0)
        # Then every joint state waiting, so that the pairing has the one of the edges' stamp. Under
        # 'every' too: the spinner takes one message per subscription and wake-up, so behind a
        # backlog the joint states (twice the camera rate) would fall behind the edges and each
        # frame be paired with an older joint state.
        self._take_joints()
        try:
            edges = received_edges_from_cdr(data)
        except Exception as exc:  # bytes that are no LegEdges at all: not from a ROS publisher
            self.get_logger().warning(f"dropping an edges message that does not decode ({exc})",
                                      throttle_duration_sec=1.0)
            return
        self._on_edges(edges, info)

    def _count_lost(self, info: dict | None) -> None:
        lost = self.edges_lost.update_info(info)
        if lost:
            self.get_logger().warning(
                f"{lost} edges messages lost before the servo ({self.edges_lost.lost} in all; publisher "
                "sequence gaps): its queue overflowed", throttle_duration_sec=1.0)

    def _on_edges(self, msg: ReceivedEdges, info: dict | None) -> None:
        now = self.steady.now().nanoseconds
        self._count_lost(info)
        self.watchdog.edges_received(now, stamp_ns(msg.header.stamp))
        if self._pending is not None:  # newer edges: answer the waiting ones first, with what is there
            self._answer_pending()
        # Edges newer than every joint state: the joint state of their frame may still be on its way
        # (two topics have no mutual order); wait for it, at most joint_sync_timeout (watchdog timer).
        t_edges, newest = stamp_ns(msg.header.stamp), self._newest_joints_ns
        if self.values["joint_sync_timeout"] > 0.0 and newest is not None and newest < t_edges:
            self._pending = (msg, t_edges, now)
            if self._joints_on_demand:  # the frame's joint state wakes the node
                take_on_demand(self.sub_joints, False)
            return
        self._answer(msg, now)

    def _answer_pending(self) -> None:
        assert self._pending is not None
        msg = self._pending[0]
        self._pending = None
        if self._joints_on_demand:
            take_on_demand(self.sub_joints, True)
        self._answer(msg, self.steady.now().nanoseconds)

    def _answer(self, msg: ReceivedEdges, now: int) -> None:
        """One command and one status for ``msg`` (lockstep protocol: every edges message)."""
        t0 = time.perf_counter()
        out = self._compute(msg, now)
        t_edges = stamp_ns(msg.header.stamp) * 1e-9
        if out.state == ServoState.SERVOING:  # SETTLED / STALLED, the stall hold (par4_servo.outcome)
            out = self.outcome.observe(t_edges, out, self.controller, msg.residual, msg.num_samples)
        else:
            out = self.outcome.update(t_edges, out)
        out = self._sent_fresh(out, stamp_ns(msg.header.stamp))
        compute = time.perf_counter() - t0
        self.answered += 1
        self._publish(out, msg.header.stamp, compute, now)

    def _sent_fresh(self, out: ServoOutput, t_edges: int) -> ServoOutput:
        """A motion is sent only while its edges are younger than watchdog_timeout by their stamp:
        checked again right before the publish, since the process may have been stopped after the
        check in :meth:`_compute` (a host stall, the kernel's limits on realtime tasks)."""
        if not out.qdot.any():
            return out
        age = edges_age(t_edges, self._edge_clock_ns())
        if age <= self.values["watchdog_timeout"]:
            return out
        return self.controller.output(ServoState.HOLDING, [Reason.STALE_EDGES],
                                      f"edges {age * 1e3:.1f} ms old by their stamp when the command was ready")

    def _compute(self, msg: ReceivedEdges, now: int) -> ServoOutput:
        c = self.controller
        arrays = msg.arrays
        if arrays is None:
            return c.output(ServoState.HOLDING, [msg.reason], msg.detail)
        t_edges = stamp_ns(msg.header.stamp)
        age = edges_age(t_edges, self._edge_clock_ns())
        if age > self.values["watchdog_timeout"]:
            return c.output(ServoState.HOLDING, [Reason.STALE_EDGES], f"edges {age * 1e3:.1f} ms old by their stamp")
        js = self._joint_state_for(t_edges)
        if js is None:
            state = ServoState.IDLE if not self.joints else ServoState.HOLDING
            return c.output(state, [Reason.NO_JOINT_STATE])
        if self.watchdog.joints_stale(now):
            return c.output(ServoState.HOLDING, [Reason.STALE_JOINTS])
        age = (t_edges - js[0]) * 1e-9
        if age > self.values["watchdog_timeout"]:
            return c.output(ServoState.HOLDING, [Reason.STALE_JOINTS],
                            f"joint state {age * 1e3:.1f} ms older than the edges")
        if js[1] is None:
            why = Reason.NON_FINITE_INPUT if js[2].startswith(NON_FINITE) else Reason.MALFORMED_JOINTS
            return c.output(ServoState.HOLDING, [why], js[2])
        return c.step(*arrays, js[1], msg.residual, msg.num_samples)

    def _edge_clock_ns(self) -> int | None:
        """Now on the clock the edges' age is read on (``edge_clock``); None before any joint state."""
        if self.values["edge_clock"] == "ros":
            return self.get_clock().now().nanoseconds
        return self._newest_joints_ns

    # --- outputs --------------------------------------------------------------------------------
    def _publish(self, out: ServoOutput, stamp, compute: float, now: int) -> None:
        qdot = out.qdot if np.isfinite(out.qdot).all() else _ZERO4  # never publish a NaN
        # CDR bytes: the messages of command_msg and status_msg; the stamped command first (what the
        # sim, or a driver that checks the age, acts on)
        self.pub_cmd_stamped.publish(self._cmd_stamped.encode(stamp_ns(stamp), qdot))
        self.pub_cmd.publish(command_cdr(qdot))
        self.pub_status.publish(status_cdr(out, stamp, self.config.feature_space, compute))
        self.last_publish_ns = now
        self.last_publish_moving = bool(qdot.any())
        key = (out.state, out.reason)
        if key != self.last_state:
            log = self.get_logger()
            text = f"state {out.state.name}{': ' + out.reason if out.reason else ''}"
            if out.state in (ServoState.HOLDING, ServoState.FAULT):
                log.warning(text, throttle_duration_sec=1.0)
            else:
                log.info(text, throttle_duration_sec=1.0)
            self.last_state = key

    def _on_watchdog(self) -> None:
        self._tick_late(self.steady.now().nanoseconds)
        if self._joints_on_demand:  # the joint states' own staleness, and the buffer, kept current
            self._take_joints()
        now = self.steady.now().nanoseconds
        if self._pending is not None and now - self._pending[2] >= self.values["joint_sync_timeout"] * 1e9:
            self._answer_pending()  # its joint state did not come: the closest before it is used
        edges_stale = self.watchdog.edges_stale(now, self._edge_clock_ns())
        joints_stale = self.watchdog.joints_stale(now)
        if not (edges_stale or joints_stale):
            return
        if (not self.last_publish_moving and self.last_publish_ns is not None
                and now - self.last_publish_ns < self.watchdog.limit_ns):
            return  # a zero went out within the limit (edges still answered, with zero): nothing to add
        reasons = ([Reason.STALE_EDGES] if edges_stale else []) + ([Reason.STALE_JOINTS] if joints_stale else [])
        out = self.controller.output(ServoState.HOLDING, reasons, self._staleness(now) if edges_stale else "")
        self._publish(out, self.get_clock().now().to_msg(), 0.0, now)


    def _tick_late(self, now: int) -> None:
        """The watchdog's guarantee holds only while its timer runs on time: a run more than two
        periods after the previous one (the process not scheduled) is counted and warned about."""
        last, self._last_tick_ns = self._last_tick_ns, now
        if last is None:
            return
        gap, period = now - last, 1e9 / self.values["watchdog_rate"]
        if gap > 2 * period:
            self.late_ticks += 1
            self.worst_tick_gap_ns = max(self.worst_tick_gap_ns, gap)
            self.get_logger().warning(f"watchdog timer ran {gap * 1e-6:.1f} ms after its previous run (period "
                                      f"{period * 1e-6:g} ms): the process was not scheduled",
                                      throttle_duration_sec=1.0)

    def _staleness(self, now: int) -> str:
        """Which rule found the edges stale: their age by stamp (edge_clock) and since they came."""
        w, clock = self.watchdog, self._edge_clock_ns()
        by_stamp = ("?" if clock is None or w.newest_edges_stamp_ns is None
                    else f"{(clock - w.newest_edges_stamp_ns) * 1e-6:.1f}")
        since = "?" if w.last_edges_ns is None else f"{(now - w.last_edges_ns) * 1e-6:.1f}"
        return f"newest edges {by_stamp} ms old by their stamp, received {since} ms ago"


def _rearmed(old: Watchdog, timeout: float, margin: float) -> Watchdog:
    new = Watchdog(timeout, margin)
    new.last_edges_ns, new.last_joints_ns = old.last_edges_ns, old.last_joints_ns
    new.newest_edges_stamp_ns = old.newest_edges_stamp_ns
    return new


def _print_counts(node: ServoNode) -> None:
    if node.answered or node.edges_lost.lost:
        print(f"[par4_servo] answered {node.answered} edges messages, {node.edges_lost.lost} lost before the "
              f"servo (sequence gaps), {node.edges_skipped} skipped for newer edges", file=sys.stderr)
    if node.late_ticks:
        print(f"[par4_servo] watchdog timer late {node.late_ticks} times (more than two periods between runs), "
              f"the longest gap {node.worst_tick_gap_ns * 1e-6:.1f} ms", file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    return run_node(ServoNode, args, "servo_node", on_exit=_print_counts)


if __name__ == "__main__":
    sys.exit(main())
