"""Bad input gives one clear error (never a traceback) and what can be read is read; recover."""

import shutil
import sqlite3
import subprocess
import sys

import pytest
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as PeerReader
from std_msgs.msg import String

from par4_bag.decode import DecodeError, deserialize
from par4_bag.mcap_writer import BagWriter
from par4_bag.msgdefs import MessageDefinition, definition
from par4_bag.reader import BagError, open_bag
from par4_bag.recover import recover

T0 = 1_700_000_000_000_000_000


def par4(*args):
    """Run the `par4` CLI; return (code, stdout, stderr)."""
    p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", *args], capture_output=True, text=True, timeout=60)
    return p.returncode, p.stdout, p.stderr


def killed_recording(tmp_path, flushed=40, unflushed=7):
    """The on-disk state of a recorder killed after ``flushed`` messages reached the disk."""
    w = BagWriter(tmp_path / "live", chunk_size=2048, custom_data={"goal": "0 0 -0.9 0"})
    w.add_topic("/chatter", definition("std_msgs/msg/String"))
    for k in range(flushed):
        w.write("/chatter", serialize_message(String(data=f"m{k:03d}" + "x" * 100)), T0 + k * 1000)
    w.flush()  # what the timed flush does
    for k in range(flushed, flushed + unflushed):
        w.write("/chatter", serialize_message(String(data=f"m{k:03d}")), T0 + k * 1000)
    dead = tmp_path / "dead"
    dead.mkdir()
    shutil.copy(w.path, dead / "dead_0.mcap")  # no summary, no footer, no metadata.yaml
    w.close()
    return dead


def test_missing_empty_foreign_and_sqlite_files(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        open_bag(tmp_path / "nope")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="empty"):
        open_bag(tmp_path / "empty.mcap")
    (tmp_path / "foreign.mcap").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(BagError, match="not an MCAP file"):
        open_bag(tmp_path / "foreign.mcap")
    sqlite3.connect(tmp_path / "old.db3").execute("create table t (x)").connection.commit()
    with pytest.raises(BagError, match="sqlite3"):
        open_bag(tmp_path / "old.db3")
    (tmp_path / "folder").mkdir()
    with pytest.raises(BagError, match="no .mcap file"):
        open_bag(tmp_path / "folder")


def test_truncated_file_is_read_up_to_the_damage(tmp_path):
    dead = killed_recording(tmp_path)
    bag = open_bag(dead)
    assert not bag.complete
    assert bag.topics["/chatter"].count == 40
    assert [deserialize("std_msgs/msg/String", m.data).data[:4] for m in bag.messages()][-1] == "m039"
    assert any("recover" in p for p in bag.problems)
    # cut inside a chunk: the chunks before the cut are still read
    data = (dead / "dead_0.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    cut = open_bag(tmp_path / "cut.mcap")
    assert 0 < cut.topics["/chatter"].count < 40
    assert any("stopped reading" in p for p in cut.problems)


def test_unknown_topic_and_undecodable_type(tmp_path):
    w = BagWriter(tmp_path / "b")
    w.add_topic("/chatter", definition("std_msgs/msg/String"))
    w.add_topic("/alien", MessageDefinition("alien_msgs/msg/Thing", "", ""))
    w.write("/chatter", serialize_message(String(data="hi")), T0)
    w.write("/alien", b"\x00\x01\x00\x00\x07", T0 + 1)
    w.close()
    bag = open_bag(tmp_path / "b")
    with pytest.raises(BagError, match="not in the bag.*/alien, /chatter"):
        list(bag.messages(topics=["/nope"]))
    alien = next(bag.messages(topics=["/alien"]))
    with pytest.raises(DecodeError, match="not installed"):
        deserialize(alien.type_name, alien.data)
    with pytest.raises(DecodeError, match="do not decode"):
        deserialize("sensor_msgs/msg/Image", b"\x00\x01\x00\x00\x01")
    assert deserialize("std_msgs/msg/String", next(bag.messages(topics=["chatter"])).data).data == "hi"


def test_recover_rebuilds_an_indexed_bag_the_peer_reads(tmp_path):
    dead = killed_recording(tmp_path)
    with pytest.raises(Exception), PeerReader(dead) as r:  # noqa: B017 - the peer refuses it
        list(r.messages())
    result = recover(dead)
    assert (result.action, result.messages) == ("recovered", 40)
    assert (dead / "dead_0.mcap.truncated").exists() and (dead / "metadata.yaml").exists()
    bag = open_bag(dead)
    assert bag.complete and bag.topics["/chatter"].count == 40
    assert bag.custom_data["goal"] == "0 0 -0.9 0"  # kept from the record written at the start
    with PeerReader(dead) as r:
        assert r.message_count == 40
        assert sum(1 for _ in r.messages()) == 40
    assert recover(dead).action == "nothing"
    (dead / "metadata.yaml").unlink()
    assert recover(dead).action == "metadata" and (dead / "metadata.yaml").exists()


def test_recover_to_another_folder_leaves_the_original(tmp_path):
    dead = killed_recording(tmp_path)
    before = (dead / "dead_0.mcap").read_bytes()
    result = recover(dead / "dead_0.mcap", tmp_path / "fixed")
    assert result.messages == 40 and (dead / "dead_0.mcap").read_bytes() == before
    with PeerReader(tmp_path / "fixed") as r:
        assert r.message_count == 40


def test_cli_errors_are_one_line_without_traceback(tmp_path):
    (tmp_path / "foreign.mcap").write_text("hello")
    for args in (["bag", "info", str(tmp_path / "nope")], ["bag", "info", str(tmp_path / "foreign.mcap")],
                 ["bag", "recover", str(tmp_path / "nope")], ["report", str(tmp_path / "foreign.mcap")],
                 ["replay", str(tmp_path / "nope")]):
        code, _out, err = par4(*args)
        assert code == 2, args
        assert "Traceback" not in err and err.count("\n") == 1 and "error:" in err, (args, err)


def test_cli_info_and_recover_on_a_killed_recording(tmp_path):
    dead = killed_recording(tmp_path)
    code, out, err = par4("bag", "info", str(dead))
    assert code == 0 and "Complete:          no" in out and "Count:      40" in out and "recover" in err
    code, out, _err = par4("bag", "recover", str(dead))
    assert code == 0 and "recovered 40 messages on 1 topics" in out
    code, out, _err = par4("bag", "info", str(dead), "--json")
    assert code == 0 and '"complete": true' in out
