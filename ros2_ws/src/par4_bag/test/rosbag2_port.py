"""rosbag2 Jazzy's metadata decoder, ported line for line to Python (for the tests only).

Followed: ros2/rosbag2 branch ``jazzy`` (commit 64717ee8),
- ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: ``convert<BagMetadata>::decode`` (l. 277),
  ``convert<TopicInformation>::decode`` (l. 158), ``convert<TopicMetadata>::decode`` (l. 125),
  ``convert<FileInformation>::decode`` (l. 207), ``convert<std::chrono::nanoseconds>`` (l. 228),
  ``convert<time_point>`` (l. 245), ``convert<unordered_map<string, string>>`` (l. 61);
- ``rosbag2_storage/include/rosbag2_storage/qos.hpp``: ``decode_for_version`` (l. 102);
- ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: ``convert<rclcpp::QoS>::decode`` (l. 167, with
  its int/string auto-detection), the policy decoders (l. 57-127), ``convert<rmw_time_t>::decode``
  (l. 137), ``convert<std::vector<rclcpp::QoS>>::decode`` (l. 260), ``to_rclcpp_qos_vector`` (l. 447);
- ``rosbag2_storage/src/rosbag2_storage/metadata_io.cpp``: ``read_metadata`` (the directory's
  ``metadata.yaml`` under ``rosbag2_bagfile_information``), ``deserialize_metadata``;
- ``rosbag2_storage_mcap/src/mcap_storage.cpp``: ``MCAPStorage::read_metadata`` (l. 414: the
  ``rosbag2`` metadata record's ``serialized_metadata``, then each channel's
  ``offered_qos_profiles`` string decoded with the record's version);
- rmw ``qos_string_conversions.c`` for the policy names.

yaml-cpp's semantics are kept where they decide acceptance: ``node[key]`` of a missing key is an
undefined node and ``as<T>()`` on it throws; ``as<std::string>()`` throws on a map or a sequence
(a null gives ``"null"``); ``as<int>``/``as<uint64_t>`` parse the scalar's text with a stream
(``keep_last`` is not an int, ``-1`` is not unsigned); ``as<bool>`` takes yaml-cpp's spellings.
A refusal raises :class:`BadConversionError`, as yaml-cpp throws ``TypedBadConversionError`` and rosbag2
turns it into "Exception on parsing info file".
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

NULL_TAG = "tag:yaml.org,2002:null"


class BadConversionError(Exception):
    """yaml-cpp's TypedBadConversionError / InvalidNode."""


# --- yaml-cpp's Node, as far as rosbag2 uses it ---------------------------------------------
class YNode:
    def __init__(self, node: Node | None) -> None:
        self.node = node  # None: undefined (a missing key)

    def defined(self) -> bool:
        return self.node is not None

    def is_null(self) -> bool:
        return isinstance(self.node, ScalarNode) and self.node.tag == NULL_TAG

    def is_sequence(self) -> bool:
        return isinstance(self.node, SequenceNode)

    def is_map(self) -> bool:
        return isinstance(self.node, MappingNode)

    def __getitem__(self, key: str) -> YNode:
        if not self.is_map():
            return YNode(None)
        for k, v in self.node.value:
            if isinstance(k, ScalarNode) and k.value == key:
                return YNode(v)
        return YNode(None)

    def __iter__(self):
        if self.is_sequence():
            return (YNode(v) for v in self.node.value)
        if self.is_map():
            return ((YNode(k), YNode(v)) for k, v in self.node.value)
        return iter(())

    def scalar(self) -> str:
        if not self.defined():
            raise BadConversionError("invalid node (missing key)")
        if not isinstance(self.node, ScalarNode):
            raise BadConversionError(f"not a scalar at line {self.node.start_mark.line + 1}")
        return self.node.value

    def as_str(self) -> str:
        if self.is_null():
            return "null"
        return self.scalar()

    def as_int(self, unsigned: bool = False) -> int:
        text = self.scalar().strip()
        if not re.fullmatch(r"[+]?\d+" if unsigned else r"[+-]?\d+", text):
            raise BadConversionError(f"{text!r} is not an {'unsigned ' if unsigned else ''}integer")
        return int(text)

    def try_int(self) -> int | None:
        try:
            return self.as_int()
        except BadConversionError:
            return None

    def as_bool(self) -> bool:
        text = self.scalar()
        for truth, names in ((True, ("y", "yes", "true", "on")), (False, ("n", "no", "false", "off"))):
            if any(text in (n, n.upper(), n.capitalize()) for n in names):
                return truth
        raise BadConversionError(f"{text!r} is not a bool")

    def as_str_list(self) -> list[str]:
        if not self.is_sequence():
            raise BadConversionError("not a sequence")
        return [n.as_str() for n in self]


