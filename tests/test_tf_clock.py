"""A lockstep demo run's bag: rosbag2 Jazzy and rosbags accept it, its /tf_static + /tf put the
forearms' markers onto the image at the detected edges, and every stamp is on the sim's /clock."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as PeerReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from par4_bag.decode import deserialize
from par4_bag.reader import open_bag
from par4_bringup.demo import DemoConfig, run_demo
from par4_description import names
from par4_description.tf import TfTree, Transform

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PORT = Path(__file__).resolve().parents[1] / "ros2_ws/src/par4_bag/test/rosbag2_port.py"


def _port():
    spec = importlib.util.spec_from_file_location("rosbag2_port", PORT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    r = run_demo(DemoConfig(scenario="rotation", mode="lockstep", timeout=150.0, output=str(out), quiet=True,
                            report=False))
    assert r.outcome in ("converged", "settled"), r
    return Path(r.run_dir) / "bag"


@pytest.fixture(scope="module")
def msgs(run):
    bag = open_bag(run)
    wanted = ["/" + n for n in (names.CAMERA_INFO, names.LEG_EDGES, names.ROBOT_MARKERS, names.IMAGE,
                                names.JOINT_STATES, names.SERVO_STATUS)] + ["/tf", "/tf_static", "/clock"]
    out: dict[str, list] = {}
    for m in bag.messages(topics=wanted):
        out.setdefault(m.topic, []).append((m.log_time, deserialize(m.type_name, m.data)))
    return out


def test_rosbag2_and_rosbags_accept_the_run_bag(run):
    port = _port()
    meta = port.read_metadata_yaml((run / "metadata.yaml").read_text())
    with open(run / meta.relative_file_paths[0], "rb") as f:
        r = make_reader(f)
        record = {m.name: dict(m.metadata) for m in r.iter_metadata()}.get("rosbag2")
        channels = {c.topic: dict(c.metadata) for c in r.get_summary().channels.values()}
    from_file, qos = port.read_mcap_metadata(record, channels)
    topics = {t.topic_metadata.name: t for t in meta.topics_with_message_count}
    assert {"/tf", "/tf_static", "/clock", "/robot_markers", "/vision/edge_annotations"} <= set(topics)
    assert topics["/tf_static"].topic_metadata.offered_qos_profiles[0].durability == "transient_local"
    assert from_file.message_count == meta.message_count and qos["/tf"]
    jazzy = get_typestore(Stores.ROS2_JAZZY)  # our tf2_msgs build has Jazzy's type hash
    assert topics["/tf"].topic_metadata.type_description_hash == jazzy.hash_rihs01("tf2_msgs/msg/TFMessage")
    with PeerReader(run) as peer:
        counts = {c.topic: c.msgcount for c in peer.connections}
        n = sum(1 for c, _t, raw in peer.messages() if c.topic == "/tf" and jazzy.deserialize_cdr(raw, c.msgtype))
    assert n == counts["/tf"] > 100
    # the edge annotations: one per leg_edges message, read by rosbags from the bag's own definition text
    assert counts["/vision/edge_annotations"] == counts["/leg_edges"]
    store = get_typestore(Stores.EMPTY)
    with PeerReader(run) as peer:
        conn = next(c for c in peer.connections if c.topic == "/vision/edge_annotations")
        store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        first = next(store.deserialize_cdr(raw, conn.msgtype) for c, _t, raw in peer.messages([conn]))
    assert first.points and all(len(p.points) % 2 == 0 for p in first.points)


def _tree(msgs) -> TfTree:
    tree = TfTree()
    for topic, static in (("/tf_static", True), ("/tf", False)):
        for _t, m in msgs.get(topic, []):
            for ts in m.transforms:
                v, q = ts.transform.translation, ts.transform.rotation
                tree.add(Transform(ts.header.frame_id, ts.child_frame_id, (v.x, v.y, v.z), (q.x, q.y, q.z, q.w)),
                         stamp_ns(ts.header), static)
    return tree


def _edge_lines(A: np.ndarray, B: np.ndarray, radius: float) -> np.ndarray:
    """The two edge interpretation-plane normals of a cylinder of axis A-B (camera frame), docs/model.md."""
    u = (B - A) / np.linalg.norm(B - A)
    n_vec = np.cross(A, u)
    n = np.linalg.norm(n_vec)
    n_hat = n_vec / n
    s, c = radius / n, np.sqrt(n * n - radius * radius) / n
    w = np.cross(u, n_hat)
    return np.array([c * n_hat - s * w, -c * n_hat - s * w])


def test_tf_puts_the_forearm_markers_on_the_detected_edges(msgs):
    tree = _tree(msgs)
    info = msgs["/" + names.CAMERA_INFO][0][1]
    K = np.array(info.k).reshape(3, 3)
    K_inv_T = np.linalg.inv(K).T
    edges = {stamp_ns(m.header): m for _t, m in msgs["/" + names.LEG_EDGES]}
    worst, compared = 0.0, 0
    for _t, array in msgs["/" + names.ROBOT_MARKERS]:
        legs = [m for m in array.markers if m.ns == "legs" and m.id % 2 == 0]  # the observed legs i1
        stamp = stamp_ns(legs[0].header)
        detected = edges.get(stamp)
        if detected is None:
            continue
        for marker in legs:
            leg = marker.id // 2 + 1
            T = tree.lookup(info.header.frame_id, marker.header.frame_id, stamp)
            p, o = marker.pose.position, marker.pose.orientation
            Rm = Transform("", "", (0, 0, 0), (o.x, o.y, o.z, o.w)).matrix()[:3, :3]
            half = 0.5 * marker.scale.z * Rm[:, 2]
            ends = [np.array([p.x, p.y, p.z]) - half, np.array([p.x, p.y, p.z]) + half]
            A, B = (T[:3, :3] @ e + T[:3, 3] for e in ends)
            for j, c_n in enumerate(_edge_lines(A, B, 0.5 * marker.scale.x), start=1):
                det = next(e for e in detected.edges if e.leg == leg and e.edge == j)
                if not det.valid:
                    continue
                p_model = K_inv_T @ c_n
                p_det = np.array(det.normal_pixel)
                for end in (A, B):  # the model edge's points beside the segment ends, on the detected line
                    a = K @ end
                    a = a[:2] / a[2]
                    d = p_model[:2] / np.hypot(*p_model[:2])
                    on_model = a - d * (p_model @ np.append(a, 1.0)) / np.hypot(*p_model[:2])
                    worst = max(worst, abs(p_det @ np.append(on_model, 1.0)) / np.hypot(*p_det[:2]))
                    compared += 1
    print(f"markers through TF onto the detected edges: worst {worst:.3f} px over {compared} edge ends")
    assert compared >= 8 * 10, compared
    assert worst < 0.5, worst


def test_lockstep_stamps_and_log_times_are_on_the_clock(msgs):
    clock = np.array(sorted(m.clock.sec * 1_000_000_000 + m.clock.nanosec for _t, m in msgs["/clock"]))
    assert len(clock) > 100 and np.all(np.diff(clock) > 0)
    on_clock = set(clock.tolist())
    period = 1_000_000_000 / 250.0
    for topic in ("/" + names.IMAGE, "/" + names.JOINT_STATES, "/" + names.LEG_EDGES, "/" + names.SERVO_STATUS,
                  "/" + names.ROBOT_MARKERS, "/tf"):
        rows = msgs[topic]
        if topic == "/" + names.ROBOT_MARKERS:
            stamps = np.array([stamp_ns(m.markers[0].header) for _t, m in rows])
        elif topic == "/tf":
            stamps = np.array([stamp_ns(m.transforms[0].header) for _t, m in rows])
        else:
            stamps = np.array([stamp_ns(m.header) for _t, m in rows])
        assert set(stamps.tolist()) <= on_clock, topic  # every stamp is a time the clock showed
        lag = np.array([t for t, _m in rows]) - stamps  # the recorder's sim-time log time - stamp
        # The log time is the /clock tick under which the message was received, however late the
        # recorder took it (par4_bag.recorder.ReceptionClock): 0 for every message of a run beside six
        # busy processes, where the clock at the callback put markers up to 10 frames late. A
        # message may still be received before the tick it follows (-1 frame).
        assert lag.min() >= -period - 1, (topic, lag.min())
        assert np.percentile(lag, 99) <= period and lag.max() <= 10 * period, (topic, np.median(lag), lag.max())
        print(f"{topic}: log time - stamp median {np.median(lag) / period:.1f}, p99 "
              f"{np.percentile(lag, 99) / period:.1f}, max {lag.max() / period:.1f} frames")
