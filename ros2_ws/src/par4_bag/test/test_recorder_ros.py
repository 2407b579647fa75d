"""The recorder node against real publishers in other processes: SIGINT/SIGTERM finish the bag,
a SIGKILL loses at most the last second and `recover` rebuilds it, the peer reader reads it all,
and the report of a recorded synthetic run has every figure."""

import json
import signal
import sys
import time

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as PeerReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from par4_bag import synthetic
from par4_bag.decode import header_stamp_ns
from par4_bag.reader import open_bag
from par4_bag.recover import recover
from par4_bag.report import FIGURES, make_report
from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env

pytestmark = pytest.mark.ros
FRAMES = 100
UDP_ONLY = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <transport_descriptors><transport_descriptor><transport_id>udp</transport_id><type>UDPv4</type>
  </transport_descriptor></transport_descriptors>
  <participant profile_name="p" is_default_profile="true"><rtps><userTransports><transport_id>udp</transport_id>
  </userTransports><useBuiltinTransports>false</useBuiltinTransports></rtps></participant>
</profiles></dds>
"""


def recorder(tmp_path, bag, env=None, **params):
    params = {"output_dir": str(bag), "exclude_regex": "^/(rosout|parameter_events)$", "stats_period": 0.0,
              **params}
    argv = [find_executable("recorder_node"), *ros_args(params)]
    return NodeProcess("recorder", argv, env=env or ros_env(), log_dir=tmp_path).start()


def publisher(tmp_path, *args, env=None):
    argv = [sys.executable, "-m", "par4_bag.synthetic", *args]
    return NodeProcess("publisher", argv, env=env or ros_env(), log_dir=tmp_path).start()


def finish(proc, sig, timeout=15.0):
    proc.send(sig)
    assert wait_for(lambda: not proc.alive(), timeout), "the process did not exit"
    return proc.stop()


def test_sigint_finishes_a_bag_the_peer_reads_and_the_report_uses(tmp_path):
    bag = tmp_path / "bag"
    rec = recorder(tmp_path, bag, custom_data="goal=0.1 -0.1 -0.85 20")
    pub = publisher(tmp_path, "--frames", str(FRAMES), "--rate", "50")
    try:
        assert wait_for(lambda: not pub.alive(), 40), "publisher did not finish"
        assert pub.returncode() == 0, pub.log_text()
        time.sleep(0.5)
        assert finish(rec, signal.SIGINT) == 0, rec.log_text()
    finally:
        pub.stop()
        rec.stop()
    log = rec.log_text()
    assert "0 drops seen" in log, log

    # the mcap library: ros2 profile, counts, every message
    with open(bag / "bag_0.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    expected = {name: FRAMES for key, (name, _t) in synthetic.TOPICS.items() if key != "desired_edges"}
    expected["/vision/edge_annotations"] = FRAMES  # derived by the recorder, one per leg_edges message
    desired = synthetic.TOPICS["desired_edges"][0]
    assert {k: v for k, v in counts.items() if k != desired} == expected
    assert counts[desired] == 1  # published once, before the frames (reliable, transient local)

    # metadata.yaml matches the file
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == summary.statistics.message_count
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == counts
    assert info["custom_data"]["goal"] == "0.1 -0.1 -0.85 20"
    assert "par4_params" in info["custom_data"] and "par4_recorder_counts" in info["custom_data"]

    # rosbags decodes every message with the definitions the bag carries; images in stamp order
    store = get_typestore(Stores.EMPTY)
    with PeerReader(bag) as r:
        for c in r.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        stamps, n = [], 0
        for c, _t, raw in r.messages():
            msg = store.deserialize_cdr(raw, c.msgtype)
            n += 1
            if c.topic == "/camera/image_raw":
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                assert (msg.width, msg.height, len(msg.data)) == (synthetic.WIDTH, synthetic.HEIGHT,
                                                                   synthetic.WIDTH * synthetic.HEIGHT)
    assert n == summary.statistics.message_count and stamps == sorted(stamps) and len(set(stamps)) == FRAMES

    # per-message info: the publisher's sequence numbers (consecutive) and source times (publish_time)
    msgs = list(open_bag(bag).messages(topics=["/camera/image_raw"]))
    seqs = [m.sequence for m in msgs]
    assert seqs[0] >= 1 and seqs == list(range(seqs[0], seqs[0] + FRAMES))
    assert all(0 < m.log_time - m.publish_time < 1_000_000_000 for m in msgs)

    # the report of the recorded run: every figure, the known decay rate
    result = make_report(open_bag(bag), tmp_path / "report")
    for name in FIGURES:
        assert (tmp_path / "report" / name).stat().st_size > 1000
    assert result.summary["servo"]["decay_rate_fit_per_s"] == pytest.approx(synthetic.GAIN, rel=1e-3)
    assert result.summary["frames"]["missing_frames"] == 0
    assert result.summary["pose_error"]["reference"].startswith("goal (bag metadata")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_finish_the_bag_and_regexes_select(tmp_path, sig):
    bag = tmp_path / "bag"
    rec = recorder(tmp_path, bag, include_regex="^/(joint_states|leg_edges|servo/status)$", exclude_regex="status")
    pub = publisher(tmp_path, "--frames", "40", "--rate", "50", "--wait-for", "joints,edges")
    try:
        assert wait_for(lambda: not pub.alive(), 40) and pub.returncode() == 0, pub.log_text()
        assert finish(rec, sig) == 0, rec.log_text()
    finally:
        pub.stop()
        rec.stop()
    b = open_bag(bag)
    assert b.complete and b.metadata is not None
    assert {t.name: t.count for t in b.topics.values()} == {"/joint_states": 40, "/leg_edges": 40}


def record_image_and_status(tmp_path, **params):
    """30 frames of the synthetic run at 50 Hz recorded through the preset subscriptions of the
    image and servo/status alone -> (the bag, the recorder's log)."""
    bag = tmp_path / "bag"
    presets = "/camera/image_raw=sensor_msgs/msg/Image; servo/status=par4_interfaces/msg/ServoStatus"
    rec = recorder(tmp_path, bag, topics=presets, include_regex="^$", **params)  # nothing else is discovered
    try:
        assert wait_for(lambda: rec.log_text().count("subscribed to") == 2, 20), rec.log_text()
        # nothing is discovered, so the publisher's wait for a match is met only by the preset subscriptions
        pub = publisher(tmp_path, "--frames", "30", "--rate", "50", "--wait-for", "image,status")
        assert wait_for(lambda: not pub.alive(), 30) and pub.returncode() == 0, pub.log_text()
        assert finish(rec, signal.SIGINT) == 0, rec.log_text()
    finally:
        rec.stop()
    return open_bag(bag), rec.log_text()


def test_preset_topics_are_recorded_from_their_first_message(tmp_path):
    b, _ = record_image_and_status(tmp_path)
    assert {t.name: t.count for t in b.topics.values()} == {"/camera/image_raw": 30, "/servo/status": 30}
    qos = yaml.safe_load(b.topics["/camera/image_raw"].qos)  # offers seen when the first message came
    assert qos and qos[0]["reliability"] == "reliable"


def test_image_every_records_one_camera_image_in_n_and_the_bag_says_so(tmp_path):
    b, log = record_image_and_status(tmp_path, image_every=4)
    # frames 1, 5, ..., 29 of the camera; every status (not an image)
    assert {t.name: t.count for t in b.topics.values()} == {"/camera/image_raw": 8, "/servo/status": 30}
    assert b.custom_data["par4_image_every"] == "4"
    counts = json.loads(b.custom_data["par4_recorder_counts"])
    assert counts["/camera/image_raw"]["skipped"] == 22 and counts["/servo/status"]["skipped"] == 0
    stamps = [header_stamp_ns(m.data) for m in b.messages(topics=["/camera/image_raw"])]
    assert {t1 - t0 for t0, t1 in zip(stamps, stamps[1:], strict=False)} == {80_000_000}  # 4 frames at 50 Hz
    assert "one message in 4 recorded" in log
    frames = make_report(b, tmp_path / "rep").summary["frames"]
    assert (frames["image_every"], frames["images"], frames["missing_frames"]) == (4, 8, 0)
    summary_md = (tmp_path / "rep" / "summary.md").read_text()
    assert "| images recorded | one in 4 (the recorder's image_every) |" in summary_md


def test_par4_record_command(tmp_path):
    bag = tmp_path / "bag"
    argv = [sys.executable, "-m", "par4_bringup.cli", "record", "-o", str(bag), "--include", "[/]joint_states$",
            "--compression", "lz4", "--custom-data", "goal=0 0 -0.9 0;note=it's"]
    rec = NodeProcess("par4_record", argv, env=ros_env(), log_dir=tmp_path).start()
    pub = publisher(tmp_path, "--frames", "20", "--rate", "50", "--wait-for", "joints")
    try:
        assert wait_for(lambda: not pub.alive(), 30) and pub.returncode() == 0, pub.log_text()
        assert finish(rec, signal.SIGINT) == 0, rec.log_text()
    finally:
        pub.stop()
        rec.stop()
    b = open_bag(bag)
    assert {t.name: t.count for t in b.topics.values()} == {"/joint_states": 20}
    assert b.custom_data["goal"] == "0 0 -0.9 0" and b.custom_data["note"] == "it's"
    with open(bag / "bag_0.mcap", "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"lz4"}


def test_sigkill_loses_at_most_the_last_second_and_recover_rebuilds(tmp_path):
    # UDP only for this test: a killed process leaves its shared-memory files behind
    profile = tmp_path / "udp.xml"
    profile.write_text(UDP_ONLY)
    env = ros_env(base={**ros_env(), "FASTDDS_DEFAULT_PROFILES_FILE": str(profile),
                        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)})
    bag = tmp_path / "bag"
    rec = recorder(tmp_path, bag, env=env, include_regex="^/(camera/image_raw|servo/status)$", flush_period=0.1)
    pub = publisher(tmp_path, "--frames", "250", "--rate", "50", "--wait-for", "image,status", env=env)
    mcap = bag / "bag_0.mcap"
    try:
        assert wait_for(lambda: "subscribed to /servo/status" in rec.log_text(), 20), rec.log_text()
        assert wait_for(lambda: mcap.stat().st_size > 20_000, 20)  # frames are arriving
        time.sleep(2.0)
        rec.send(signal.SIGKILL)
        killed_at = time.time_ns()
        assert wait_for(lambda: not rec.alive(), 10)
        assert wait_for(lambda: not pub.alive(), 40)
    finally:
        pub.stop()
        rec.stop()
    assert not (bag / "metadata.yaml").exists()
    damaged = open_bag(bag)
    assert not damaged.complete
    result = recover(bag)
    assert result.action == "recovered" and result.messages > 0
    b = open_bag(bag)
    assert b.complete
    last = max(m.log_time for m in b.messages())
    print(f"last recovered message {(killed_at - last) / 1e6:.0f} ms before the kill")
    assert killed_at - last < 1_000_000_000, f"lost {(killed_at - last) / 1e9:.2f} s before the kill"
    # no hole: the recovered images are consecutive frames
    stamps = sorted(header_stamp_ns(m.data) for m in b.messages(topics=["/camera/image_raw"]))
    gaps = {round((b2 - a) / 2e7) for a, b2 in zip(stamps, stamps[1:], strict=False)}
    assert gaps == {1}
    with PeerReader(bag) as r:
        assert r.message_count == result.messages
