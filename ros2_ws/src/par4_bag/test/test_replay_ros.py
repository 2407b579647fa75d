"""`par4 replay` republishes a bag (count, order, types, timing) to a recorder in another process."""

import json
import signal
import sys
import time

import numpy as np
import pytest

from par4_bag import synthetic
from par4_bag.decode import deserialize
from par4_bag.reader import open_bag
from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env

pytestmark = pytest.mark.ros
FRAMES, RATE = 150, 50.0


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    return synthetic.write_bag(tmp_path_factory.mktemp("orig") / "orig", frames=FRAMES, rate=RATE)


def replay(tmp_path, bag, *args, name="replay"):
    argv = [sys.executable, "-m", "par4_bringup.cli", "replay", str(bag), "--no-keys", *args]
    return NodeProcess(name, argv, env=ros_env(), log_dir=tmp_path).start()


def recorder(tmp_path, out, **params):
    argv = [find_executable("recorder_node"), *ros_args({"output_dir": str(out), "stats_period": 0.0, **params})]
    return NodeProcess("recorder", argv, env=ros_env(), log_dir=tmp_path).start()


def finish(player, rec, timeout):
    """Wait for the player to end (exit 0), then stop the recorder so that it closes its bag."""
    assert wait_for(lambda: not player.alive(), timeout), player.log_text()
    assert player.returncode() == 0, player.log_text()
    time.sleep(0.5)
    rec.send(signal.SIGINT)
    assert wait_for(lambda: not rec.alive(), 15)


def test_replay_reproduces_the_stream(tmp_path, original):
    out = tmp_path / "replayed"
    rec = recorder(tmp_path, out, exclude_regex="^/(rosout|parameter_events)$")
    stats = tmp_path / "stats.json"
    player = replay(tmp_path, original, "--remap", "/joint_states:=/js_replayed", "--clock", "20",
                    "--delay", "0.2", "--wait-subscribers", "20", "--stats-json", str(stats))
    try:
        assert wait_for(lambda: rec.log_text().count("subscribed to") >= 8, 25), rec.log_text()
        time.sleep(1.0)
        player.send(signal.SIGUSR1)  # pause 1 s
        time.sleep(1.0)
        player.send(signal.SIGUSR1)
        finish(player, rec, 30)
    finally:
        player.stop()
        rec.stop()
    assert "paused" in player.log_text() and "resumed" in player.log_text()
    orig, got = open_bag(original), open_bag(out)
    rename = {"/joint_states": "/js_replayed"}
    # count and type of every topic, under the remapped name
    for t in orig.topics.values():
        r = got.topics[rename.get(t.name, t.name)]
        assert (r.count, r.type_name) == (t.count, t.type_name), t.name
    doc = json.loads(stats.read_text())
    assert sum(doc["published"].values()) == orig.message_count and doc["clock_messages"] > 0
    # order: every topic's messages arrive in the recorded order, bytes unchanged (Fast DDS may pad a
    # payload to a multiple of 4 bytes)
    for t in orig.topics.values():
        a = [bytes(m.data) for m in orig.messages(topics=[t.name])]
        b = [bytes(m.data) for m in got.messages(topics=[rename.get(t.name, t.name)])]
        assert [y[: len(x)] for x, y in zip(a, b, strict=True)] == a, t.name
        assert all(0 <= len(y) - len(x) < 4 for x, y in zip(a, b, strict=True)), t.name
    # timing: the intervals between status messages are the recorded ones (the pause aside)
    dt_orig = np.diff([m.log_time for m in orig.messages(topics=["/servo/status"])]) / 1e9
    dt_got = np.diff([m.log_time for m in got.messages(topics=["/servo/status"])]) / 1e9
    err = np.abs(dt_got - dt_orig)
    pause = int(np.argmax(dt_got))
    assert 0.7 < dt_got[pause] - dt_orig[pause] < 1.6, "the 1 s pause is not in the replayed stream"
    assert np.median(np.delete(err, pause)) < 0.003
    assert np.percentile(np.delete(err, pause), 90) < 0.010
    # /clock carries bag time, never backwards, inside the bag
    clocks = [deserialize("rosgraph_msgs/msg/Clock", m.data).clock for m in got.messages(topics=["/clock"])]
    ns = [c.sec * 10**9 + c.nanosec for c in clocks]
    assert ns == sorted(ns) and orig.start_ns <= ns[0] and ns[-1] <= orig.end_ns


