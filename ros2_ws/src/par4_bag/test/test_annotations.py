"""The bags' edge annotations (foxglove_msgs/ImageAnnotations): our CDR is what rosbags serialises
from the definition text the bag carries, the hash is rosbags' for that text, and the lines lie in
the image on the edges they draw."""

import numpy as np
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import CameraInfo

from par4_bag import annotations as ann_mod
from par4_interfaces.msg import LegEdge, LegEdges


def store_from_text():
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(ann_mod.TEXT, ann_mod.TYPE_NAME))  # the bag's schema text alone
    return store


def test_cdr_and_hash_match_rosbags():
    store = store_from_text()
    lines = [(np.array([[0.6, -0.8, 10.0], [0.6, -0.8, 100.0]]), ann_mod.DETECTED),
             (np.array([[1.0, 0.0, -320.0]]), ann_mod.DESIRED)]
    data = ann_mod.image_annotations_cdr(1_700_000_000_123_456_789, lines, 640, 480)
    msg = store.deserialize_cdr(data, ann_mod.TYPE_NAME)
    assert (msg.timestamp.sec, msg.timestamp.nanosec) == (1_700_000_000, 123_456_789)
    assert [p.type for p in msg.points] == [ann_mod.LINE_LIST, ann_mod.LINE_LIST] and len(msg.points[0].points) == 4
    assert sorted((p.x, p.y) for p in msg.points[1].points) == [(320.0, 0.0), (320.0, 480.0)]
    assert store.serialize_cdr(msg, ann_mod.TYPE_NAME) == data
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    jazzy.register(get_types_from_msg(ann_mod.TEXT, ann_mod.TYPE_NAME))
    assert jazzy.hash_rihs01(ann_mod.TYPE_NAME) == ann_mod.TYPE_HASH


def test_the_annotator_draws_detected_and_desired_edges_on_the_image():
    ann = ann_mod.EdgeAnnotator()
    info = CameraInfo(width=320, height=240)
    assert ann("/camera/camera_info", serialize_message(info)) == [] and (ann.width, ann.height) == (320, 240)
    desired = LegEdges(edges=[LegEdge(leg=1, edge=1, normal_pixel=[0.0, 1.0, -100.0], valid=True)])
    assert ann("/servo/desired_edges", serialize_message(desired)) == []
    edges = LegEdges(edges=[LegEdge(leg=1, edge=1, normal_pixel=[1.0, 0.0, -50.0], valid=True),
                            LegEdge(leg=1, edge=2, normal_pixel=[1.0, 0.0, -60.0], valid=False)])
    edges.header.stamp.sec = 7
    [(topic, definition, data)] = ann("/ns/leg_edges", serialize_message(edges))
    assert topic == "/ns/vision/edge_annotations" and definition.type_name == ann_mod.TYPE_NAME
    msg = store_from_text().deserialize_cdr(data, ann_mod.TYPE_NAME)
    assert msg.timestamp.sec == 7
    desired_pts, detected_pts = ([(p.x, p.y) for p in g.points] for g in msg.points)
    assert sorted(desired_pts) == [(0.0, 100.0), (320.0, 100.0)]  # v = 100 across the image
    assert sorted(detected_pts) == [(50.0, 0.0), (50.0, 240.0)]  # the valid edge only: u = 50


def test_the_vision_s_edges_read_from_their_bytes_draw_what_decoded_ones_draw():
    rng = np.random.default_rng(3)
    n_p = np.column_stack([rng.normal(size=(8, 2)), rng.uniform(-300, -100, 8)])
    valid = [True, False, True, True, False, True, True, True]
    msg = LegEdges(edges=[LegEdge(leg=1 + k // 2, edge=1 + k % 2, normal_pixel=n_p[k].tolist(), valid=valid[k])
                          for k in range(8)])
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 345, "camera_optical_frame"
    data = serialize_message(msg)  # 8 edges leg-major: read in place
    stamp, lines = ann_mod.EdgeAnnotator._lines(data)
    assert stamp == 12 * 10**9 + 345 and np.array_equal(lines, n_p[valid])
    msg.edges = msg.edges[::-1]  # another order: decoded by rclpy, the same lines
    stamp_r, lines_r = ann_mod.EdgeAnnotator._lines(serialize_message(msg))
    assert stamp_r == stamp and np.array_equal(lines_r, n_p[valid][::-1])


def test_the_camera_info_size_read_from_its_bytes_is_rclpy_s():
    for frame_id in ("", "c", "camera_optical_frame", "x" * 7):
        info = CameraInfo(width=641 + len(frame_id), height=479 - len(frame_id))
        info.header.frame_id = frame_id
        assert ann_mod.camera_info_size(serialize_message(info)) == (info.height, info.width)
