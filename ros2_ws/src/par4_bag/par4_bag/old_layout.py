"""The par4_interfaces layout before ``LegEdge.status`` and ``ServoStatus.reasons``, for tests.

A bag recorded before those fields were added holds, as its schema, the ``.msg`` text without them
and, as data, CDR of that shorter layout. :func:`old_definition` gives that text (the installed
text with the new fields' lines and their constants removed) and :func:`old_cdr` that CDR, encoded
by rosbags (a CDR implementation other than the decoders under test; rosbags is a test
dependency). :func:`par4_bag.synthetic.write_bag` with ``old_layout=True`` writes such a bag.
"""

from __future__ import annotations

import array
import re
from functools import lru_cache
from typing import Any

import numpy as np

from par4_bag.msgdefs import SEPARATOR, full_text, split_type

# type -> the lines its .msg did not have yet (the field and its constants)
REMOVED = {
    "par4_interfaces/LegEdge": re.compile(r"^uint8 (status\b|STATUS_)"),
    "par4_interfaces/ServoStatus": re.compile(r"^uint8(\[\] reasons\b| REASON_)"),
}
TYPES = ("par4_interfaces/msg/LegEdges", "par4_interfaces/msg/ServoStatus")  # topics' types that change


def old_definition(type_name: str) -> str:
    """The rosbag2 ``ros2msg`` text of ``type_name`` as the older interfaces had it."""
    current = "/".join(split_type(type_name))
    out = []
    for line in full_text(type_name).splitlines():
        if line.startswith("MSG: "):
            current = "/".join(split_type(line[5:].strip()))
        elif line != SEPARATOR and current in REMOVED and REMOVED[current].match(line):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def _sections(text: str) -> list[tuple[str, str]]:
    """(pkg/msg/Type, .msg text) of each section of a ``ros2msg`` text, the root type first."""
    parts = text.split(SEPARATOR + "\n")
    out = [("", parts[0])]
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        pkg, name = split_type(head.removeprefix("MSG: ").strip())
        out.append((f"{pkg}/msg/{name}", body))
    return out


@lru_cache(maxsize=8)
def _typestore(type_name: str) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, body in _sections(old_definition(type_name)):
        types.update(get_types_from_msg(body, name or type_name))
    store.register(types)
    return store


def _ros_type(msg: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message instance."""
    return f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"


def _convert(store: Any, msg: Any) -> Any:
    """The rosbags message of ``store``'s (older) type with the fields of the rclpy ``msg`` it has."""
    import dataclasses

    cls = store.types[_ros_type(msg)]
    values = {}
    for f in dataclasses.fields(cls):
        if f.name == "__msgtype__":
            continue
        v = getattr(msg, f.name)
        if hasattr(v, "get_fields_and_field_types"):
            v = _convert(store, v)
        elif isinstance(v, list) and v and hasattr(v[0], "get_fields_and_field_types"):
            v = [_convert(store, x) for x in v]
        elif isinstance(v, array.array) or (isinstance(v, list) and v and isinstance(v[0], (bool, int, float))):
            v = np.array(v)  # rosbags takes primitive arrays as numpy arrays
        values[f.name] = v
    return cls(**values)


def old_cdr(msg: Any) -> bytes:
    """CDR of the rclpy message ``msg`` in the older layout of its type (fields it lacked dropped)."""
    store = _typestore(_ros_type(msg))
    return bytes(store.serialize_cdr(_convert(store, msg), _ros_type(msg)))
