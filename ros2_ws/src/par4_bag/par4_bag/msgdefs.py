"""Full message definition text and type hashes from the installed ``.msg`` files (no rclpy).

rosbag2 stores, for each topic type, the ``.msg`` text of the type followed by the text of every
type it uses, each introduced by a separator line of 80 ``=`` and ``MSG: pkg/Type``; Foxglove and
rosbags rebuild the decoder from that text alone. The files are looked up in the ``share``
directory of every prefix of ``AMENT_PREFIX_PATH`` and, because a PyPI install may leave that
variable unset, of ``sys.prefix``.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

SEPARATOR = "=" * 80
PRIMITIVES = frozenset(
    ("bool", "byte", "char", "float32", "float64", "string", "wstring")
    + tuple(f"{s}int{n}" for s in ("", "u") for n in (8, 16, 32, 64))
)


class DefinitionNotFoundError(LookupError):
    """The ``.msg`` file of a type (or of one of its fields' types) is not installed here."""


@dataclass(frozen=True)
class MessageDefinition:
    """What a bag's schema record holds: ``encoding`` is ``ros2msg``, or ``''`` when unknown."""

    type_name: str  # pkg/msg/Type
    encoding: str
    text: str
    type_hash: str = ""  # RIHS01_..., '' when not known


def share_dirs() -> list[Path]:
    """The ``share`` directories searched, in order (AMENT_PREFIX_PATH first, then sys.prefix)."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if share.is_dir() and share not in seen:
            seen.append(share)
    return seen


def split_type(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (pkg, Type); ValueError otherwise."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        pkg, name = parts[0], parts[2]
    elif len(parts) == 2:
        pkg, name = parts
    else:
        raise ValueError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")
    if not pkg or not name:
        raise ValueError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")
    return pkg, name


def _find(pkg: str, name: str, suffix: str) -> Path | None:
    for share in share_dirs():
        candidate = share / pkg / "msg" / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


@lru_cache(maxsize=256)
def msg_text(pkg: str, name: str) -> str:
    """The text of ``pkg/msg/name.msg``; DefinitionNotFoundError when it is not installed."""
    path = _find(pkg, name, ".msg")
    if path is None:
        raise DefinitionNotFoundError(f"{pkg}/msg/{name}.msg not found under {[str(s) for s in share_dirs()]}")
    return path.read_text(encoding="utf-8")


def field_types(text: str, pkg: str) -> list[tuple[str, str]]:
    """The non-primitive field types of a ``.msg`` text, as (pkg, Type), in order of first use.

    Constants (``uint8 X=1``) are primitive; a type without a package is of ``pkg``, except the
    legacy ``Header`` which is ``std_msgs/Header`` (as rosidl reads it).
    """
    out: list[tuple[str, str]] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2:
            continue
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVES:
            continue
        if "/" in base:
            dep = split_type(base)
        elif base == "Header":
            dep = ("std_msgs", "Header")
        else:
            dep = (pkg, base)
        if dep not in out:
            out.append(dep)
    return out


def full_text(type_name: str) -> str:
    """The rosbag2 ``ros2msg`` text of ``type_name``: its ``.msg`` then each dependency's.

    Raises DefinitionNotFoundError when the type or one of its dependencies is not installed.
    """
    pkg, name = split_type(type_name)
    root = msg_text(pkg, name)
    order: list[tuple[str, str]] = []
    pending = field_types(root, pkg)
    while pending:  # depth-first, each dependency once
        dep = pending.pop(0)
        if dep in order or dep == (pkg, name):
            continue
        order.append(dep)
        pending = field_types(msg_text(*dep), dep[0]) + pending
    parts = [root.rstrip("\n")]
    for dep_pkg, dep_name in order:
        parts.append(f"{SEPARATOR}\nMSG: {dep_pkg}/{dep_name}\n{msg_text(dep_pkg, dep_name).rstrip()}")
    return "\n".join(parts) + "\n"


def type_hash(type_name: str) -> str:
    """The RIHS01 hash rosidl wrote beside the ``.msg`` (``Type.json``), or '' if there is none."""
    try:
        pkg, name = split_type(type_name)
    except ValueError:
        return ""
    path = _find(pkg, name, ".json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    wanted = f"{pkg}/msg/{name}"
    return next((h.get("hash_string", "") for h in hashes if h.get("type_name") == wanted), "")


def definition(type_name: str) -> MessageDefinition:
    """The schema to record for ``type_name``; encoding '' (and no text) when it cannot be found."""
    canonical = type_name
    try:
        pkg, name = split_type(type_name)
        canonical = f"{pkg}/msg/{name}"
        return MessageDefinition(canonical, "ros2msg", full_text(type_name), type_hash(type_name))
    except (DefinitionNotFoundError, ValueError, OSError):
        return MessageDefinition(canonical, "", "", type_hash(type_name))
