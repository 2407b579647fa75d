"""Message classes and CDR deserialisation for bag data (rclpy's serialisation, no node, no init)."""

from __future__ import annotations

import importlib
import struct
from typing import Any


class DecodeError(ValueError):
    """A message cannot be decoded here: unknown type, or bytes that do not match it."""


_classes: dict[str, Any] = {}


def message_class(type_name: str) -> Any:
    """``pkg/msg/Type`` -> the installed Python message class (what rosidl_runtime_py's
    ``get_message`` returns). ImportError, AttributeError or ValueError when it is not installed."""
    cls = _classes.get(type_name)
    if cls is None:
        pkg, kind, name = type_name.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
        _classes[type_name] = cls
    return cls


def deserialize(type_name: str, data: bytes) -> Any:
    """CDR bytes of ``type_name`` -> the message; DecodeError with one clear sentence otherwise."""
    try:
        cls = message_class(type_name)
    except (ImportError, AttributeError, ValueError):
        raise DecodeError(f"type {type_name or '?'} is not installed here: cannot decode its messages") from None
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(bytes(data), cls)
    except Exception as exc:  # rclpy raises a bare RuntimeError/_rclpy error on bad bytes
        raise DecodeError(f"bytes do not decode as {type_name} ({type(exc).__name__})") from None


def header_stamp_ns(data: bytes) -> int | None:
    """The ``header.stamp`` [ns] of a CDR message whose first field is a std_msgs/Header.

    CDR: 4 bytes of encapsulation, then int32 sec and uint32 nanosec (little-endian when the
    encapsulation id is 0x0001). Reads two integers instead of decoding a whole image.
    """
    if len(data) < 12:
        return None
    endian = "<" if data[1] == 1 else ">"
    sec, nsec = struct.unpack_from(endian + "iI", data, 4)
    return sec * 1_000_000_000 + nsec
