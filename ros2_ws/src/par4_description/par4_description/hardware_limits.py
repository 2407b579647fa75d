"""What the robot can take: bounds of the nodes' safety parameters (the ``hardware_limits`` section
of the parameter file; no ROS).

A safety parameter of the servo or the simulator beyond its bound is refused, at start and at run
time (SetParameters): it cannot switch a safety off. The section is optional: a file without it
gets :data:`DEFAULTS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["HardwareLimits", "DEFAULTS", "bound_problem"]

# file key -> default (file units)
DEFAULTS: dict[str, float] = {
    "max_joint_velocity": 2.0,  # [rad/s] top speed of the motors
    "max_command_timeout": 0.5,  # [s] longest time the robot may act on one command or one frame
    "max_unit_tolerance": 1e-3,  # largest | |n| - 1 | of an edge normal accepted
    "max_closure_error": 0.1,  # [m] largest ball-joint mismatch accepted between edges and joints
}


@dataclass(frozen=True)
class HardwareLimits:
    """Bounds of the safety parameters, in file units.

    max_joint_velocity [rad/s]: servo ``max_joint_velocity``, sim ``velocity_limit``;
    max_command_timeout [s]: servo ``watchdog_timeout``, sim ``command_timeout`` and ``max_command_age``;
    max_unit_tolerance: servo ``unit_tolerance`` (and ``spaces_tolerance``);
    max_closure_error [m]: servo ``max_closure_error`` and ``goal_max_closure_error``.
    """

    max_joint_velocity: float = DEFAULTS["max_joint_velocity"]
    max_command_timeout: float = DEFAULTS["max_command_timeout"]
    max_unit_tolerance: float = DEFAULTS["max_unit_tolerance"]
    max_closure_error: float = DEFAULTS["max_closure_error"]

    def bound_of(self, node_parameter: str) -> tuple[str, float] | None:
        """(limit name, value) bounding a node parameter, None if it has no hardware bound."""
        key = _BOUNDED.get(node_parameter)
        return None if key is None else (key, getattr(self, key))


# node parameter -> the limit bounding it
_BOUNDED = {
    "max_joint_velocity": "max_joint_velocity",
    "velocity_limit": "max_joint_velocity",
    "watchdog_timeout": "max_command_timeout",
    "command_timeout": "max_command_timeout",
    "max_command_age": "max_command_timeout",
    "unit_tolerance": "max_unit_tolerance",
    "spaces_tolerance": "max_unit_tolerance",
    "max_closure_error": "max_closure_error",
    "goal_max_closure_error": "max_closure_error",
}


def bound_problem(limits: HardwareLimits, name: str, value: Any) -> str | None:
    """Why ``value`` of node parameter ``name`` is beyond the robot file's hardware limit, or None."""
    bound = limits.bound_of(name)
    if bound is None:
        return None
    key, limit = bound
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"must be a finite number <= hardware_limits.{key} = {limit:g}"
    if value > limit:
        return f"{value:g} is beyond hardware_limits.{key} = {limit:g} of the robot file"
    return None
