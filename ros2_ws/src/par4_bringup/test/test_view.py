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
        view.publish_stats()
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
    # what the view says it sent is what the client got (the last /par4/view, at stop)
    stats = client.view_stats
    assert stats["image"] == {"received": 40, "sent": 40, "skipped": 0, "unwatched": 0, "lost": 0}
    assert stats["status"]["sent"] == len(states) and stats["edges"]["sent"] == len(lines)


def test_tf_and_markers_go_on_as_their_cdr_and_static_tf_reaches_a_late_client(params):
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import Marker, MarkerArray

    from par4_description.tf import camera_transform, robot_transforms
    from par4_runtime.cdr import tf_message_cdr

    t0 = 1_700_000_000 * 10**9 + 5
    static = tf_message_cdr(t0, [camera_transform(params.camera)])
    view = LoopView(port=0)
    client = None
    try:
        view.tf_cdr(static, static=True)  # before any client: latched in ROS, kept here
        client = Client(view.port)
        client.wait_subscribed(len(TOPICS))
        moving = [tf_message_cdr(t0 + k * 4_000_000, robot_transforms(params.robot, np.zeros(4),
                                                                        np.array([0.0, 0.0, -0.9, 0.1 * k])))
                  for k in range(5)]
        for data in moving:
            view.tf_cdr(data)
        markers = MarkerArray(markers=[Marker(ns="leg", id=i, type=Marker.CYLINDER) for i in range(3)])
        markers.markers[0].header.stamp.sec, markers.markers[0].header.stamp.nanosec = 1_700_000_001, 7
        view.markers_cdr(serialize_message(markers))
        time.sleep(0.5)
    finally:
        if client is not None:
            client.close()
        view.stop()
    tf = client.messages[TOPICS["tf"]]
    assert [p for _t, p in tf] == [static, *moving]  # the bytes as they came
    for t, p in tf:
        h = deserialize_message(p, TFMessage).transforms[0].header
        assert t == h.stamp.sec * 10**9 + h.stamp.nanosec
    assert deserialize_message(tf[0][1], TFMessage).transforms[0].child_frame_id == names.CAMERA_FRAME
    (t, p), = client.messages[TOPICS["markers"]]
    assert t == 1_700_000_001 * 10**9 + 7 and len(deserialize_message(p, MarkerArray).markers) == 3
    assert client.channels_by_topic()[TOPICS["tf"]]["schemaName"] == "tf2_msgs/msg/TFMessage"
    assert client.channels_by_topic()[TOPICS["tf"]]["encoding"] == "cdr"


def _cdr_image(width: int = 64, height: int = 48, encoding: str = "mono8", bpp: int = 1, pad: int = 0):
    from par4_runtime.image_cdr import STAMP_OFFSET, decode_image, encode_image_prefix

    step = width * bpp + pad
    prefix = bytearray(encode_image_prefix(names.CAMERA_FRAME, height, width, encoding, step))
    struct.pack_into("<iI", prefix, STAMP_OFFSET, 1_700_000_123, 456_789)
    pixels = np.random.default_rng(3).integers(0, 255, step * height, dtype=np.uint8)
    return decode_image(bytes(prefix) + pixels.tobytes()), pixels.reshape(height, step)


def test_a_full_size_image_goes_on_as_its_own_cdr_bytes_on_a_ros2msg_channel():
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    img, rows = _cdr_image(pad=3)
    data = bytes(img.data.base)
    view = LoopView(port=0)
    try:
        client = Client(view.port)
        client.wait_subscribed(len(TOPICS))
        view.image_cdr(data)
        time.sleep(0.5)
    finally:
        client.close()
        view.stop()
    (t, payload), = client.messages[TOPICS["image"]]
    assert payload == data and t == img.stamp_ns
    ch = client.channels_by_topic()[TOPICS["image"]]
    assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", "sensor_msgs/msg/Image", "ros2msg")
    assert "uint8[] data" in ch["schema"]  # Foxglove decodes the CDR with this definition
    m = deserialize_message(payload, Image)
    assert (m.width, m.height, m.step, m.encoding, m.header.frame_id) == (64, 48, 67, "mono8", names.CAMERA_FRAME)
    assert bytes(m.data) == rows.tobytes()


