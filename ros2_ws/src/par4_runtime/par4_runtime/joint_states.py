"""sensor_msgs/JointState -> the four joint positions, one rule for every consumer (no rclpy).

The simulator, a robot driver or a bag may send the joints named (in any order, other joints
beside them) or unnamed (exactly four positions, in :data:`par4_description.names.JOINT_NAMES`
order). A non-finite position is refused here with its reason, so no consumer sees a NaN.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np

from par4_description import names

from .stamps import stamp_ns

__all__ = ["NON_FINITE", "JointStateCdr", "JointStateCdrError", "joints_from_msg", "named_joint_values",
           "read_joint_state"]

NON_FINITE = "NaN or infinite position"  # how a refusal for a non-finite value starts


def joints_from_msg(msg: Any) -> tuple[np.ndarray | None, str]:
    """JointState (``name``, ``position``) -> (q (4,) [rad] in JOINT_NAMES order, "") or (None, why).

    Named: one position per name and every one of JOINT_NAMES present (reordered to that order).
    Unnamed: exactly 4 positions. Refused: any other size, a missing joint, NaN or inf.
    """
    return named_joint_values(list(msg.name), list(msg.position), "position", "positions")


def named_joint_values(given: list[str], values: list[Any], field: str,
                       plural: str) -> tuple[np.ndarray | None, str]:
    """One field of a JointState (``field``: its name in the refusals, ``plural`` that of several)
    by joint -> (values (4,) in JOINT_NAMES order, "") or (None, why): the rules of
    :func:`joints_from_msg`; a non-finite value is refused with a reason starting "NaN or infinite"."""
    if given:
        if len(values) != len(given):
            return None, f"{len(given)} names but {len(values)} {plural}"
        index = {n: k for k, n in enumerate(given)}
        missing = [n for n in names.JOINT_NAMES if n not in index]
        if missing:
            return None, f"missing joints {missing}"
        ordered = [float(values[index[n]]) for n in names.JOINT_NAMES]
    elif len(values) == len(names.JOINT_NAMES):
        ordered = [float(v) for v in values]
    else:
        return None, f"no names and {len(values)} {plural} (needs {len(names.JOINT_NAMES)})"
    bad = [n for n, v in zip(names.JOINT_NAMES, ordered, strict=True) if not math.isfinite(v)]
    if bad:
        return None, f"NaN or infinite {field} of {bad}"
    return np.array(ordered), ""


class JointStateCdrError(ValueError):
    """The bytes are not a CDR sensor_msgs/JointState."""


class _Positions:
    """What :func:`joints_from_msg` reads of a message: the names and the positions."""

    __slots__ = ("name", "position")

    def __init__(self, name: list[str], position: list[float]) -> None:
        self.name, self.position = name, position


class JointStateCdr:
    """The stamp and the four positions of a sensor_msgs/JointState read from its CDR bytes, by
    :func:`joints_from_msg`'s rule, without building the message.

    A subscriber takes the message raw (rclpy's JointState conversion costs more than the rest of
    a joint state's path, 500 times a second). The names are read and checked when their bytes
    differ from those of the last accepted message; otherwise the order found then is used again,
    so a steady publisher costs a byte comparison, the stamp and the positions. ``velocity`` and
    ``effort`` are not read.

    Layout (XCDR1, aligned from the end of the 4-byte encapsulation header): header (stamp int32 +
    uint32, frame_id string), ``name`` (uint32 count, strings: uint32 length with the NUL, bytes),
    ``position`` (uint32 count, float64 values on an 8-byte boundary), ``velocity``, ``effort``.
    """

    __slots__ = ("_names", "_order", "_count")

    def __init__(self) -> None:
        self._names: bytes | None = None  # byte-order flag + name block (count, strings) of the last accepted message
        self._order = np.arange(len(names.JOINT_NAMES))  # its positions' indices of JOINT_NAMES
        self._count = 0  # its number of positions

    def read(self, data: bytes | bytearray | memoryview) -> tuple[int, np.ndarray | None, str]:
        """-> (stamp [ns], q (4,) [rad] in JOINT_NAMES order or None, why refused); JointStateCdrError
        when the bytes are not a JointState at all (no stamp to file a refusal under)."""
        buf = memoryview(data).cast("B")
        n = len(buf)
        if n < 16 or buf[0] != 0 or buf[1] not in (0, 1):
            raise JointStateCdrError("no CDR encapsulation header (expected 00 00 or 00 01)")
        e = "<" if buf[1] == 1 else ">"
        sec, nsec, flen = struct.unpack_from(e + "iII", buf, 4)
        at = 16 + flen
        at += -(at - 4) % 4
        names_start, known = at, self._names
        # the cached block starts with the byte-order flag it was read with
        same = known is not None and known[0] == buf[1] and buf[at:at + len(known) - 1] == known[1:]
        given: list[str] | None = None
        if same:
            at += len(known) - 1  # type: ignore[arg-type]
        else:
            given, at = _strings(buf, at, e)
        names_end = at
        at += -(at - 4) % 4
        if at + 4 > n:
            raise JointStateCdrError("truncated before the positions")
        (npos,) = struct.unpack_from(e + "I", buf, at)
        at += 4
        at += -(at - 4) % 8
        if npos > (n - at) // 8:
            raise JointStateCdrError(f"truncated positions ({npos} announced, {n - at} bytes left)")
        pos = np.frombuffer(buf, dtype=e + "f8", count=npos, offset=at)
        stamp = sec * 1_000_000_000 + nsec
        if same and npos == self._count:
            q = pos[self._order].astype(np.float64, copy=False)
            if np.isfinite(q).all():
                return stamp, q, ""
        if given is None:
            given = _strings(buf, names_start, e)[0]
        q, why = joints_from_msg(_Positions(given, pos.tolist()))
        if q is not None:
            self._names = bytes((buf[1],)) + bytes(buf[names_start:names_end])
            index = {name: k for k, name in enumerate(given)}  # joints_from_msg's: the last of a repeated name
            self._order = np.array([index[j] for j in names.JOINT_NAMES]) if given else np.arange(npos)
            self._count = npos
        return stamp, q, why


def _strings(buf: memoryview, at: int, e: str) -> tuple[list[str], int]:
    """A CDR sequence<string> at ``at`` -> (the strings, the offset after it)."""
    n = len(buf)
    if at + 4 > n:
        raise JointStateCdrError("truncated before the names")
    (count,) = struct.unpack_from(e + "I", buf, at)
    at += 4
    if count > (n - at) // 4:
        raise JointStateCdrError(f"truncated names ({count} announced)")
    out = []
    for _ in range(count):
        at += -(at - 4) % 4
        if at + 4 > n:
            raise JointStateCdrError("truncated name")
        (length,) = struct.unpack_from(e + "I", buf, at)
        at += 4
        if length > n - at:
            raise JointStateCdrError("truncated name")
        raw = bytes(buf[at:at + length])
        at += length
        out.append(raw[:-1].decode("utf-8", "replace") if length and raw[-1] == 0 else raw.decode("utf-8", "replace"))
    return out, at


def read_joint_state(reader: JointStateCdr, data: bytes) -> tuple[int, np.ndarray | None, str]:
    """A raw-taken joint state -> (stamp [ns], q or None, why refused): by ``reader``, or by rclpy
    when the bytes are not the CDR layout it reads (another publisher's encoding). Raises
    JointStateCdrError, naming why, when neither can read them."""
    try:
        return reader.read(data)
    except JointStateCdrError as exc:
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        try:
            msg = deserialize_message(data, JointState)
        except Exception:
            raise exc from None
        q, why = joints_from_msg(msg)
        return stamp_ns(msg.header.stamp), q, why
