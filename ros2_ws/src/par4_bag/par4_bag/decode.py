"""Message classes and CDR deserialisation for bag data (rclpy's serialisation, no node, no init).

A bag carries, for each topic, the ``ros2msg`` schema its writer used: the type's ``.msg`` text and
each dependency's after a line of ``=`` and ``MSG: pkg/Type`` (as rosbag2 writes it). When that
schema lays the fields out as the installed type does (comments and constants aside), the bytes
are decoded by the installed class (rclpy, in C). When it differs, as in a bag recorded before a
field was added (``LegEdge.status``, ``ServoStatus.reasons``), the bytes are decoded by the bag's
own schema (``mcap_ros2``'s dynamic decoder) and copied into an instance of the installed class:
a field the bag lacks keeps the default of the installed type, a field the installed type lacks is
dropped, a field whose type changed keeps the default. So every reader of bags (report, reprocess,
replay, the view) gets the installed type from an old bag as from a new one.
"""

from __future__ import annotations

import importlib
import re
import struct
from collections.abc import Callable
from functools import lru_cache
from typing import Any, Protocol

from par4_bag.msgdefs import PRIMITIVES, DefinitionNotFoundError, full_text, split_type

__all__ = ["DecodeError", "message_class", "deserialize", "decode", "same_layout", "transcode", "header_stamp_ns"]


class DecodeError(ValueError):
    """A message cannot be decoded here: unknown type, or bytes that do not match it."""


class Stored(Protocol):
    """What a bag message carries to be decoded (:class:`par4_bag.reader.BagMessage`)."""

    type_name: str
    data: bytes
    definition: str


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


# --- the layout of a schema ------------------------------------------------------------------------
_SEPARATOR = re.compile(r"^={3,}\s*$", re.MULTILINE)


def _field_type(token: str, pkg: str) -> str:
    """A field's type with its package made explicit (``LegEdge[8]`` -> ``par4_interfaces/LegEdge[8]``)."""
    base, bracket, rest = token.partition("[")
    bound, sep, size = base.partition("<=")
    if bound in PRIMITIVES:
        return token
    if "/" in bound:
        dep_pkg, dep = split_type(bound)
    elif bound == "Header":
        dep_pkg, dep = "std_msgs", "Header"
    else:
        dep_pkg, dep = pkg, bound
    return f"{dep_pkg}/{dep}{sep}{size}{bracket}{rest}"


@lru_cache(maxsize=256)
def layout(type_name: str, text: str) -> tuple[tuple[str, tuple[tuple[str, str], ...]], ...]:
    """The wire layout a ``ros2msg`` schema describes: per message type, its fields (type, name)
    in order; comments, constants and default values left out (they do not change the bytes)."""
    sections: dict[str, tuple[tuple[str, str], ...]] = {}
    current = "/".join(split_type(type_name))
    for part in _SEPARATOR.split(text):
        fields: list[tuple[str, str]] = []
        for raw in part.splitlines():
            line = raw.split("#", 1)[0].strip()
            if line.startswith("MSG:"):
                current = "/".join(split_type(line[4:].strip()))
                continue
            tokens = line.split()
            if len(tokens) < 2 or "=" in tokens[1] or (len(tokens) > 2 and tokens[2].startswith("=")):
                continue  # blank, or a constant (NAME=value)
            fields.append((_field_type(tokens[0], current.split("/")[0]), tokens[1]))
        if fields or current not in sections:
            sections[current] = tuple(fields)
    return tuple(sorted(sections.items()))


@lru_cache(maxsize=256)
def same_layout(type_name: str, definition: str) -> bool:
    """True when the bag's schema ``definition`` of ``type_name`` lays its fields out as the installed
    ``.msg`` files do (also when either is unknown: the installed class is then the only decoder)."""
    if not definition.strip():
        return True
    try:
        installed = full_text(type_name)
    except (DefinitionNotFoundError, ValueError, OSError):
        return True
    try:
        return layout(type_name, definition) == layout(type_name, installed)
    except ValueError:  # a section name that is not a type name: not the installed layout
        return False


# --- decoding by the bag's schema ------------------------------------------------------------------
@lru_cache(maxsize=64)
def _schema_decoder(type_name: str, definition: str) -> Callable[[bytes], Any]:
    """The dynamic decoder (``mcap_ros2``) of the bag's schema text. When it cannot be built, a
    decoder that raises DecodeError saying why (kept, so a bad schema is parsed once per topic)."""
    why = ""
    try:
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        why = (f"the bag's schema of {type_name} differs from the installed one and mcap_ros2 "
               "(mcap-ros2-support) is not installed to decode by it")
    else:
        try:
            decoder = DecoderFactory().decoder_for("cdr", Schema(id=1, name=type_name, encoding="ros2msg",
                                                                 data=definition.encode("utf-8")))
            if decoder is not None:
                return decoder
            why = f"no decoder for the bag's schema of {type_name}"
        except Exception as exc:  # the vendored rosidl parser raises several types on a bad schema
            why = f"the bag's schema of {type_name} does not parse ({type(exc).__name__}: {exc})"

    def refuse(data: bytes) -> Any:
        raise DecodeError(why)

    return refuse


