"""Our bags as rosbag2 Jazzy decodes them (a port of its decoder, ``rosbag2_port.py``) and as
rosbags' rosbag2 reader opens them; a bag in the layout par4 wrote before stays readable and
``par4 bag recover`` rewrites it."""

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as PeerReader

from par4_bag.mcap_writer import BagWriter, legacy_qos_layout, write_metadata_yaml
from par4_bag.msgdefs import definition
from par4_bag.reader import open_bag
from par4_bag.recover import recover


def _load_port():
    spec = importlib.util.spec_from_file_location("rosbag2_port", Path(__file__).with_name("rosbag2_port.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


port = _load_port()
T0 = 1_700_000_000_000_000_000
QOS_EDGES = [{"history": "keep_last", "depth": 64, "reliability": "reliable", "durability": "volatile",
              "deadline": 2**63 - 1, "lifespan": 1_500_000_000}]
QOS_STATIC = [{"history": "keep_last", "depth": 1, "reliability": "reliable", "durability": "transient_local"}]


def write_bag(path: Path, custom: dict[str, str] | None = None) -> Path:
    w = BagWriter(path, chunk_size=4096, custom_data=custom)
    w.add_topic("/leg_edges", definition("par4_interfaces/msg/LegEdges"), QOS_EDGES)
    w.add_topic("/tf_static", definition("sensor_msgs/msg/JointState"), QOS_STATIC)
    w.add_topic("/none", definition("sensor_msgs/msg/JointState"))
    for k in range(20):
        w.write("/leg_edges", b"\x00\x01\x00\x00" + bytes(20), T0 + k * 1000)
    w.close()
    return path


def mcap_parts(mcap: Path) -> tuple[dict[str, str] | None, dict[str, dict[str, str]]]:
    with open(mcap, "rb") as f:
        r = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        channels = {c.topic: dict(c.metadata) for c in r.get_summary().channels.values()}
    return meta.get("rosbag2"), channels


def check_rosbag2(bag: Path) -> "port.BagMetadata":
    """What ``ros2 bag info`` does with the folder and with the .mcap alone; return the folder's."""
    from_dir = port.read_metadata_yaml((bag / "metadata.yaml").read_text())
    record, channels = mcap_parts(bag / from_dir.relative_file_paths[0])
    from_file, channel_qos = port.read_mcap_metadata(record, channels)
    assert from_file.version == from_dir.version == 9
    for info in from_dir.topics_with_message_count:
        for q in info.topic_metadata.offered_qos_profiles:
            assert "unknown" not in (q.history, q.reliability, q.durability, q.liveliness)
    return from_dir, from_file, channel_qos


@pytest.mark.parametrize("custom", [None, {"goal": "0 0 -0.85 20"}])
def test_rosbag2_decodes_metadata_yaml_and_the_embedded_record(tmp_path, custom):
    bag = write_bag(tmp_path / "b", custom)
    meta, from_file, channel_qos = check_rosbag2(bag)
    topics = {t.topic_metadata.name: t for t in meta.topics_with_message_count}
    assert topics["/leg_edges"].message_count == 20 and meta.message_count == 20
    edges = topics["/leg_edges"].topic_metadata
    assert edges.offered_qos_profiles == [port.QoS("keep_last", 64, "reliable", "volatile", port.INFINITE,
                                                   (1, 500_000_000), "automatic", port.INFINITE, False)]
    assert edges.type_description_hash.startswith("RIHS01_")
    assert topics["/tf_static"].topic_metadata.offered_qos_profiles[0].durability == "transient_local"
    assert topics["/none"].topic_metadata.offered_qos_profiles == []
    assert meta.custom_data == (custom or {}) == from_file.custom_data
    assert meta.ros_distro == "jazzy" and meta.files[0].path == "b_0.mcap" and meta.files[0].message_count == 20
    assert (meta.starting_time, meta.duration) == (T0, 19_000)
    assert channel_qos["/leg_edges"] == edges.offered_qos_profiles  # the channel's string says the same
    record, channels = mcap_parts(bag / "b_0.mcap")
    assert set(record) == {"serialized_metadata"}  # what rosbag2's update_metadata writes, nothing else
    assert isinstance(channels["/leg_edges"]["offered_qos_profiles"], str)


def test_the_port_refuses_what_rosbag2_refuses(tmp_path):
    bag = write_bag(tmp_path / "b")
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    _record, channels = mcap_parts(bag / "b_0.mcap")
    for t in info["topics_with_message_count"]:  # version 9 with the version-8 string layout
        t["topic_metadata"]["offered_qos_profiles"] = channels[t["topic_metadata"]["name"]]["offered_qos_profiles"]
    write_metadata_yaml(bag, info)
    with pytest.raises(port.BadConversionError, match="not a sequence"):
        port.read_metadata_yaml((bag / "metadata.yaml").read_text())
    info["version"] = 8  # the same strings are right at version 8
    write_metadata_yaml(bag, info)
    assert port.read_metadata_yaml((bag / "metadata.yaml").read_text()).topics_with_message_count[0] \
        .topic_metadata.offered_qos_profiles[0].reliability == "reliable"
    del info["ros_distro"]
    write_metadata_yaml(bag, info)
    with pytest.raises(port.BadConversionError, match="missing key"):
        port.read_metadata_yaml((bag / "metadata.yaml").read_text())


def test_rosbags_reader_opens_the_folder(tmp_path):
    bag = write_bag(tmp_path / "b", {"goal": "g"})
    with PeerReader(bag) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns["/leg_edges"].msgcount == 20 and r.message_count == 20
        qos = conns["/leg_edges"].ext.offered_qos_profiles[0]
        assert (qos.depth, qos.reliability.name) == (64, "RELIABLE")
        assert (qos.lifespan.sec, qos.lifespan.nsec) == (1, 500_000_000)
        assert conns["/tf_static"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        assert r.ros_distro == "jazzy"
        assert sum(1 for _ in r.messages()) == 20


LEGACY = Path(__file__).with_name("data") / "legacy_v9_qos_string"


def test_a_bag_in_the_former_layout_is_read_and_recover_rewrites_it(tmp_path):
    bag = tmp_path / LEGACY.name
    shutil.copytree(LEGACY, bag)
    old = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert legacy_qos_layout(old)
    with pytest.raises(port.BadConversionError):
        port.read_metadata_yaml((bag / "metadata.yaml").read_text())
    before = open_bag(bag)  # par4 reads it as it is
    counts = {t.name: t.count for t in before.topics.values()}
    assert sum(counts.values()) > 0 and before.custom_data["goal"]
    result = recover(bag)
    assert result.action == "recovered" and result.messages == sum(counts.values())
    check_rosbag2(bag)
    after = open_bag(bag)
    assert {t.name: t.count for t in after.topics.values()} == counts
    assert after.custom_data["goal"] == before.custom_data["goal"]
    assert (bag / f"{LEGACY.name}_0.mcap.v9-qos-string").exists()
    assert recover(bag).action == "nothing"
