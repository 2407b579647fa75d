"""Bags recorded before ``LegEdge.status`` and ``ServoStatus.reasons`` existed: their schema text lacks
the fields and their CDR is the shorter layout (made here by rosbags, not by the decoders under test).
Every reader decodes them by the bag's own schema and gives the installed default for what is missing."""

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message

from par4_bag import old_layout, synthetic
from par4_bag.decode import DecodeError, decode, deserialize, layout, same_layout, transcode
from par4_bag.msgdefs import full_text
from par4_bag.reader import open_bag
from par4_bag.recover import recover, summary_start
from par4_bag.report import make_report
from par4_bag.report_load import load_run
from par4_interfaces.msg import LegEdges, ServoStatus

EDGES, STATUS = old_layout.TYPES
FRAMES = 60


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return (synthetic.write_bag(root / "new", frames=FRAMES), synthetic.write_bag(root / "old", frames=FRAMES,
                                                                                   old_layout=True))


def sample(key):
    return dict(synthetic.frame(3, 50.0, 10**18))[key]


def test_the_old_text_lacks_the_fields_and_its_layout_differs():
    old = old_layout.old_definition(EDGES)
    assert "uint8 status" not in old and "STATUS_OK" not in old and "MSG: par4_interfaces/LegEdge" in old
    assert "uint8[] reasons" not in old_layout.old_definition(STATUS)
    for t in old_layout.TYPES:
        assert same_layout(t, full_text(t))
        assert not same_layout(t, old_layout.old_definition(t))
    # comments, blank lines, constants and default values do not change the layout
    bare = "\n".join(re.sub(r"#.*", "", line).rstrip() for line in full_text(STATUS).splitlines()
                     if not re.match(r"uint8 (REASON|STATE)_", line))
    assert same_layout(STATUS, bare)
    # a field whose type changed does
    assert not same_layout(EDGES, full_text(EDGES).replace("float64 residual", "float32 residual"))
    # the nested type is named with its package in the layout (LegEdge[] -> par4_interfaces/LegEdge[])
    root = dict(layout(EDGES, full_text(EDGES)))["par4_interfaces/LegEdges"]
    assert ("par4_interfaces/LegEdge[]", "edges") in root and ("std_msgs/Header", "header") in root


@pytest.mark.parametrize("key", ["edges", "status"])
def test_old_bytes_decode_by_the_bag_schema_with_defaults(key):
    msg = sample(key)
    if key == "edges":
        msg.edges[2].status = 5
    else:
        msg.reasons = [ServoStatus.REASON_STALE_EDGES, ServoStatus.REASON_EDGES_DROPPED]
    type_name = old_layout.TYPES[key == "status"]
    old = old_layout.old_cdr(msg)
    # the installed class cannot read the shorter layout: what decoding by the bag's schema is for
    with pytest.raises(Exception):  # noqa: B017 - rclpy raises its own RMWError
        deserialize_message(old, type(msg))
    got = deserialize(type_name, old, old_layout.old_definition(type_name))
    assert type(got) is type(msg)
    if key == "edges":
        assert [e.status for e in got.edges] == [0] * 8  # the default: the bag did not say
        msg.edges[2].status = 0
    else:
        assert list(got.reasons) == []
        msg.reasons = []
    assert got == msg  # every field the bag has, as written
    # bytes of the new layout still go the installed way, with or without the schema text
    assert deserialize(type_name, serialize_message(msg), full_text(type_name)) == msg
    assert deserialize(type_name, serialize_message(msg)) == msg


def test_bad_bytes_and_bad_schemas_are_decode_errors():
    old_text = old_layout.old_definition(EDGES)
    with pytest.raises(DecodeError, match="by the bag's schema"):
        deserialize(EDGES, b"\x00\x01\x00\x00\x05", old_text)
    with pytest.raises(DecodeError, match="does not parse"):
        deserialize(EDGES, b"\x00\x01\x00\x00", "std_msgs/Header header\nno_such_type[ x")


def test_a_type_not_installed_decodes_by_its_schema():
    text = "uint32 count\nstring label\n"
    data = b"\x00\x01\x00\x00" + (7).to_bytes(4, "little") + (4).to_bytes(4, "little") + b"abc\x00"
    got = deserialize("nowhere_msgs/msg/Counter", data, text)
    assert (got.count, got.label) == (7, "abc")
    with pytest.raises(DecodeError, match="not installed"):
        deserialize("nowhere_msgs/msg/Counter", data)


