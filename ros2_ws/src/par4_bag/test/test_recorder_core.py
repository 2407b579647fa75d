"""The recorder core without ROS: counts, sequence gaps, backlog overflow, timed flush, stop."""

import json

import pytest

from par4_bag.mcap_writer import BagWriteError, BagWriter
from par4_bag.msgdefs import definition
from par4_bag.reader import open_bag
from par4_bag.recorder import ReceptionClock, Recorder
from par4_bag.recorder_params import parse_custom_data, validate
from par4_description.params import ParamError
from par4_runtime.processes import wait_for

T0 = 1_700_000_000_000_000_000


def info(seq, t):
    return {"source_timestamp": t - 1000, "received_timestamp": t, "publication_sequence_number": seq,
            "reception_sequence_number": None}


def test_counts_gaps_and_times(tmp_path):
    rec = Recorder(BagWriter(tmp_path / "b"), flush_period=0.05)
    sink = rec.add_topic("/chatter", definition("std_msgs/msg/String"))
    for seq in (1, 2, 3, 7, 8):  # 4, 5, 6 never arrived
        sink(b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", info(seq, T0 + seq))
    sink.publishers = 2  # two publishers: their numbers interleave, no gap can be told
    sink(b"\x00\x01\x00\x00\x02\x00\x00\x00b\x00", info(1, T0 + 20))
    sink(b"\x00\x01\x00\x00\x02\x00\x00\x00c\x00", info(9, T0 + 21))
    meta = rec.stop()
    c = rec.counts()["/chatter"]
    assert (c["received"], c["written"], c["seq_gaps"], c["overflow"]) == (7, 7, 3, 0)
    assert rec.drops() == 3
    assert json.loads(meta["custom_data"]["par4_recorder_counts"])["/chatter"]["seq_gaps"] == 3
    msgs = list(open_bag(tmp_path / "b").messages())
    assert [m.sequence for m in msgs] == [1, 2, 3, 7, 8, 1, 9]
    assert all(m.log_time - m.publish_time == 1000 for m in msgs)
    assert "| /chatter | 7 | 7 |" in rec.table(1.0)


def test_one_message_in_every_is_recorded_by_sequence_number_and_the_rest_counted_as_skipped(tmp_path):
    """A lost message does not shift which are kept: 1, 4, 7, 10 of every 3, whatever arrived."""
    rec = Recorder(BagWriter(tmp_path / "b"), flush_period=0.05)
    sink = rec.add_topic("/camera/image_raw", definition("std_msgs/msg/String"), every=3)
    for seq in (1, 2, 3, 5, 6, 7, 8, 10, 11):  # 4 and 9 never arrived
        sink(b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", info(seq, T0 + seq))
    rec.stop()
    c = rec.counts()["/camera/image_raw"]
    assert (c["received"], c["written"], c["skipped"], c["seq_gaps"]) == (9, 3, 6, 2)
    assert rec.drops() == 2  # the skipped ones are not drops
    assert [m.sequence for m in open_bag(tmp_path / "b").messages()] == [1, 7, 10]
    assert "| 6 (N = 3) |" in rec.table(1.0)


def test_sim_time_log_times_are_the_clock_at_reception_not_at_the_callback(tmp_path):
    """A message taken late (behind a backlog) keeps the /clock tick it was received under."""
    shown = ReceptionClock()
    assert shown.at(T0) is None  # no /clock yet: the receive time is used
    for k in range(5):  # /clock ticks every 4 ms of sim time, received 1 ms apart here
        shown.add(T0 + k * 1_000_000, 1_000_000_000 + k * 4_000_000)
    assert shown.at(T0 - 1) is None
    assert shown.at(T0) == 1_000_000_000  # received with the tick: that tick
    assert shown.at(T0 + 2_500_000) == 1_008_000_000
    assert shown.at(T0 + 99_000_000) == 1_016_000_000
    rec = Recorder(BagWriter(tmp_path / "b"), flush_period=0.05)
    rec.clock = shown.at
    sink = rec.add_topic("/chatter", definition("std_msgs/msg/String"))
    # taken now, in this order, though received under ticks 3, 1 and before the first
    for seq, received in ((1, T0 + 3_200_000), (2, T0 + 1_000_000), (3, T0 - 5)):
        sink(b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", info(seq, received))
    rec.stop()
    times = [m.log_time for m in open_bag(tmp_path / "b").messages()]
    assert sorted(times) == sorted([1_012_000_000, 1_004_000_000, T0 - 5])
    shown.add(T0 - 10, 5)  # the system clock stepped back: the history restarts
    assert shown.at(T0) == 5 and shown.at(T0 - 11) is None


def test_backlog_overflow_is_counted_not_stored(tmp_path):
    rec = Recorder(BagWriter(tmp_path / "b"), max_queue_bytes=1)  # nothing fits
    sink = rec.add_topic("/chatter", definition("std_msgs/msg/String"))
    sink(b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", info(1, T0))
    rec.stop()
    assert rec.counts()["/chatter"]["overflow"] == 1 and rec.counts()["/chatter"]["written"] == 0


def test_timed_flush_puts_a_quiet_topic_on_disk(tmp_path):
    rec = Recorder(BagWriter(tmp_path / "b", chunk_size=1 << 24), flush_period=0.05)
    sink = rec.add_topic("/chatter", definition("std_msgs/msg/String"))
    path = tmp_path / "b" / "b_0.mcap"
    size = path.stat().st_size
    sink(b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", info(1, T0))  # far below the chunk size
    assert wait_for(lambda: path.stat().st_size > size, 5.0), "the chunk was not written by the timed flush"
    damaged = open_bag(path)  # what a SIGKILL now would leave
    assert not damaged.complete and damaged.topics["/chatter"].count == 1
    rec.stop()


def test_parameter_schema_validation():
    cfg = validate({"compression": "lz4", "chunk_size": 2048, "flush_period": 1})
    assert cfg["flush_period"] == 1.0 and cfg["include_regex"] == "" and cfg["compression_level"] == 1
    for bad in ({"compression": "bz2"}, {"chunk_size": 10}, {"include_regex": "("}, {"flush_period": 0.0},
                {"queue_depth": "10"}, {"custom_data": "novalue"}, {"image_every": 0}, {"image_every": 2.5}):
        try:
            validate(bad)
        except ParamError as exc:
            assert next(iter(bad)) in str(exc)
        else:
            raise AssertionError(f"{bad} accepted")
    assert parse_custom_data("goal=0 0 -0.85 20; run = demo ;") == {"goal": "0 0 -0.85 20", "run": "demo"}


def test_par4_preset_topics_parse():
    from par4_bag.recorder_params import par4_topics, parse_topics

    topics = parse_topics(par4_topics("/robot1/"))
    assert topics["/robot1/camera/image_raw"] == "sensor_msgs/msg/Image"
    assert topics["/robot1/servo/status"] == "par4_interfaces/msg/ServoStatus"
    assert topics["/robot1/servo/desired_joints"] == "sensor_msgs/msg/JointState"
    assert topics["/robot1/robot_markers"] == "visualization_msgs/msg/MarkerArray"
    # TF and the clock keep their absolute names under a namespace (tf2 and rclpy look there)
    assert topics["/tf"] == topics["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert topics["/clock"] == "rosgraph_msgs/msg/Clock"
    assert topics["/robot1/servo/commands_stamped"] == "sensor_msgs/msg/JointState"
    assert len(topics) == 16
    assert validate({"topics": par4_topics()})["topics"] == par4_topics()


def test_a_write_failure_stops_writing_says_so_and_counts_the_rest(tmp_path):
    """A full disk: the writer's error is kept and reported once; later messages are counted as lost."""
    import errno
    import time

    writer = BagWriter(tmp_path / "b")
    errors = []
    rec = Recorder(writer, flush_period=0.05, on_error=errors.append)

    def full(*_args, **_kw):
        raise OSError(errno.ENOSPC, "No space left on device")

    writer.write = full
    sink = rec.add_topic("/chatter", definition("std_msgs/msg/String"))
    now = time.time_ns()
    sink(b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", info(1, now))
    assert wait_for(lambda: rec.error is not None, 5.0)
    sink(b"\x00\x01\x00\x00\x02\x00\x00\x00b\x00", info(2, now + 1))
    assert len(errors) == 1 and "No space left" in str(errors[0])
    assert rec.counts()["/chatter"]["overflow"] == 1 and rec.drops() == 1
    # no summary after a failed write (it would index a chunk cut short): a clear error, counts in it
    with pytest.raises(BagWriteError, match=r"0 messages on disk, the 2 received after them not recorded"):
        rec.stop()
    assert writer.closed


def test_holes_on_topics_every_node_publishes_are_not_losses():
    from par4_bag.recorder_node import _writers

    assert _writers("/parameter_events", 1) >= 2 and _writers("/rosout", 0) >= 2  # interleaved writers
    assert _writers("/leg_edges", 1) == 1 and _writers("/leg_edges", 0) == 1 and _writers("/tf", 3) == 3
