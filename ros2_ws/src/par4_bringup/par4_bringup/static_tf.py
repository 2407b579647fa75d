"""``static_tf_node``: /tf_static par4_base -> par4_camera_optical_frame from the model's parameter
file, for runs without the simulator (a real robot and camera), where nothing else publishes it.

``ros2 run par4_bringup static_tf_node --ros-args -p params_file:=my_par4.yaml`` (any model key
may be overridden with ``-p camera.position:=[...]``). With the simulator running, do not start
it: the simulator publishes the world's camera pose on /tf_static itself.
"""

from __future__ import annotations

import sys

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from par4_description import names
from par4_description.tf import camera_transform
from par4_runtime.node_params import declare_model_parameters
from par4_runtime.ros_main import declare_realtime_priority, run_node


class StaticTfNode(Node):
    def __init__(self) -> None:
        super().__init__("par4_static_tf")
        params = declare_model_parameters(self)
        declare_realtime_priority(self)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub = self.create_publisher(TFMessage, names.TF_STATIC, latched)
        t = camera_transform(params.camera)
        msg = TFMessage()
        ts = TransformStamped()
        ts.header.stamp = self.get_clock().now().to_msg()
        ts.header.frame_id, ts.child_frame_id = t.parent, t.child
        ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = t.translation
        r = ts.transform.rotation
        r.x, r.y, r.z, r.w = t.rotation
        msg.transforms = [ts]
        self.pub.publish(msg)
        self.get_logger().info(f"/tf_static {t.parent} -> {t.child}: t {t.translation} m, q {t.rotation}")


def main(args: list[str] | None = None) -> int:
    return run_node(StaticTfNode, args, "static_tf_node", refused=(ValueError,))


if __name__ == "__main__":
    sys.exit(main())