def test_the_bag_keeps_the_old_schema_and_reads_it(bags):
    _new, old = bags
    with open(old / "old_0.mcap", "rb") as f:
        schemas = {s.name: s.data.decode() for s in make_reader(f).get_summary().schemas.values()}
    assert "uint8 status" not in schemas[EDGES] and "uint8 status" in full_text(EDGES)
    bag = open_bag(old)
    n = 0
    for m in bag.messages(topics=["/leg_edges", "/servo/status"]):
        msg = decode(m)
        assert isinstance(msg, LegEdges | ServoStatus)
        if isinstance(msg, LegEdges):
            assert len(msg.edges) == 8 and all(e.valid and e.status == 0 for e in msg.edges)
        else:
            assert list(msg.reasons) == [] and msg.gain == synthetic.GAIN
        n += 1
    assert n == 2 * FRAMES


def test_transcode_gives_the_installed_layout(bags):
    new, old = bags
    pairs = zip(open_bag(new).messages(topics=["/leg_edges", "/servo/status"]),
                open_bag(old).messages(topics=["/leg_edges", "/servo/status"]), strict=True)
    for a, b in pairs:
        cls = LegEdges if a.topic == "/leg_edges" else ServoStatus
        assert len(b.data) < len(a.data)
        # the installed class reads the re-encoded old message as it reads the new one (padding bytes aside)
        assert deserialize_message(transcode(b), cls) == deserialize_message(a.data, cls)
        assert transcode(a) is a.data  # the same layout: the bytes untouched


def test_the_report_of_an_old_bag_is_that_of_the_new_one(bags, tmp_path):
    new, old = bags
    run_old = load_run(open_bag(old))
    assert not [n for n in run_old.notes if "could not be decoded" in n]
    a = make_report(open_bag(new), tmp_path / "new").summary
    b = make_report(open_bag(old), tmp_path / "old").summary
    assert a.pop("bag") != b.pop("bag")
    assert b["servo"]["decay_rate_fit_per_s"] == pytest.approx(synthetic.GAIN, rel=1e-6)
    assert json.dumps(a, default=float, sort_keys=True) == json.dumps(b, default=float, sort_keys=True)


def test_recover_keeps_an_old_bag_readable(bags, tmp_path):
    _new, old = bags
    killed = tmp_path / "killed"
    shutil.copytree(old, killed)
    (killed / "metadata.yaml").unlink()
    mcap = killed / "old_0.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: summary_start(data)])  # the metadata record, summary and footer gone, as after SIGKILL
    assert not open_bag(killed).complete
    result = recover(killed)
    assert result.action == "recovered" and result.messages == open_bag(old).message_count
    bag = open_bag(killed)
    assert bag.complete
    assert "uint8 status" not in bag.topic("/leg_edges").definition  # the schema the data was written with
    statuses = [decode(m) for m in bag.messages(topics=["/servo/status"])]
    assert statuses and all(list(s.reasons) == [] for s in statuses)
    assert [s.error_norm for s in statuses] == sorted((s.error_norm for s in statuses), reverse=True)


def test_the_commands_read_an_old_bag(bags, tmp_path):
    _new, old = bags
    par4 = [sys.executable, "-m", "par4_bringup.cli"]
    info = subprocess.run([*par4, "bag", "info", str(old)], capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    assert "par4_interfaces/msg/LegEdges" in info.stdout
    rep = subprocess.run([*par4, "report", str(old), "-o", str(tmp_path / "rep")], capture_output=True, text=True,
                         timeout=300)
    assert rep.returncode == 0, rep.stderr
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "could not be decoded" not in md and "| fitted decay rate [1/s] | 2 |" in md


def test_a_field_whose_type_changed_keeps_the_default():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from par4_bag.msgdefs import msg_text

    text = msg_text("par4_interfaces", "LegEdge").replace("uint32 num_samples", "string num_samples")
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(text, "par4_interfaces/msg/LegEdge"))
    cls = store.types["par4_interfaces/msg/LegEdge"]
    old = cls(leg=2, edge=1, normal_pixel=np.array([0.6, 0.8, -3.0]), normal_camera=np.zeros(3), residual=0.5,
              num_samples="many", valid=True, status=4)
    got = deserialize("par4_interfaces/msg/LegEdge", bytes(store.serialize_cdr(old, cls.__msgtype__)), text)
    assert (got.leg, got.residual, got.status, list(got.normal_pixel)) == (2, 0.5, 4, [0.6, 0.8, -3.0])
    assert got.num_samples == 0  # the installed default, not the string
