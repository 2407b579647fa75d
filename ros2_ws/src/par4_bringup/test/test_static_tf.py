"""static_tf_node: the model's camera pose on /tf_static (latched), for runs without the simulator."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from par4_description import names
from par4_description.tf import Transform, camera_transform
from par4_runtime.processes import NodeProcess, find_executable, ros_args
from par4_runtime.ros_env import ros_env

pytestmark = pytest.mark.ros


def test_static_tf_node_latches_the_model_camera_pose(tmp_path, params):
    position = [0.01, -0.02, -2.4]
    argv = [find_executable("static_tf_node"), *ros_args({"camera.position": position})]
    proc = NodeProcess("static_tf", argv, env=ros_env(), log_dir=tmp_path).start()
    context = rclpy.Context()
    rclpy.init(context=context)
    got: list[TFMessage] = []
    try:
        time.sleep(3.0)  # subscribe late: the message must come from the latched history
        node = rclpy.create_node("tf_listener", context=context)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(TFMessage, names.TF_STATIC, got.append, latched)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + 20
        while not got and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    finally:
        rclpy.shutdown(context=context)
        code = proc.stop()
    assert got, proc.log_text()
    [ts] = got[0].transforms
    assert (ts.header.frame_id, ts.child_frame_id) == (names.BASE_FRAME, names.CAMERA_FRAME)
    v, r = ts.transform.translation, ts.transform.rotation
    expected = camera_transform(params.camera)
    np.testing.assert_allclose([v.x, v.y, v.z], position)
    np.testing.assert_allclose(Transform("", "", (0, 0, 0), (r.x, r.y, r.z, r.w)).matrix(),
                               Transform("", "", (0, 0, 0), expected.rotation).matrix(), atol=1e-12)
    assert code in (0, -2, 130), proc.log_text()
