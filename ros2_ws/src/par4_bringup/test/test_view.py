"""The Foxglove live view, seen by a WebSocket client (localhost) that subscribes to every channel
and decodes what it gets: a bag played by ``par4 view``'s player, and view_node on live topics."""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from par4_bag import synthetic
from par4_bag.reader import open_bag
from par4_bringup.foxglove_view import TOPICS, LoopView
from par4_bringup.view_bag import play
from par4_bringup.view_client import Client, annotation_lines, check_image
from par4_description import names
from par4_runtime.processes import NodeProcess, find_executable, ros_args
from par4_runtime.ros_env import ros_env

LAYOUT = Path(__file__).resolve().parents[4] / "docs" / "foxglove" / "par4_layout.json"


def test_a_bag_is_served_and_decoded(tmp_path):
    bag_dir = synthetic.write_bag(tmp_path / "b", frames=40)
    bag = open_bag(bag_dir)
    view = LoopView(port=0)
    client = Client(view.port)
    try:
        client.wait_subscribed(len(TOPICS))
        sent = play(bag_dir, view, speed=0)
        time.sleep(1.0)
    finally:
        client.close()
        view.stop()
    got = client.messages
    assert sent > 100
    images = got[TOPICS["image"]]
    assert len(images) == bag.topic("/camera/image_raw").count == 40
    assert {check_image(p) for _t, p in images} == {(synthetic.WIDTH, synthetic.HEIGHT)}
    lines = [annotation_lines(p) for _t, p in got[TOPICS["annotations"]]]
    assert len(lines) == 40 and all(len(ls) >= 1 for ls in lines)
    for ls in lines:  # each line clipped to the image: pairs of points on its border
        for pts in ls:
            assert len(pts) % 2 == 0 and len(pts) >= 2
            assert np.all(pts >= -1e-6) and np.all(pts[:, 0] <= synthetic.WIDTH + 1e-6)
    states = [json.loads(p) for _t, p in got[TOPICS["servo"]]]
    assert len(states) == bag.topic("/servo/status").count and len(states[0]["joint_velocities"]) == 4
    e = [s["error_norm"] for s in states]
    assert e[-1] < e[0]  # the synthetic run converges
    image_times = [t for t, _p in images]
    assert image_times == sorted(image_times) and image_times[0] >= bag.start_ns


def test_the_layout_opens_what_the_view_serves():
    layout = json.loads(LAYOUT.read_text())
    served = set(TOPICS.values())
    configs = layout["configById"]
    image = next(c for k, c in configs.items() if k.startswith("Image!"))
    assert image["imageMode"]["imageTopic"] == TOPICS["image"]
    assert image["imageMode"]["annotations"][TOPICS["annotations"]]["visible"]
    paths = [p["value"] for k, c in configs.items() if k.startswith("Plot!") for p in c["paths"]]
    assert f"{TOPICS['servo']}.error_norm" in paths
    assert {f"{TOPICS['servo']}.joint_velocities[{i}]" for i in range(4)} <= set(paths)
    three = next(c for k, c in configs.items() if k.startswith("3D!"))
    assert set(three["topics"]) <= served and three["followTf"] == names.BASE_FRAME

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert sorted(panels(layout["layout"])) == sorted(configs)


@pytest.mark.ros
def test_view_node_serves_live_topics(tmp_path, params):
    from sensor_msgs.msg import Image

    from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus
    from par4_runtime.image_cdr import STAMP_OFFSET, encode_image_prefix

    argv = [find_executable("view_node"), *ros_args({"port": 0})]
    proc = NodeProcess("view", argv, env=ros_env(), log_dir=tmp_path).start()
    context = rclpy.Context()
    rclpy.init(context=context)
    client = None
    try:
        end = time.monotonic() + 30
        port = None
        while port is None and time.monotonic() < end and proc.alive():
            for line in proc.log_text().splitlines():
                if "ws://" in line:
                    port = int(line.rsplit(":", 1)[1])
            time.sleep(0.1)
        assert port, proc.log_text()
        client = Client(port)
        client.wait_subscribed(len(TOPICS))
        node = rclpy.create_node("loop_stand_in", context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pub_image = node.create_publisher(Image, names.IMAGE, qos)
        pub_edges = node.create_publisher(LegEdges, names.LEG_EDGES, qos)
        pub_status = node.create_publisher(ServoStatus, names.SERVO_STATUS, qos)
        end = time.monotonic() + 10
        while pub_image.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        cam = params.camera
        prefix = bytearray(encode_image_prefix(names.CAMERA_FRAME, cam.height, cam.width, "mono8", cam.width))
        t0 = 1_700_000_000 * 10**9
        n = 50
        for k in range(n):
            t = t0 + k * 20_000_000
            struct.pack_into("<iI", prefix, STAMP_OFFSET, *divmod(t, 10**9))
            pub_image.publish(bytes(prefix) + bytes(cam.width * cam.height))
            msg = LegEdges(edges=[LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=[0.6, -0.8, 10.0 * i],
                                          valid=True) for i in range(8)])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 10**9)
            pub_edges.publish(msg)
            status = ServoStatus(state=1, error_norm=1.0 / (k + 1))
            status.header = msg.header
            pub_status.publish(status)
            time.sleep(0.02)
        time.sleep(1.0)
    finally:
        if client is not None:
            client.close()
        rclpy.shutdown(context=context)
        proc.stop()
    got = client.messages
    # best effort, queue 2: under load the view drops images (measured 31 of 50 at a load of 27), it
    # must not hold anything back; every one it gets is served whole
    assert len(got.get(TOPICS["image"], [])) >= n // 4
    assert {check_image(p) for _t, p in got[TOPICS["image"]]} == {(params.camera.width, params.camera.height)}
    assert len(got[TOPICS["annotations"]]) == n and len(got[TOPICS["servo"]]) == n
    assert [t for t, _p in got[TOPICS["servo"]]] == [t0 + k * 20_000_000 for k in range(n)]


def test_the_par4_view_command_serves_a_bag(tmp_path):
    import subprocess
    import sys

    bag_dir = synthetic.write_bag(tmp_path / "b", frames=20)
    proc = subprocess.Popen([sys.executable, "-m", "par4_bringup.cli", "view", str(bag_dir), "--port", "0",
                             "--speed", "0", "--wait", "3"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        line = proc.stdout.readline()
        assert "ws://127.0.0.1:" in line, line
        client = Client(int(line.split("ws://127.0.0.1:")[1].split()[0]))
        client.wait_subscribed(len(TOPICS))
        assert proc.wait(timeout=60) == 0
        time.sleep(0.2)
        client.close()
        assert len(client.messages[TOPICS["image"]]) == 20 and len(client.messages[TOPICS["annotations"]]) == 20
    finally:
        proc.kill()
    bad = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "view", str(tmp_path / "nothing")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "par4 view: error" in bad.stderr