def _nested_class(field_type: str) -> Any:
    """The installed class of a message field, or of its elements, from rosidl's type string
    (``std_msgs/Header``, ``sequence<par4_interfaces/LegEdge>``, ``par4_interfaces/LegEdge[8]``);
    None for a primitive field."""
    base = field_type.removeprefix("sequence<").split(">", 1)[0].split("[", 1)[0].split("<=", 1)[0]
    if "/" not in base:
        return None
    pkg, name = base.split("/", 1)
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


@lru_cache(maxsize=64)
def _retyped(type_name: str, definition: str) -> frozenset[tuple[str, str]]:
    """(pkg/Type, field) of the fields the bag's schema and the installed one both have, with another
    type in each: their decoded values are not put into the installed message."""
    try:
        bag, installed = dict(layout(type_name, definition)), dict(layout(type_name, full_text(type_name)))
    except (DefinitionNotFoundError, ValueError, OSError):
        return frozenset()
    out = set()
    for section, fields in bag.items():
        mine = dict((n, t) for t, n in installed.get(section, ()))
        out.update((section, n) for t, n in fields if n in mine and mine[n] != t)
    return frozenset(out)


def _fill(cls: Any, src: Any, retyped: frozenset[tuple[str, str]]) -> Any:
    """An instance of the installed ``cls`` with the fields of the decoded ``src`` that it has, of
    the same type (not those in ``retyped``)."""
    msg = cls()
    section = f"{cls.__module__.split('.')[0]}/{cls.__name__}"
    for name, field_type in cls.get_fields_and_field_types().items():
        if not hasattr(src, name) or (section, name) in retyped:
            continue  # the bag's type has no such field, or another type: the installed default stays
        value = getattr(src, name)
        sub = _nested_class(field_type)
        if sub is not None:
            nested = field_type.startswith("sequence<") or field_type.endswith("]")
            value = [_fill(sub, v, retyped) for v in value] if nested else _fill(sub, value, retyped)
        setattr(msg, name, value)
    return msg


def deserialize(type_name: str, data: bytes, definition: str = "") -> Any:
    """CDR bytes of ``type_name`` -> the installed message; DecodeError with one clear sentence otherwise.

    ``definition``: the bag's ``ros2msg`` schema text of the type; when its layout differs from the
    installed one the bytes are decoded by it (module docstring). A type that is not installed but
    has a schema gives the dynamic decoder's object (attributes named as the fields)."""
    try:
        cls = message_class(type_name)
    except (ImportError, AttributeError, ValueError):
        cls = None
    if definition and (cls is None or not same_layout(type_name, definition)):
        decoder = _schema_decoder(type_name, definition)
        try:
            src = decoder(bytes(data))
        except DecodeError:
            raise
        except Exception as exc:  # struct.error, IndexError, UnicodeDecodeError... on bad bytes
            raise DecodeError(f"bytes do not decode as {type_name} by the bag's schema ({type(exc).__name__})") \
                from None
        return src if cls is None else _fill(cls, src, _retyped(type_name, definition))
    if cls is None:
        raise DecodeError(f"type {type_name or '?'} is not installed here: cannot decode its messages")
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(bytes(data), cls)
    except Exception as exc:  # rclpy raises a bare RuntimeError/_rclpy error on bad bytes
        raise DecodeError(f"bytes do not decode as {type_name} ({type(exc).__name__})") from None


def decode(m: Stored) -> Any:
    """A bag message -> the installed message, decoded by the bag's schema where it differs."""
    return deserialize(m.type_name, m.data, m.definition)


def transcode(m: Stored) -> bytes:
    """A bag message's CDR in the installed layout (the same bytes when the layouts agree): what a
    replay publishes, so a subscriber of the installed type reads an old bag right."""
    if same_layout(m.type_name, m.definition):
        return m.data
    from rclpy.serialization import serialize_message

    msg = decode(m)
    try:
        return serialize_message(msg)
    except Exception as exc:  # a type not installed here (the dynamic object) cannot be serialised
        raise DecodeError(f"cannot re-encode {m.type_name} in the installed layout ({type(exc).__name__})") from None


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
