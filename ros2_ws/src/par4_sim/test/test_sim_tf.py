"""The simulator's TF in realtime mode: /tf_static from its parameters (latched), /tf with every
frame's stamp, and no /clock (realtime stays on the wall clock)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from tf2_msgs.msg import TFMessage

from par4_description import load_params, names
from par4_description.tf import camera_transform
from par4_sim.testing import start_sim

pytestmark = pytest.mark.ros


def test_realtime_sim_publishes_tf_and_no_clock(tmp_path):
    position = [0.02, 0.0, -2.45]
    sim = start_sim(tmp_path, camera_rate=50.0, **{"camera.position": position})
    context = rclpy.Context()
    rclpy.init(context=context)
    static, dynamic, image_stamps = [], [], []
    try:
        node = rclpy.create_node("tf_probe", context=context)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(TFMessage, names.TF_STATIC, static.append, latched)
        node.create_subscription(TFMessage, names.TF, dynamic.append, QoSProfile(depth=100))
        node.create_subscription(Image, names.IMAGE, lambda m: image_stamps.append(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), QoSProfile(depth=100))
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + 40
        while (len(dynamic) < 20 or not static) and time.monotonic() < end and sim.alive():
            executor.spin_once(timeout_sec=0.05)
        clock_publishers = node.count_publishers(names.CLOCK)
    finally:
        rclpy.shutdown(context=context)
        sim.stop()
    assert static and len(dynamic) >= 20, sim.log_text()
    [cam] = static[0].transforms
    assert (cam.header.frame_id, cam.child_frame_id) == (names.BASE_FRAME, names.CAMERA_FRAME)
    t = cam.transform.translation
    np.testing.assert_allclose([t.x, t.y, t.z], position)  # this node's parameters, not the file's
    r = cam.transform.rotation
    np.testing.assert_allclose([r.x, r.y, r.z, r.w], camera_transform(load_params().camera).rotation, atol=1e-12)
    children = [ts.child_frame_id for ts in dynamic[0].transforms]
    assert children == [names.NACELLE_FRAME, *names.ARM_FRAMES]
    tf_stamps = {ts.header.stamp.sec * 10**9 + ts.header.stamp.nanosec for m in dynamic for ts in m.transforms}
    common = set(image_stamps) & tf_stamps
    assert len(common) >= 15  # one /tf per frame, with the frame's stamp
    assert abs(max(common) * 1e-9 - time.time()) < 60  # realtime: wall-clock stamps
    assert clock_publishers == 0
