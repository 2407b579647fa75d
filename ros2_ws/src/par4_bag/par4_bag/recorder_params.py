"""The recorder node's parameters: one schema (name, default, units, validation), no rclpy.

The node declares every entry read-only (they fix the file being written) and refuses to start,
with the ParamError naming the parameter, when a value is invalid.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from par4_bag.mcap_writer import COMPRESSIONS
from par4_runtime.param_spec import ParamSpec, positive, validate_all

IMAGE_TYPE = "sensor_msgs/msg/Image"  # the topics ``image_every`` divides
IMAGE_EVERY_KEY = "par4_image_every"  # bag custom_data: the ``image_every`` the bag was recorded with


def _regex(value: Any) -> str | None:
    try:
        re.compile(value)
    except re.error as exc:
        return f"not a valid regular expression ({exc})"
    return None


def _topics(value: Any) -> str | None:
    try:
        parse_topics(value)
    except ValueError as exc:
        return str(exc)
    return None


def _custom(value: Any) -> str | None:
    try:
        parse_custom_data(value)
    except ValueError as exc:
        return str(exc)
    return None


SCHEMA: tuple[ParamSpec, ...] = (
    # --- output -------------------------------------------------------------------------------
    ParamSpec("output_dir", "", "bag folder to create (must be absent or empty); '' = ./par4_bag_<UTC date_time>"),
    ParamSpec(
        "compression",
        "zstd",
        f"chunk compression, one of {list(COMPRESSIONS)}",
        lambda v: None if v in COMPRESSIONS else f"must be one of {list(COMPRESSIONS)}",
    ),
    ParamSpec("compression_level", 1, "codec level (zstd -7..22: 1 = fast, 3 = the codec's default; lz4 0..16)",
              lambda v: None if -7 <= v <= 22 else "must be in [-7, 22]"),
    ParamSpec("chunk_size", 4 * 1024 * 1024, "uncompressed chunk size [bytes], >= 1024",
              lambda v: None if v >= 1024 else "must be >= 1024 bytes"),
    ParamSpec("flush_period", 0.2, "longest time data waits in memory before it is written as a chunk [s]", positive),
    ParamSpec("custom_data", "", "'key=value;key=value' stored in the bag metadata (e.g. goal=0 0 -0.85 20)", _custom),
    # --- topic selection -----------------------------------------------------------------------
    ParamSpec("include_regex", "", "record topics whose full name matches (re.search); '' = every topic", _regex),
    ParamSpec("exclude_regex", "", "never record topics whose full name matches (re.search); '' = none", _regex),
    ParamSpec("include_hidden", False, "also record hidden topics (a name part starting with '_')"),
    ParamSpec("topics", "", "'name=pkg/msg/Type;...' subscribed at start, before any publisher exists (reliable, "
              "volatile), so the first messages are not lost to discovery; others are still discovered", _topics),
    ParamSpec("discovery_period", 0.5, "period of the topic discovery that subscribes to new topics [s]", positive),
    # --- subscriptions and backlog -------------------------------------------------------------
    # 1000: a recorder at normal scheduling beside a SCHED_FIFO loop that fills the cores is starved
    # for seconds at a time; the middleware then holds what comes meanwhile (with the profile's
    # 4096-message shared-memory port) instead of dropping it (docs/results.md, "The recorder beside
    # a loop that fills the cores"). Images are held only while it is that far behind.
    ParamSpec("queue_depth", 1000, "history depth of each subscription [messages], >= 1: what waits in the "
              "middleware while the recorder is behind", lambda v: None if v >= 1 else "must be >= 1"),
    ParamSpec("max_queue_mb", 512.0, "writer backlog above which new messages are dropped and counted [MB]",
              positive),
    ParamSpec("stats_period", 5.0, "period of the per-topic count log [s]; 0 = only at the end",
              lambda v: None if v >= 0 else "must be >= 0"),
    ParamSpec("image_every", 1, "record one message in N of each sensor_msgs/msg/Image topic (the camera's, the "
              "debug image), by the publisher's sequence number: 1, 1 + N, ...; the others are counted as "
              f"skipped, not lost; N is in the bag metadata ({IMAGE_EVERY_KEY}) [>= 1]",
              lambda v: None if v >= 1 else "must be >= 1"),
    ParamSpec("edge_annotations", True, "also write vision/edge_annotations (foxglove_msgs/ImageAnnotations: the "
              "detected and desired edges, one per leg_edges message) for Foxglove's image panel"),
)


def parse_custom_data(text: str) -> dict[str, str]:
    """``'a=1;b=x y'`` -> {'a': '1', 'b': 'x y'}; ValueError on an entry without '=' or a key."""
    out: dict[str, str] = {}
    for item in (text or "").split(";"):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"custom_data entry {item!r} is not key=value")
        out[key.strip()] = value.strip()
    return out


def parse_topics(text: str) -> dict[str, str]:
    """``'/a=pkg/msg/T; b=pkg/msg/U'`` -> {'/a': 'pkg/msg/T', '/b': 'pkg/msg/U'}; ValueError if malformed."""
    out: dict[str, str] = {}
    for item in (text or "").split(";"):
        if not item.strip():
            continue
        name, sep, type_name = item.partition("=")
        name, type_name = name.strip(), type_name.strip()
        if not sep or not name or type_name.count("/") != 2:
            raise ValueError(f"topics entry {item!r} is not name=pkg/msg/Type")
        out[name if name.startswith("/") else "/" + name] = type_name
    return out


def par4_topics(namespace: str = "") -> str:
    """The ``topics`` value for a Par4 run: the loop's topics (par4_description.names) with their
    types, to subscribe before the nodes start (``namespace`` e.g. '/robot1')."""
    from par4_description import names

    types = {
        names.IMAGE: "sensor_msgs/msg/Image",
        names.CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
        names.JOINT_STATES: "sensor_msgs/msg/JointState",
        names.GROUND_TRUTH_POSE: "geometry_msgs/msg/PoseStamped",
        names.LEG_EDGES: "par4_interfaces/msg/LegEdges",
        names.SERVO_COMMANDS: "std_msgs/msg/Float64MultiArray",
        names.SERVO_COMMANDS_STAMPED: "sensor_msgs/msg/JointState",
        names.SERVO_STATUS: "par4_interfaces/msg/ServoStatus",
        names.SERVO_GOAL_EDGES: "par4_interfaces/msg/LegEdges",
        names.SERVO_GOAL_POSE: "geometry_msgs/msg/PoseStamped",
        names.SERVO_DESIRED_EDGES: "par4_interfaces/msg/LegEdges",
        names.SERVO_DESIRED_JOINTS: "sensor_msgs/msg/JointState",
        names.ROBOT_MARKERS: "visualization_msgs/msg/MarkerArray",
    }
    prefix = namespace.rstrip("/")
    absolute = {names.TF: "tf2_msgs/msg/TFMessage", names.TF_STATIC: "tf2_msgs/msg/TFMessage",
                names.CLOCK: "rosgraph_msgs/msg/Clock"}  # not under a namespace
    return ";".join([f"{prefix}/{name}={type_name}" for name, type_name in types.items()]
                    + [f"{name}={type_name}" for name, type_name in absolute.items()])


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Check every value of the schema (a missing one takes the default); return them by name.
    Raises ParamError naming the parameter."""
    return validate_all(SCHEMA, values)
