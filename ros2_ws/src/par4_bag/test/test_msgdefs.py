"""Full message definition text (rosbag2's ros2msg convention) from the installed .msg files."""

from rosbags.typesys import get_types_from_msg

from par4_bag import msgdefs


def test_full_text_concatenates_every_dependency_once():
    text = msgdefs.full_text("par4_interfaces/msg/LegEdges")
    sep = "=" * 80 + "\n"
    parts = text.split(sep)
    # root, then std_msgs/Header, builtin_interfaces/Time, par4_interfaces/LegEdge: 4 parts
    assert len(parts) == 4
    assert "LegEdge[] edges" in parts[0]
    heads = sorted(p.splitlines()[0] for p in parts[1:])
    assert heads == ["MSG: builtin_interfaces/Time", "MSG: par4_interfaces/LegEdge", "MSG: std_msgs/Header"]


def test_peer_parser_rebuilds_the_types_from_the_text():
    text = msgdefs.full_text("par4_interfaces/msg/ServoStatus")
    types = get_types_from_msg(text, "par4_interfaces/msg/ServoStatus")
    assert set(types) == {"par4_interfaces/msg/ServoStatus", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"}
    fields = dict((name, kind) for name, kind in types["par4_interfaces/msg/ServoStatus"][1])
    assert "edge_error_sq" in fields and "joint_velocities" in fields


def test_field_types_skip_primitives_constants_and_resolve_packages():
    text = "uint8 A=1\nstring<=5 s\nfloat64[3] v\nLegEdge[] e\nHeader h  # legacy\ngeometry_msgs/Pose p\n"
    assert msgdefs.field_types(text, "pkg") == [("pkg", "LegEdge"), ("std_msgs", "Header"), ("geometry_msgs", "Pose")]


def test_type_hash_is_the_one_the_graph_reports():
    # the hash rmw_fastrtps reported for a std_msgs/String publisher on this machine
    graph = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    assert msgdefs.type_hash("std_msgs/msg/String") == graph
    assert msgdefs.type_hash("no_such_pkg/msg/X") == ""


def test_unknown_type_gives_an_empty_schema_not_an_error():
    d = msgdefs.definition("no_such_pkg/msg/Nothing")
    assert (d.encoding, d.text, d.type_name) == ("", "", "no_such_pkg/msg/Nothing")
    assert msgdefs.definition("std_msgs/String").type_name == "std_msgs/msg/String"


def test_share_dirs_fall_back_to_sys_prefix(monkeypatch):
    import sys
    from pathlib import Path

    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    msgdefs.msg_text.cache_clear()
    assert Path(sys.prefix) / "share" in msgdefs.share_dirs()
    assert "uint32 height" in msgdefs.full_text("sensor_msgs/msg/Image")
