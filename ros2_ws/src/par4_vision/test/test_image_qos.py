"""The vision's image QoS: a best-effort camera driver (sensor-data QoS) connects with
``image_qos:=sensor_data`` and not with the default ``reliable``."""

from __future__ import annotations

import time
import uuid

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image

from par4_description import names
from par4_runtime.processes import NodeProcess, find_executable, ros_args
from par4_runtime.ros_env import ros_env

pytestmark = pytest.mark.ros


def matched(tmp_path, image_qos: str | None, publisher_qos: QoSProfile) -> tuple[int, str]:
    """(subscriptions the publisher matched, the vision's image subscription reliability)."""
    params = {} if image_qos is None else {"image_qos": image_qos}
    # a namespace of its own: a vision of an earlier test can stay in the graph until its lease ends
    namespace = f"/qos_{uuid.uuid4().hex[:8]}"
    argv = [find_executable("vision_node"), *ros_args(params, remap={"__ns": namespace})]
    proc = NodeProcess("vision", argv, env=ros_env(), log_dir=tmp_path).start()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("camera_driver", namespace=namespace, context=context)
        pub = node.create_publisher(Image, names.IMAGE, publisher_qos)
        topic = node.resolve_topic_name(names.IMAGE)
        end = time.monotonic() + 20.0
        while time.monotonic() < end and not node.get_subscriptions_info_by_topic(topic):
            time.sleep(0.05)
        subs = node.get_subscriptions_info_by_topic(topic)
        assert subs, "the vision node did not subscribe to the image"
        time.sleep(1.0)  # endpoint matching
        return pub.get_subscription_count(), subs[0].qos_profile.reliability.name
    finally:
        rclpy.shutdown(context=context)
        proc.stop()


def test_sensor_data_image_qos_connects_a_best_effort_camera(tmp_path):
    assert matched(tmp_path, "sensor_data", qos_profile_sensor_data) == (1, "BEST_EFFORT")


def test_default_reliable_image_qos_refuses_a_best_effort_camera(tmp_path):
    assert matched(tmp_path, None, qos_profile_sensor_data) == (0, "RELIABLE")


def test_sensor_data_still_takes_a_reliable_publisher(tmp_path):
    assert matched(tmp_path, "sensor_data", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))[0] == 1


def test_an_unknown_image_qos_is_refused(tmp_path):
    argv = [find_executable("vision_node"), *ros_args({"image_qos": "fast"})]
    proc = NodeProcess("vision", argv, env=ros_env(), log_dir=tmp_path).start()
    assert proc.proc.wait(timeout=60.0) == 2
    assert "image_qos" in proc.log_text()
