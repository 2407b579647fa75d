"""``view_node``: the running loop served to Foxglove (:class:`par4_bringup.foxglove_view.LoopView`).

``ros2 run par4_bringup view_node --ros-args -p port:=8765`` (or ``par4 demo --view``), then open
``ws://localhost:8765`` in Foxglove with the layout ``docs/foxglove/par4_layout.json``. The server
listens on 127.0.0.1 only (``host`` to change it). Images are taken best effort with a queue of 2
and converted in this process, so a slow viewer drops frames here and never holds the loop back.
"""

from __future__ import annotations

import sys

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from par4_bringup.foxglove_view import LoopView
from par4_description import names
from par4_interfaces.msg import LegEdges, ServoStatus
from par4_runtime.ros_main import declare_realtime_priority, run_node


class ViewNode(Node):
    def __init__(self) -> None:
        super().__init__("par4_view")
        port = self.declare_parameter("port", 8765, ParameterDescriptor(
            description="Foxglove WebSocket port (0: any free one, logged)", read_only=True)).value
        host = self.declare_parameter("host", "127.0.0.1", ParameterDescriptor(
            description="address the server listens on", read_only=True)).value
        declare_realtime_priority(self)
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"port must be an integer in [0, 65535], got {port!r}")
        self.view = LoopView(host=str(host), port=port)
        images = QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(Image, names.IMAGE, self._guard(self.view.image_cdr), images, raw=True)
        self.create_subscription(LegEdges, names.LEG_EDGES, self._guard(self.view.edges), reliable)
        self.create_subscription(LegEdges, names.SERVO_DESIRED_EDGES, self._guard(lambda m: self.view.edges(m, True)),
                                 latched)
        self.create_subscription(ServoStatus, names.SERVO_STATUS, self._guard(self.view.status), reliable)
        self.create_subscription(MarkerArray, names.ROBOT_MARKERS, self._guard(self.view.markers), QoSProfile(depth=2))
        self.create_subscription(TFMessage, names.TF, self._guard(self.view.tf), QoSProfile(depth=100))
        self.create_subscription(TFMessage, names.TF_STATIC, self._guard(self.view.tf), latched)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.view.port}")

    def _guard(self, fn):
        def call(msg) -> None:
            try:
                fn(msg)
            except Exception as exc:  # a malformed message is dropped from the view, never kills it
                self.get_logger().warning(f"view: message dropped ({type(exc).__name__}: {exc})",
                                          throttle_duration_sec=2.0)
        return call

    def destroy_node(self) -> None:
        self.view.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(ViewNode, args, "view_node", refused=(ValueError,))


if __name__ == "__main__":
    sys.exit(main())