def test_annotations_payload_decodes_as_the_sdks_image_annotations():
    from foxglove.messages import Color, ImageAnnotations, Point2, PointsAnnotation, PointsAnnotationType, Timestamp

    from par4_bringup.foxglove_view import annotations_payload
    from par4_bringup.view_client import protobuf_fields

    pts = np.array([[0.0, 10.5], [639.0, 400.25], [3.0, 0.0], [100.0, 479.0]])
    groups = [(pts, (0.1, 0.9, 0.2, 1.0)), (pts[:2], (1.0, 0.6, 0.1, 1.0))]
    t = 1_700_000_000 * 10**9 + 123
    mine = annotations_payload(t, [([tuple(map(tuple, g[i:i + 2])) for i in range(0, len(g), 2)], c)
                                   for g, c in ((p.tolist(), c) for p, c in groups)])
    sdk = ImageAnnotations(points=[PointsAnnotation(
        timestamp=Timestamp(*divmod(t, 10**9)), type=PointsAnnotationType.LineList,
        points=[Point2(x=u, y=v) for u, v in p.tolist()], outline_color=Color(r=c[0], g=c[1], b=c[2], a=c[3]),
        thickness=2.0) for p, c in groups]).encode()
    assert [a.tolist() for a in annotation_lines(mine)] == [a.tolist() for a in annotation_lines(sdk)] == [
        pts.tolist(), pts[:2].tolist()]
    for a, b in zip(protobuf_fields(mine)[2], protobuf_fields(sdk)[2], strict=True):
        fa, fb = protobuf_fields(a), protobuf_fields(b)
        # the same stamp, type, colour and thickness (the SDK leaves a 0.0 coordinate out: proto3)
        assert {k: fa[k] for k in (1, 2, 4, 7)} == {k: fb[k] for k in (1, 2, 4, 7)} and set(fa) == set(fb)


@pytest.mark.parametrize(("encoding", "bpp"), [("mono8", 1), ("rgb8", 3), ("mono16", 2)])
def test_a_downscaled_image_keeps_every_other_row_and_column(encoding, bpp):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    from par4_bringup.view_cdr import scaled_image_cdr

    img, rows = _cdr_image(width=65, height=47, encoding=encoding, bpp=bpp, pad=2)
    m = deserialize_message(scaled_image_cdr(img, scale=2), Image)
    assert (m.width, m.height, m.step, m.encoding) == (33, 24, 33 * bpp, encoding)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (img.sec, img.nanosec, img.frame_id)
    expect = rows[::2, :65 * bpp].reshape(24, 65, bpp)[:, ::2]
    assert bytes(m.data) == expect.tobytes()


def test_a_bad_image_policy_or_encoding_is_refused():
    from par4_bringup.foxglove_view import ImagePolicy
    from par4_bringup.view_cdr import scaled_image_cdr

    for bad in ({"every": 0}, {"scale": 1.5}, {"every": True}):
        with pytest.raises(ValueError, match="must be an integer >= 1"):
            ImagePolicy(**bad)
    img, _ = _cdr_image(encoding="yuv422", bpp=2)
    with pytest.raises(ValueError, match="cannot downscale"):
        scaled_image_cdr(img, scale=2)


@pytest.mark.parametrize("seed", range(4))
def test_the_servo_status_read_from_its_cdr_is_rclpys(seed):
    from rclpy.serialization import serialize_message

    from par4_bringup.view_cdr import servo_status_fields
    from par4_interfaces.msg import ServoStatus

    rng = np.random.default_rng(seed)
    # strings of every length mod 4 and mod 8, so that each alignment after them is exercised
    m = ServoStatus(state=int(rng.integers(0, 7)), reason="r" * int(rng.integers(0, 9)),
                    feature_space="pixel"[:int(rng.integers(0, 6))], error_norm=float(rng.normal()),
                    twist=rng.normal(size=4).tolist(), joint_velocities=rng.normal(size=4).tolist(),
                    edge_error_sq=rng.random(8).tolist(), edge_used=[bool(b) for b in rng.integers(0, 2, 8)],
                    error=rng.normal(size=24).tolist(), condition_number=3.0, reasons=[1, 2][:seed % 3])
    m.header.frame_id = "f" * int(rng.integers(0, 7))
    m.header.stamp.sec, m.header.stamp.nanosec = 1_700_000_000 + seed, 999_999_999 - seed
    sec, nanosec, state, reason, e, twist, qdot = servo_status_fields(serialize_message(m))
    assert (sec, nanosec, state, reason) == (m.header.stamp.sec, m.header.stamp.nanosec, m.state, m.reason)
    assert e == m.error_norm and list(twist) == list(m.twist) and list(qdot) == list(m.joint_velocities)