def test_rate_offset_duration_loop_and_bad_topics(tmp_path, original):
    stats = tmp_path / "window.json"
    p = replay(tmp_path, original, "--rate", "5", "--start-offset", "1.0", "--duration", "0.5", "--topics",
               "/servo/status", "camera/image_raw", "--delay", "0", "--stats-json", str(stats), name="window")
    assert wait_for(lambda: not p.alive(), 30) and p.stop() == 0, p.log_text()
    bag = open_bag(original)
    t0 = bag.start_ns + 1_000_000_000
    want = {}
    for m in bag.messages(topics=["/servo/status", "/camera/image_raw"], start_ns=t0, end_ns=t0 + 500_000_000):
        want[m.topic] = want.get(m.topic, 0) + 1
    assert json.loads(stats.read_text())["published"] == want == {"/servo/status": 25, "/camera/image_raw": 25}

    stats = tmp_path / "loop.json"
    p = replay(tmp_path, original, "--loop", "--rate", "10", "--duration", "0.2", "--topics", "/servo/status",
               "--delay", "0", "--stats-json", str(stats), name="loop")
    time.sleep(2.5)  # about 1 s of start-up, then loops of 0.2 s of bag time at rate 10 (20 ms each)
    p.send(signal.SIGINT)
    assert wait_for(lambda: not p.alive(), 10) and p.stop() == 0, p.log_text()
    doc = json.loads(stats.read_text())
    assert doc["interrupted"] and doc["loops"] >= 2 and doc["published"]["/servo/status"] >= 10

    p = replay(tmp_path, original, "--topics", "/nope", name="bad")
    assert wait_for(lambda: not p.alive(), 20) and p.stop() == 2
    assert "topics not in the bag: /nope" in p.log_text() and "Traceback" not in p.log_text()


def test_a_type_not_installed_is_skipped_and_the_rest_replayed(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from par4_bag.mcap_writer import BagWriter
    from par4_bag.msgdefs import MessageDefinition, definition

    w = BagWriter(tmp_path / "b")
    w.add_topic("/chatter", definition("std_msgs/msg/String"))
    w.add_topic("/alien", MessageDefinition("alien_msgs/msg/Thing", "", ""))
    for k in range(3):
        w.write("/chatter", serialize_message(String(data=str(k))), 1_000_000_000 + k * 1_000_000)
        w.write("/alien", b"\x00\x01\x00\x00", 1_000_000_000 + k * 1_000_000 + 1)
    w.close()
    stats = tmp_path / "s.json"
    p = replay(tmp_path, tmp_path / "b", "--delay", "0", "--stats-json", str(stats), name="alien")
    assert wait_for(lambda: not p.alive(), 20) and p.stop() == 0, p.log_text()
    doc = json.loads(stats.read_text())
    assert doc["published"] == {"/chatter": 3}
    assert "alien_msgs/msg/Thing is not installed" in doc["skipped"]["/alien"]
    assert "warning: not replaying /alien" in p.log_text() and "Traceback" not in p.log_text()


def test_an_old_bag_is_replayed_in_the_installed_layout(tmp_path, original):
    """A bag recorded before LegEdge.status and ServoStatus.reasons: the player re-encodes those topics,
    so a recorder subscribed with the installed types gets every message, as the new bag gives it."""
    old = synthetic.write_bag(tmp_path / "old", frames=FRAMES, rate=RATE, old_layout=True)
    out = tmp_path / "replayed"
    rec = recorder(tmp_path, out, include_regex="^/(leg_edges|servo/status)$")
    player = replay(tmp_path, old, "--topics", "/leg_edges", "/servo/status", "--rate", "4", "--delay", "0.2",
                    "--wait-subscribers", "20", name="old")
    try:
        finish(player, rec, 60)
    finally:
        player.stop()
        rec.stop()
    got, new = open_bag(out), open_bag(original)
    assert "uint8 status" in got.topic("/leg_edges").definition  # recorded with the installed schema
    for topic in ("/leg_edges", "/servo/status"):
        a = [deserialize(m.type_name, m.data) for m in new.messages(topics=[topic])]
        b = [deserialize(m.type_name, m.data) for m in got.messages(topics=[topic])]  # the installed class
        assert b == a, topic
