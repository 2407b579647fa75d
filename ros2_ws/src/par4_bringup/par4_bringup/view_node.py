"""``view_node``: the running loop served to Foxglove (:class:`par4_bringup.foxglove_view.LoopView`).

``ros2 run par4_bringup view_node --ros-args -p port:=8765`` (or ``par4 demo --view``), then open
``ws://localhost:8765`` in Foxglove with the layout ``docs/foxglove/par4_layout.json``. The server
listens on 127.0.0.1 only (``host`` to change it).

The view must never slow the loop, nor the recorder beside it: the whole process (every thread,
the SDK's server threads included) runs at ``niceness`` (10: below the recorder and the loop).
Images are taken best effort with a queue of 3 and sent as the image policy says
(``image_every``, ``image_scale``); the small messages are taken reliable with a queue of 100.
Every queue is ``KEEP_LAST``: a view behind loses the oldest (counted from the publisher's
sequence numbers) and never holds a publisher back. Nothing is taken message by message: every
``batch_period`` (10 ms) the node takes all that came and sends it in one burst, every message
read from its CDR bytes (no rclpy message objects on the way). The SDK queues at most ``message_backlog``
messages per client, dropping the oldest. What was received, sent, skipped and lost goes on
``/par4/view`` once a second and into the log at exit (``view: image N received, N sent, ...``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from par4_bringup.foxglove_view import BATCH_PERIOD, IMAGE_QUEUE, MESSAGE_BACKLOG, VIEW_NICENESS, ImagePolicy, LoopView
from par4_description import names
from par4_interfaces.msg import LegEdges, ServoStatus
from par4_runtime.ros_main import declare_realtime_priority, run_node
from par4_runtime.ros_spin import take_on_demand, take_queued
from par4_runtime.sequence import SequenceGaps


def set_niceness(value: int) -> str:
    """Set every thread of this process (and those they start later) to nice ``value`` (Linux:
    the nice value is per thread). Returns "" or why it was not done; never raises."""
    if not os.path.isdir("/proc/self/task"):
        return "no /proc/self/task: niceness left as it is"
    try:
        for tid in os.listdir("/proc/self/task"):
            with contextlib.suppress(ProcessLookupError):  # a thread that just ended
                os.setpriority(os.PRIO_PROCESS, int(tid), value)
    except OSError as exc:  # lowering the niceness needs CAP_SYS_NICE
        return f"nice {value} not permitted ({exc.strerror})"
    return ""


def _float_param(node: Node, name: str, default: float, low: float, high: float, description: str) -> float:
    value = node.declare_parameter(name, default, ParameterDescriptor(description=description,
                                                                      read_only=True)).value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
    return float(value)


def _int_param(node: Node, name: str, default: int, low: int, high: int, description: str) -> int:
    value = node.declare_parameter(name, default, ParameterDescriptor(description=description,
                                                                      read_only=True)).value
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return value


class ViewNode(Node):
    def __init__(self) -> None:
        super().__init__("par4_view")
        port = _int_param(self, "port", 8765, 0, 65535, "Foxglove WebSocket port (0: any free one, logged)")
        host = self.declare_parameter("host", "127.0.0.1", ParameterDescriptor(
            description="address the server listens on", read_only=True)).value
        nice = _int_param(self, "niceness", VIEW_NICENESS, -20, 19,
                          "nice value of the whole view process (10: the loop and the recorder go first)")
        policy = ImagePolicy(
            every=_int_param(self, "image_every", 1, 1, 1000, "send one camera image in this many (1: all)"),
            scale=_int_param(self, "image_scale", 1, 1, 16,
                             "divide each side of the images sent by this (1: full size)"))
        backlog = _int_param(self, "message_backlog", MESSAGE_BACKLOG, 1, 100000,
                             "messages the server queues per client, the oldest dropped beyond")
        declare_realtime_priority(self)
        why = set_niceness(nice)  # before the server's threads start: they inherit it
        if why:
            self.get_logger().warning(why)
        self.view = LoopView(host=str(host), port=port, policy=policy, message_backlog=backlog)
        self.gaps = {k: SequenceGaps() for k in ("image", "edges", "status")}
        period = _float_param(self, "batch_period", BATCH_PERIOD, 0.001, 1.0,
                              "how often the view takes what came and sends it, in one burst [s]")
        # KEEP_LAST queues: a view behind loses the oldest, never holds a publisher back; the image
        # queue holds one batch period at 250 Hz, so that a view short of CPU sends the newest images
        # (at the rate it can) rather than old ones late
        images = QoSProfile(depth=IMAGE_QUEUE, reliability=ReliabilityPolicy.BEST_EFFORT)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # Everything is read from its CDR bytes (rclpy's message objects cost more than the view's own
        # work; leg_edges and servo/status through rclpy's deserialisation only when they have another
        # layout), markers and TF forwarded as they are. The inputs are not waited on one by one: every
        # batch_period the view takes all that came and sends it in one burst, so that the SDK's server
        # thread (and the client) wake once per burst instead of once per message, which is what a
        # message costs most on a virtual machine (docs/results.md, "Live view").
        self._inputs: list[tuple[Any, Callable[..., None], bool]] = []
        self._input(Image, names.IMAGE, self._counted("image", self.view.image_cdr), images, with_info=True)
        self._input(TFMessage, names.TF, self._guard(self.view.tf_cdr), QoSProfile(depth=100))
        self._input(TFMessage, names.TF_STATIC, self._guard(lambda d: self.view.tf_cdr(d, static=True)), latched)
        self._input(LegEdges, names.SERVO_DESIRED_EDGES, self._guard(lambda d: self._edges(d, True)), latched)
        self._input(LegEdges, names.LEG_EDGES, self._counted("edges", self._edges), reliable, with_info=True)
        self._input(ServoStatus, names.SERVO_STATUS, self._counted("status", self._status), reliable, with_info=True)
        self._input(MarkerArray, names.ROBOT_MARKERS, self._guard(self.view.markers_cdr), QoSProfile(depth=2))
        self.create_timer(period, self._batch)
        self.create_timer(1.0, self.view.publish_stats)  # also when no input comes
        self.get_logger().info(f"images: one in {policy.every}, 1/{policy.scale} of each side; nice {nice}; "
                               f"sent every {period * 1e3:g} ms; at most {backlog} messages queued per client")
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.view.port}")

    def _input(self, msg_type: Any, topic: str, fn: Callable[..., None], qos: QoSProfile,
               with_info: bool = False) -> None:
        """A raw subscription taken only by :meth:`_batch`: ``fn(data)`` (``fn(data, info)``)."""
        sub = self.create_subscription(msg_type, topic, lambda _m: None, qos, raw=True)
        take_on_demand(sub)
        self._inputs.append((sub, fn, with_info))

    def _batch(self) -> None:
        """Take every message that came since the last batch, oldest first per input, and send it."""
        for sub, fn, with_info in self._inputs:
            for data, info in take_queued(sub):
                if with_info:
                    fn(data, info)
                else:
                    fn(data)

    def _edges(self, data: bytes, desired: bool = False) -> None:
        self.view.edges_any(data, lambda d: deserialize_message(d, LegEdges), desired)

    def _status(self, data: bytes) -> None:
        self.view.status_any(data, lambda d: deserialize_message(d, ServoStatus))

    def _guard(self, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        def call(msg: Any) -> None:
            try:
                fn(msg)
            except Exception as exc:  # a malformed message is dropped from the view, never kills it
                self.get_logger().warning(f"view: message dropped ({type(exc).__name__}: {exc})",
                                          throttle_duration_sec=2.0)
        return call

    def _counted(self, stream: str, fn: Callable[[Any], None]) -> Callable[[Any, Any], None]:
        """The callback of ``stream``, with the messages lost before it counted (sequence holes)."""
        guarded, gaps = self._guard(fn), self.gaps[stream]
        topic = {"image": names.IMAGE, "edges": names.LEG_EDGES, "status": names.SERVO_STATUS}[stream]

        def counted(msg: Any, info: Any) -> None:
            gaps.publishers = self.count_publishers(topic) if gaps.last is None else gaps.publishers
            lost = gaps.update_info(info)
            if lost:
                self.view.lost(stream, lost)
            guarded(msg)
        return counted

    def destroy_node(self) -> None:
        self.view.stop()
        print(f"[par4_view] view: {self.view.stats.line()}", file=sys.stderr, flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(ViewNode, args, "view_node", refused=(ValueError,))


if __name__ == "__main__":
    sys.exit(main())
