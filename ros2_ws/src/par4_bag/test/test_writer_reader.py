"""The bag writer's files, read back by the mcap library, by rosbags (a peer reader) and by ours."""

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader as PeerReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from par4_bag.mcap_writer import BagWriteError, BagWriter, qos_yaml
from par4_bag.msgdefs import definition
from par4_bag.reader import open_bag
from par4_interfaces.msg import LegEdge, LegEdges

T0 = 1_700_000_000_000_000_000
QOS = [{"history": "keep_last", "depth": 10, "reliability": "best_effort", "durability": "transient_local",
        "deadline": 2**63 - 1, "lifespan": 1_500_000_000}]


def make_edges(k):
    msg = LegEdges()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 10 + k, 500
    msg.edges = [LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=[0.6, -0.8, float(k + i)], valid=i != 3)
                 for i in range(8)]
    return msg


def write_sample(path, compression="zstd", n=50, chunk_size=4096):
    w = BagWriter(path, compression=compression, chunk_size=chunk_size, custom_data={"goal": "0 0 -0.85 20"})
    w.add_topic("/leg_edges", definition("par4_interfaces/msg/LegEdges"), QOS)
    w.add_topic("/joint_states", definition("sensor_msgs/msg/JointState"))
    for k in range(n):
        w.write("/leg_edges", serialize_message(make_edges(k)), T0 + k * 10_000_000, T0 + k * 10_000_000 - 5)
        js = JointState(name=["q1"], position=[0.01 * k])
        w.write("/joint_states", serialize_message(js), T0 + k * 10_000_000 + 1)
    w.close({"note": "sample"})
    return path


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_mcap_reader_sees_the_ros2_profile(tmp_path, compression):
    bag = write_sample(tmp_path / "b", compression)
    with open(bag / "b_0.mcap", "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        assert s.statistics.message_count == 100 and len(s.chunk_indexes) > 1
        assert {c.compression for c in s.chunk_indexes} == {"" if compression == "none" else compression}
        schemas = {sc.name: sc for sc in s.schemas.values()}
        assert schemas["par4_interfaces/msg/LegEdges"].encoding == "ros2msg"
        assert b"MSG: par4_interfaces/LegEdge" in schemas["par4_interfaces/msg/LegEdges"].data
        chans = {c.topic: c for c in s.channels.values()}
        assert chans["/leg_edges"].message_encoding == "cdr"
        qos = yaml.safe_load(chans["/leg_edges"].metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "best_effort" and qos[0]["durability"] == "transient_local"
        assert qos[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        assert qos[0]["lifespan"] == {"sec": 1, "nsec": 500_000_000}
        assert chans["/leg_edges"].metadata["topic_type_hash"].startswith("RIHS01_")
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["version"] == 9
        first = next(r.iter_messages(topics=["/leg_edges"]))
        assert first[2].log_time == T0 and first[2].publish_time == T0 - 5
        assert deserialize_message(first[2].data, LegEdges) == make_edges(0)


def test_peer_reader_decodes_with_the_recorded_definitions(tmp_path):
    bag = write_sample(tmp_path / "b")
    store = get_typestore(Stores.EMPTY)  # no built-in types: only what the bag says
    with PeerReader(bag) as r:
        for c in r.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        assert {c.topic: c.msgcount for c in r.connections} == {"/leg_edges": 50, "/joint_states": 50}
        edges = [store.deserialize_cdr(raw, c.msgtype) for c, _t, raw in r.messages() if c.topic == "/leg_edges"]
        qos = next(c for c in r.connections if c.topic == "/leg_edges").ext.offered_qos_profiles[0]
    assert qos.reliability.name == "BEST_EFFORT" and qos.durability.name == "TRANSIENT_LOCAL"
    assert len(edges) == 50
    assert edges[7].header.stamp.sec == 17 and list(edges[7].edges[2].normal_pixel) == [0.6, -0.8, 9.0]
    assert [e.valid for e in edges[7].edges] == [i != 3 for i in range(8)]


def test_metadata_yaml_is_consistent_with_the_file(tmp_path):
    bag = write_sample(tmp_path / "b")
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["b_0.mcap"] and info["files"][0]["path"] == "b_0.mcap"
    assert info["message_count"] == 100 == sum(t["message_count"] for t in info["topics_with_message_count"])
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == 49 * 10_000_000 + 1
    assert info["custom_data"] == {"goal": "0 0 -0.85 20", "note": "sample"}
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/leg_edges"]["topic_metadata"]["type"] == "par4_interfaces/msg/LegEdges"
    qos = topics["/leg_edges"]["topic_metadata"]["offered_qos_profiles"]  # version 9: a sequence of maps
    assert qos == yaml.safe_load(qos_yaml(QOS)) and qos[0]["reliability"] == "best_effort"
    with open(bag / "b_0.mcap", "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert (stats.message_count, stats.message_start_time) == (info["message_count"], T0)
    assert stats.message_end_time - stats.message_start_time == info["duration"]["nanoseconds"]


def test_our_reader_counts_times_and_orders(tmp_path):
    bag = open_bag(write_sample(tmp_path / "b"))
    assert bag.complete and not bag.problems
    assert {t.name: t.count for t in bag.topics.values()} == {"/leg_edges": 50, "/joint_states": 50}
    assert bag.topic_times()["/joint_states"] == (T0 + 1, T0 + 49 * 10_000_000 + 1)
    times = [m.log_time for m in bag.messages()]
    assert times == sorted(times) and len(times) == 100
    window = list(bag.messages(topics=["leg_edges"], start_ns=T0 + 10_000_000, end_ns=T0 + 30_000_000))
    assert [m.log_time for m in window] == [T0 + 10_000_000, T0 + 20_000_000]
    assert bag.custom_data["goal"] == "0 0 -0.85 20"


def test_writer_refuses_a_non_empty_folder_and_bad_options(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("keep me")
    with pytest.raises(BagWriteError, match="not empty"):
        BagWriter(tmp_path / "x")
    with pytest.raises(BagWriteError, match="compression"):
        BagWriter(tmp_path / "y", compression="bz2")
    assert qos_yaml([]) == ""


def test_we_read_a_bag_the_peer_wrote(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    with Writer(tmp_path / "peer", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for k in range(5):
            w.write(conn, T0 + k, store.serialize_cdr(String(data=f"m{k}"), "std_msgs/msg/String"))
    bag = open_bag(tmp_path / "peer")
    assert bag.complete and bag.topics["/chatter"].count == 5
    assert bag.topics["/chatter"].type_name == "std_msgs/msg/String"
    from par4_bag.decode import deserialize

    assert [deserialize("std_msgs/msg/String", m.data).data for m in bag.messages()] == [f"m{k}" for k in range(5)]
