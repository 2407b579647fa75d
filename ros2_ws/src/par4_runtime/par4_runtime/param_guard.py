"""Run-time parameter guards shared by every node (rclpy duck-typed: no import here).

:func:`install_parameter_guard` adds an on-set-parameters callback that refuses, for any node:

- a parameter set to NOT_SET (rclpy would undeclare it, and every later set of it would fail);
- a change of a locked parameter: with ``lock_safety_parameters`` true, the node's safety
  parameters are read-only after start (refused with a reason naming the lock).

The node's own callback still validates the values (ranges, the robot file's hardware limits).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["LOCK_PARAMETER", "LOCK_DESCRIPTION", "unset_or_locked", "install_parameter_guard"]

LOCK_PARAMETER = "lock_safety_parameters"
LOCK_DESCRIPTION = ("make the safety parameters read-only after start (a SetParameters on them is "
                    "refused); read at start only")
_NOT_SET = 0  # rcl_interfaces/ParameterType PARAMETER_NOT_SET (rclpy Parameter.Type.NOT_SET)


def _type_value(p: Any) -> int:
    t = getattr(p, "type_", None)
    return int(getattr(t, "value", t if t is not None else -1))


def unset_or_locked(parameters: Iterable[Any], locked: Iterable[str] = ()) -> str | None:
    """Why this SetParameters must be refused (a NOT_SET value, a locked name), or None."""
    locked = set(locked)
    for p in parameters:
        if _type_value(p) == _NOT_SET:
            return f"{p.name}: cannot be unset (NOT_SET refused: the parameter stays declared)"
        if p.name in locked:
            return f"{p.name}: locked ({LOCK_PARAMETER} is true: safety parameters are read-only after start)"
    return None


def install_parameter_guard(node: Any, locked: Iterable[str] = ()) -> None:
    """Add the guard callback to an rclpy node (SetParametersResult built on call)."""
    from rcl_interfaces.msg import SetParametersResult

    names = tuple(locked)

    def guard(parameters) -> SetParametersResult:
        why = unset_or_locked(parameters, names)
        return SetParametersResult(successful=why is None, reason=why or "")

    node.add_on_set_parameters_callback(guard)