def test_a_malformed_servo_status_is_refused():
    from rclpy.serialization import serialize_message

    from par4_bringup.view_cdr import ServoCdrError, servo_status_fields
    from par4_interfaces.msg import ServoStatus

    good = serialize_message(ServoStatus(reason="x" * 50))
    for bad in (b"", b"\x00\x00\x00\x00" + good[4:], good[:40], good[:-29]):
        with pytest.raises(ServoCdrError):
            servo_status_fields(bad)


def brute_force_clip(p, width, height):
    """The farthest two of the line's crossings with the image's four sides (the oracle)."""
    a, b, c = (float(v) for v in p[:3])
    pts = []
    if abs(b) > 1e-12:
        pts += [(u, -(a * u + c) / b) for u in (0.0, float(width)) if 0.0 <= -(a * u + c) / b <= height]
    if abs(a) > 1e-12:
        pts += [(-(b * v + c) / a, v) for v in (0.0, float(height)) if 0.0 <= -(b * v + c) / a <= width]
    if len(pts) < 2:
        return None
    return max(((p0, p1) for p0 in pts for p1 in pts),
               key=lambda e: (e[0][0] - e[1][0]) ** 2 + (e[0][1] - e[1][1]) ** 2)


def test_clip_segment_gives_the_farthest_crossings_of_the_image_sides():
    from par4_bag.annotations import clip_segment

    rng = np.random.default_rng(7)
    lines = [(*n, -(n @ rng.uniform([-50, -50], [690, 530]))) for n in rng.normal(size=(500, 2))]
    lines += [(1.0, 0.0, -320.0), (0.0, 1.0, -240.0), (1.0, -1.0, 0.0), (1.0, 1.0, 10.0), (0.0, 1.0, 0.0)]
    clipped = 0
    for a, b, c in lines:
        mine, ref = clip_segment(a, b, c, 640.0, 480.0), brute_force_clip((a, b, c), 640, 480)
        assert (mine is None) == (ref is None), (a, b, c)
        if ref is not None:
            clipped += 1
            assert np.allclose(sorted(mine), sorted(ref), atol=1e-9), (a, b, c, mine, ref)
    assert clipped > 300


@pytest.mark.parametrize("frame_id", ["", "c", "cam", "par4_camera_optical_frame"])
def test_leg_edge_lines_reads_what_rclpy_wrote_padded_or_not(frame_id):
    from rclpy.serialization import serialize_message

    from par4_interfaces.msg import LegEdge, LegEdges
    from par4_runtime.edges_cdr import EdgesCdrError, leg_edge_lines

    rng = np.random.default_rng(len(frame_id))
    normals = rng.normal(size=(8, 3))
    valid = [True, False, True, True, False, True, True, True]
    msg = LegEdges(edges=[LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=normals[i].tolist(),
                                  normal_camera=rng.normal(size=3).tolist(), residual=0.5, num_samples=9 + i,
                                  valid=valid[i], status=i) for i in range(8)])
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_001, 42
    data = serialize_message(msg)
    # a message object published over DDS carries padding to 4 bytes (seen: 538 -> 540 bytes)
    for tail in {bytes(-len(data) % 4), b""}:
        sec, nanosec, lines = leg_edge_lines(data + tail)
        assert (sec, nanosec) == (1_700_000_001, 42)
        assert lines == [tuple(normals[i]) for i in range(8) if valid[i]]
    swapped = LegEdges(edges=[msg.edges[1], msg.edges[0], *msg.edges[2:]])
    seven = serialize_message(LegEdges(edges=msg.edges[:7]))
    for bad in (data + bytes(4), data[:-3], serialize_message(swapped), seven, b"\x00\x00" + data[2:]):
        with pytest.raises(EdgesCdrError):
            leg_edge_lines(bad)


