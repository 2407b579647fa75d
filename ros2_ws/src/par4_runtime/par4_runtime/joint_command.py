"""The stamped joint-velocity command (no rclpy): sensor_msgs/JointState on
:data:`par4_description.names.SERVO_COMMANDS_STAMPED`, written by the servo, read by the
simulator or a robot driver.

JointState is the stamped message of common_interfaces that carries what a velocity command needs:
``header.stamp`` (here the stamp of the image the command answers: the age of the data it comes
from), ``name`` (the joints, so the order is in the message) and ``velocity`` [rad/s]; ``position``
and ``effort`` are empty. It is also what topic-based ros2_control hardware interfaces take as
their command topic. (trajectory_msgs/JointTrajectory's stamp means "start executing at", not
"computed from data of"; control_msgs/JointJog is not in common_interfaces.)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from par4_description import names

from .cdr import CdrWriter, StampedCdr, float64_block
from .joint_states import named_joint_values

__all__ = ["JointCommandCdr", "velocities_from_msg"]

_SENTINEL = (1.25, 2.25, 3.25, 4.25)


class JointCommandCdr:
    """CDR bytes of the stamped command: JointState, frame ``frame_id``, name = JOINT_NAMES,
    velocity = the four joint velocities, position and effort empty (the bytes rclpy's
    ``serialize_message`` writes; built once, the stamp and the velocities packed per publish)."""

    def __init__(self, frame_id: str = names.BASE_FRAME) -> None:
        w = CdrWriter()
        w.put("iI", 0, 0)
        w.string(frame_id)
        w.put("I", len(names.JOINT_NAMES))
        for n in names.JOINT_NAMES:
            w.string(n)
        w.put("I", 0)  # position: none
        w.put("I", len(_SENTINEL))
        w.put(f"{len(_SENTINEL)}d", *_SENTINEL)
        w.put("I", 0)  # effort: none
        raw = w.bytes()
        self._cdr = StampedCdr(raw, [(float64_block(raw, _SENTINEL), len(_SENTINEL))])

    def encode(self, stamp_ns: int, qdot: Sequence[float] | np.ndarray) -> bytes:
        """The command ``qdot`` (4,) [rad/s] stamped ``stamp_ns``."""
        return self._cdr.encode(stamp_ns, [float(v) for v in qdot])


def velocities_from_msg(msg: Any) -> tuple[np.ndarray | None, str]:
    """A JointState command (``name``, ``velocity``) -> (qdot (4,) [rad/s] in JOINT_NAMES order, "")
    or (None, why refused).

    Named: one velocity per name and every one of JOINT_NAMES present (reordered to that order,
    other joints ignored). Unnamed: exactly 4 velocities. A NaN or inf is refused here; the limits
    are the receiver's.
    """
    return named_joint_values(list(msg.name), list(msg.velocity), "velocity", "velocities")