def load(text: str) -> YNode:
    """YAML::Load."""
    return YNode(yaml.compose(text, Loader=yaml.SafeLoader))


# --- rmw's policy names (rmw/src/qos_string_conversions.c) ------------------------------------
HISTORY = ("system_default", "keep_last", "keep_all")
RELIABILITY = ("system_default", "reliable", "best_effort", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "best_available")
LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "best_available")
HISTORY_INT = (0, 1, 2, 3)  # SYSTEM_DEFAULT .. UNKNOWN (rmw/types.h)
INFINITE = (9223372036, 854775807)
FOXY_INFINITE = {(9223372036, 854775807), (0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


def _policy(node: YNode, names: tuple[str, ...]) -> str:
    """rmw_qos_*_policy_from_str: a known name, else 'unknown'."""
    text = node.as_str()
    return text if text in names else "unknown"


# --- decoded structures -----------------------------------------------------------------------
@dataclass
class QoS:
    history: str | int
    depth: int
    reliability: str | int
    durability: str | int
    deadline: tuple[int, int]
    lifespan: tuple[int, int]
    liveliness: str | int
    liveliness_lease_duration: tuple[int, int]
    avoid_ros_namespace_conventions: bool


@dataclass
class TopicMetadata:
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[QoS]
    type_description_hash: str


@dataclass
class TopicInformation:
    topic_metadata: TopicMetadata
    message_count: int


@dataclass
class FileInformation:
    path: str
    starting_time: int
    duration: int
    message_count: int


@dataclass
class BagMetadata:
    version: int = 9
    storage_identifier: str = ""
    duration: int = 0
    starting_time: int = 0
    message_count: int = 0
    topics_with_message_count: list[TopicInformation] = field(default_factory=list)
    relative_file_paths: list[str] = field(default_factory=list)
    compression_format: str = ""
    compression_mode: str = ""
    files: list[FileInformation] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ""


# --- qos.cpp ----------------------------------------------------------------------------------
def decode_rmw_time(node: YNode) -> tuple[int, int]:
    t = (node["sec"].as_int(unsigned=True), node["nsec"].as_int(unsigned=True))
    return INFINITE if t in FOXY_INFINITE else t


def decode_qos(node: YNode, version: int) -> QoS:
    history_int = node["history"].try_int()
    if history_int is not None and HISTORY_INT[0] <= history_int <= HISTORY_INT[-1]:
        history: str | int = history_int
        version = 8
    else:
        history = _policy(node["history"], HISTORY)
        version = 9
    if version <= 8:
        reliability: str | int = node["reliability"].as_int()
        durability: str | int = node["durability"].as_int()
        liveliness: str | int = node["liveliness"].as_int()
    else:
        reliability = _policy(node["reliability"], RELIABILITY)
        durability = _policy(node["durability"], DURABILITY)
        liveliness = _policy(node["liveliness"], LIVELINESS)
    depth = node["depth"].as_int() if history in ("keep_last", 1) else 0
    return QoS(
        history, depth, reliability, durability,
        decode_rmw_time(node["deadline"]), decode_rmw_time(node["lifespan"]), liveliness,
        decode_rmw_time(node["liveliness_lease_duration"]), node["avoid_ros_namespace_conventions"].as_bool(),
    )


def decode_qos_vector(node: YNode, version: int) -> list[QoS]:
    """decode_for_version<std::vector<rclcpp::QoS>>."""
    if not node.defined() or not node.is_sequence():
        raise BadConversionError("offered_qos_profiles: not a sequence of QoS maps")
    return [decode_qos(v, version) for v in node]


def to_rclcpp_qos_vector(serialized: str, version: int) -> list[QoS]:
    if not serialized:
        return []
    return decode_qos_vector(load(serialized), version)


# --- yaml.hpp ---------------------------------------------------------------------------------
def decode_topic_metadata(node: YNode, version: int) -> TopicMetadata:
    name, type_, fmt = node["name"].as_str(), node["type"].as_str(), node["serialization_format"].as_str()
    qos: list[QoS] = []
    if version >= 9:
        qos = decode_qos_vector(node["offered_qos_profiles"], version)
    elif version >= 4:
        qos = to_rclcpp_qos_vector(node["offered_qos_profiles"].as_str(), version)
    type_hash = node["type_description_hash"].as_str() if version >= 7 else ""
    return TopicMetadata(name, type_, fmt, qos, type_hash)


def decode_topic_information(node: YNode, version: int) -> TopicInformation:
    if not node.defined():
        raise BadConversionError("topic information undefined")
    tm = node["topic_metadata"]
    if not tm.defined():
        raise BadConversionError("topic_metadata undefined")
    return TopicInformation(decode_topic_metadata(tm, version), node["message_count"].as_int(unsigned=True))


def decode_nanoseconds(node: YNode) -> int:
    return node["nanoseconds"].as_int(unsigned=True)


def decode_time_point(node: YNode) -> int:
    return node["nanoseconds_since_epoch"].as_int(unsigned=True)


def decode_file_information(node: YNode) -> FileInformation:
    return FileInformation(node["path"].as_str(), decode_time_point(node["starting_time"]),
                           decode_nanoseconds(node["duration"]), node["message_count"].as_int(unsigned=True))


def decode_custom_data(node: YNode) -> dict[str, str]:
    """convert<unordered_map<string, string>>::decode: iterates the node (a null has no items)."""
    if not node.defined():
        raise BadConversionError("custom_data undefined")
    if node.is_sequence():
        raise BadConversionError("custom_data is a sequence")
    return {k.as_str(): v.as_str() for k, v in node}


def decode_bag_metadata(node: YNode) -> BagMetadata:
    m = BagMetadata()
    m.version = node["version"].as_int()
    m.storage_identifier = node["storage_identifier"].as_str()
    m.duration = decode_nanoseconds(node["duration"])
    m.starting_time = decode_time_point(node["starting_time"])
    m.message_count = node["message_count"].as_int(unsigned=True)
    topics = node["topics_with_message_count"]
    if not topics.defined() or not topics.is_sequence():
        raise BadConversionError("topics_with_message_count: not a sequence")
    m.topics_with_message_count = [decode_topic_information(t, m.version) for t in topics]
    m.relative_file_paths = node["relative_file_paths"].as_str_list()
    if m.version >= 3:
        m.compression_format = node["compression_format"].as_str()
        m.compression_mode = node["compression_mode"].as_str()
    if m.version >= 5:
        files = node["files"]
        if not files.is_sequence():
            raise BadConversionError("files: not a sequence")
        m.files = [decode_file_information(f) for f in files]
    if m.version >= 6:
        m.custom_data = decode_custom_data(node["custom_data"])
    if m.version >= 8:
        m.ros_distro = node["ros_distro"].as_str()
    return m


# --- metadata_io.cpp and mcap_storage.cpp ---------------------------------------------------------
def read_metadata_yaml(text: str) -> BagMetadata:
    """MetadataIo::read_metadata: ``ros2 bag info <dir>`` / ``ros2 bag play <dir>``."""
    return decode_bag_metadata(load(text)["rosbag2_bagfile_information"])


def read_mcap_metadata(record: dict[str, str] | None, channels: dict[str, dict[str, str]]) -> tuple[
        BagMetadata, dict[str, list[QoS]]]:
    """MCAPStorage::read_metadata: the ``rosbag2`` record (if any), then each channel's QoS string
    decoded with the record's version (8 when there is no record)."""
    meta = BagMetadata()
    serialized = (record or {}).get("serialized_metadata", "")
    if serialized:
        meta = decode_bag_metadata(load(serialized))
    else:
        meta.version = 8
    qos = {topic: to_rclcpp_qos_vector(md["offered_qos_profiles"], meta.version)
           for topic, md in channels.items() if "offered_qos_profiles" in md}
    return meta, qos