def test_edges_read_from_their_cdr_draw_what_the_message_objects_draw():
    from rclpy.serialization import serialize_message

    from par4_interfaces.msg import LegEdge, LegEdges
    from par4_runtime.edges_cdr import EdgesCdrError

    msg = LegEdges(edges=[LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=[0.6, -0.8, 40.0 * i + 10],
                                  valid=i != 3) for i in range(8)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000, 5
    desired = LegEdges(edges=[LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=[0.0, 1.0, -30.0 * i - 5],
                                      valid=True) for i in range(8)])
    view = LoopView(port=0)
    try:
        client = Client(view.port)
        client.wait_subscribed(len(TOPICS))
        view.edges(desired, desired=True)
        view.edges(msg)
        view.edges_cdr(serialize_message(desired), desired=True)
        view.edges_cdr(serialize_message(msg))
        with pytest.raises(EdgesCdrError):  # 2 edges: not what the vision publishes (the node decodes it then)
            view.edges_cdr(serialize_message(LegEdges(edges=msg.edges[:2])))
        time.sleep(0.5)
    finally:
        client.close()
        view.stop()
    (t0, objects), (t1, cdr) = client.messages[TOPICS["annotations"]]
    assert t0 == t1
    assert t0 == t1 == 1_700_000_000 * 10**9 + 5 and cdr == objects
    assert [len(ls) for ls in annotation_lines(cdr)] == [16, 14]  # desired 8, detected 7 valid: 2 points each


def test_the_image_policy_sends_one_in_every_and_counts_the_rest():
    from par4_bringup.foxglove_view import ImagePolicy

    img, _ = _cdr_image()
    data = bytes(img.data.base) if img.data.base is not None else None
    view = LoopView(port=0, policy=ImagePolicy(every=3, scale=2))
    try:
        for _ in range(5):  # no client yet: nothing converted, counted as unwatched or skipped
            view.image_cdr(data)
        client = Client(view.port)
        client.wait_subscribed(len(TOPICS))
        for _ in range(9):
            view.image_cdr(data)
        time.sleep(0.5)
    finally:
        view.stop()
        time.sleep(0.3)
        client.close()
    c = view.stats.streams["image"]
    assert (c.received, c.sent, c.skipped, c.unwatched, c.lost) == (14, 3, 9, 2, 0)
    assert client.count(TOPICS["image"]) == 3
    assert {check_image(p) for _t, p in client.messages[TOPICS["image"]]} == {(32, 24)}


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

    # one image in 2; a backlog no test load can fill, so that the client gets all the view sends
    argv = [find_executable("view_node"), *ros_args({"port": 0, "image_every": 2, "message_backlog": 100000})]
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
        # every thread of the view (DDS's, the server's, Python's) at nice 10, below the loop and the recorder
        tasks = Path(f"/proc/{proc.pid}/task")
        nice = {int((t / "stat").read_text().rsplit(")", 1)[1].split()[16]) for t in tasks.iterdir()}
        assert nice == {10} and len(list(tasks.iterdir())) > 3, nice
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
        end = time.monotonic() + 20  # the view's counts come once a second
        while time.monotonic() < end and (client.view_stats or {}).get("status", {}).get("received", 0) < n:
            time.sleep(0.1)
        time.sleep(1.2)  # one more /par4/view: every image the view took is in it
    finally:
        if client is not None:
            client.close()
        rclpy.shutdown(context=context)
        proc.stop()
    got, stats = client.messages, client.view_stats
    assert stats is not None, proc.log_text()
    # best effort, queue 8: under load the view loses images (counted from the sequence numbers);
    # of those it takes, it sends one in 2, and the client gets each one it sends, whole
    im = stats["image"]
    assert im["received"] >= 1 and im["received"] + im["lost"] <= n
    assert im["sent"] == (im["received"] + 1) // 2 and im["skipped"] == im["received"] - im["sent"]
    assert client.count(TOPICS["image"]) == im["sent"]
    assert {check_image(p) for _t, p in got[TOPICS["image"]]} == {(params.camera.width, params.camera.height)}
    # the small messages go at the full rate (reliable)
    assert stats["status"]["received"] == stats["status"]["sent"] == n and stats["edges"]["sent"] == n
    assert client.count(TOPICS["annotations"]) == n and client.count(TOPICS["servo"]) == n
    assert [t for t, _p in got[TOPICS["servo"]]] == [t0 + k * 20_000_000 for k in range(n)]
    assert "view: image " in proc.log_text() and f"status {n} received, {n} sent" in proc.log_text()


@pytest.mark.ros
def test_a_bad_batch_period_is_refused():
    import subprocess

    for bad in (0.0, 2.0):
        r = subprocess.run([find_executable("view_node"), *ros_args({"port": 0, "batch_period": bad})],
                           env=ros_env(), capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "batch_period must be a number in [0.001, 1.0]" in r.stderr, r.stderr


@pytest.mark.ros
def test_a_stopped_view_holds_no_publisher_back_and_counts_what_it_lost(tmp_path):
    import signal

    from par4_interfaces.msg import ServoStatus

    # the queued messages go out in one burst after SIGCONT: a backlog that holds them all, so that
    # the client gets every one the view sent (the SDK drops the oldest beyond it)
    proc = NodeProcess("view", [find_executable("view_node"), *ros_args({"port": 0, "message_backlog": 100000})],
                       env=ros_env(), log_dir=tmp_path).start()
    context = rclpy.Context()
    rclpy.init(context=context)
    client = None
    t0 = 1_700_000_000 * 10**9

    def until(cond, timeout=30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            time.sleep(0.05)
        return cond()

    try:
        assert until(lambda: "ws://" in proc.log_text() or not proc.alive()), proc.log_text()
        client = Client(int(next(ln for ln in proc.log_text().splitlines() if "ws://" in ln).rsplit(":", 1)[1]))
        client.wait_subscribed(len(TOPICS))
        node = rclpy.create_node("loop_stand_in", context=context)
        pub = node.create_publisher(ServoStatus, names.SERVO_STATUS, QoSProfile(depth=10))
        assert until(lambda: pub.get_subscription_count() > 0)

        def publish(k: int) -> None:
            msg = ServoStatus(state=1, error_norm=1.0)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0 + k, 10**9)
            pub.publish(msg)

        publish(0)
        assert until(lambda: client.count(TOPICS["servo"]) == 1)
        proc.send(signal.SIGSTOP)  # the view takes nothing now
        try:
            for k in range(1, 400):  # reliable, KEEP_LAST: returns although the reader is stopped
                publish(k)
        finally:
            proc.send(signal.SIGCONT)
        # A stop longer than the profile's 3 s lease (a loaded host publishing slowly) drops the
        # view's participant: the writer matches it again only after its next announcement, and what
        # it wrote before that is lost to the view by design (what reached its shared-memory port before
        # the drop still arrives). So publish until one written after SIGCONT arrives, then once more.
        last = 400
        publish(last)
        end = time.monotonic() + 60
        while time.monotonic() < end and max(client.log_times.get(TOPICS["servo"], [0])) < t0 + 400:
            time.sleep(0.1)
            last += 1
            publish(last)
        last += 1
        publish(last)
        assert until(lambda: t0 + last in client.log_times.get(TOPICS["servo"], ()), 30), proc.log_text()
        assert until(lambda: (st := (client.view_stats or {}).get("status", {})).get("received", 0)
                     + st.get("lost", 0) == last + 1, 10), client.view_stats
    finally:
        if client is not None:
            client.close()
        rclpy.shutdown(context=context)
        proc.stop()
    st = client.view_stats["status"]
    print(f"view status counts: {st}")
    # the queue kept the newest, the rest was lost before the view and counted
    assert 0 < st["lost"] < last and st["received"] == st["sent"] == client.count(TOPICS["servo"])
    times = client.log_times[TOPICS["servo"]]
    assert times == sorted(times) and times[0] == t0 and times[-1] == t0 + last


def test_the_par4_view_command_serves_a_bag(tmp_path):
    import subprocess
    import sys

    bag_dir = synthetic.write_bag(tmp_path / "b", frames=20)
    proc = subprocess.Popen([sys.executable, "-m", "par4_bringup.cli", "view", str(bag_dir), "--port", "0",
                             "--speed", "0", "--wait", "3", "--image-every", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()
        assert "ws://127.0.0.1:" in line, line
        client = Client(int(line.split("ws://127.0.0.1:")[1].split()[0]))
        client.wait_subscribed(len(TOPICS))
        assert proc.wait(timeout=60) == 0
        time.sleep(0.2)
        client.close()
        # one image in 2, every annotation
        assert len(client.messages[TOPICS["image"]]) == 10 and len(client.messages[TOPICS["annotations"]]) == 20
    finally:
        proc.kill()
    bad = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "view", str(tmp_path / "nothing")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "par4 view: error" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "view", str(bag_dir), "--image-scale", "0"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "image scale must be an integer >= 1" in bad.stderr


def test_the_demo_view_sends_every_image_up_to_100_hz_and_one_in_n_above_in_realtime(params):
    from par4_bringup.demo import DemoConfig, node_parameters
    from par4_bringup.demo_args import check_demo_config

    pose = np.asarray(params.start_pose, dtype=float)

    def view(**kw):
        return node_parameters(DemoConfig(mode="realtime", view_port=0, **kw), params, pose, pose, Path("b"))["view"]

    assert view(camera_rate=100.0)["image_every"] == 1 and view(camera_rate=100.0)["image_scale"] == 1
    assert view(camera_rate=150.0)["image_every"] == 2 and view(camera_rate=250.0)["image_every"] == 3
    lockstep = node_parameters(DemoConfig(mode="lockstep", view_port=0), params, pose, pose, Path("b"))["view"]
    assert lockstep["image_every"] == 1  # lockstep runs at the pace it can: every image
    assert view(camera_rate=250.0, view_image_every=1, view_image_scale=2, view_niceness=5) | {"port": 0} == {
        "port": 0, "image_every": 1, "image_scale": 2, "niceness": 5, "realtime_priority": 1}
    for bad in ({"view_image_every": 0}, {"view_image_scale": 17}, {"view_image_scale": 1.5}):
        with pytest.raises(ValueError, match="--view-image-"):
            check_demo_config(DemoConfig(**bad), params, pose, pose)
    for bad in (20, -21, 1.5, True):
        with pytest.raises(ValueError, match="--view-niceness"):
            check_demo_config(DemoConfig(view_niceness=bad), params, pose, pose)


def test_the_demo_view_runs_at_nice_0_beside_a_fifo_loop_and_below_a_normal_one(params):
    from par4_bringup.demo import DemoConfig, node_parameters
    from par4_bringup.foxglove_view import VIEW_NICENESS

    pose = np.asarray(params.start_pose, dtype=float)

    def nice(**kw):
        return node_parameters(DemoConfig(view_port=0, **kw), params, pose, pose, Path("b"))["view"]["niceness"]

    assert nice(mode="realtime", rt_priority=10) == 0  # the loop preempts the view whatever its nice
    assert nice(mode="realtime", rt_priority=0) == VIEW_NICENESS == 10  # the view yields to the loop
    assert nice(mode="lockstep", rt_priority=10) == VIEW_NICENESS


def test_the_demo_view_runs_at_fifo_below_a_fifo_loop_and_normal_otherwise(params):
    from par4_bringup.demo import DemoConfig, node_parameters
    from par4_bringup.demo_args import VIEW_RT_PRIORITY, check_demo_config
    from par4_runtime.ros_main import REALTIME_PRIORITY

    pose = np.asarray(params.start_pose, dtype=float)

    def rt(**kw):
        return node_parameters(DemoConfig(view_port=0, **kw), params, pose, pose, Path("b"))["view"].get(
            REALTIME_PRIORITY, 0)

    assert rt(mode="realtime", rt_priority=10) == VIEW_RT_PRIORITY == 1  # below the loop, above the recorder
    assert rt(mode="realtime", rt_priority=0) == 0 and rt(mode="lockstep", rt_priority=10) == 0
    assert rt(mode="realtime", rt_priority=10, view_rt_priority=0) == 0  # asked: normal scheduling
    assert rt(mode="realtime", rt_priority=10, view_rt_priority=5) == 5
    for bad in (-1, 100, 1.5, True):
        with pytest.raises(ValueError, match="--view-rt-priority"):
            check_demo_config(DemoConfig(view_rt_priority=bad), params, pose, pose)
