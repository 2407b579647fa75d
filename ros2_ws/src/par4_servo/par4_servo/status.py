"""Servo states and reasons (moveit_servo style): an enum with explicit values and a text for each.

``ServoState`` mirrors the ``STATE_*`` constants of ``par4_interfaces/ServoStatus`` (checked by a
test). ``Reason`` says why a cycle is not a plain "servoing" cycle; several reasons may hold at
once (e.g. an edge dropped out *and* the velocity was saturated), the status joins their texts.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import IntEnum

__all__ = ["ServoState", "Reason", "REASON_TEXT", "reason_text"]


class ServoState(IntEnum):
    """The ServoStatus ``STATE_*`` values."""

    IDLE = 0  # no goal yet, or waiting for the first edges and joint states
    SERVOING = 1  # V = -lambda N+ e is being commanded
    CONVERGED = 2  # ||e|| below the threshold: zero velocity, holding
    HOLDING = 3  # zero velocity for a recoverable cause (stale input, lost edges, singularity, a stall)
    FAULT = 4  # zero velocity until the user acts (invalid goal)
    SETTLED = 5  # ||e|| stopped falling at the floor the image noise explains (the law keeps running)
    STALLED = 6  # ||e|| stopped falling above that floor (the law keeps running until stall_hold_time, then HOLDING)


class Reason(IntEnum):
    """Why the servo is in its state this cycle (explicit values: they are logged and compared)."""

    NONE = 0
    NO_GOAL = 1
    NO_JOINT_STATE = 2
    STALE_EDGES = 3
    STALE_JOINTS = 4
    MALFORMED_EDGES = 5
    MALFORMED_JOINTS = 6
    NON_FINITE_INPUT = 7
    NON_UNIT_NORMAL = 8
    SPACES_DISAGREE = 9
    INCONSISTENT_EDGES = 10
    # safety checks against the robot (par4_servo.checks): values from 30
    EDGES_OFF_SIDE = 30
    EDGES_DROPPED = 11
    RANK_DEFICIENT = 12
    NACELLE_UNMEASURED = 13
    DECELERATE_FOR_SINGULARITY = 14
    HALT_FOR_SINGULARITY = 15
    VELOCITY_SATURATED = 16
    DECELERATE_FOR_JOINT_BOUND = 17
    HALT_FOR_JOINT_BOUND = 18
    CONVERGED = 19
    INVALID_GOAL = 20
    MODEL_ERROR = 21
    SETTLED = 22
    STALLED = 23


REASON_TEXT: dict[Reason, str] = {
    Reason.NONE: "",
    Reason.NO_GOAL: "no goal (set goal_pose, publish servo/goal_edges or servo/goal_pose, or call ~/capture_goal)",
    Reason.NO_JOINT_STATE: "no joint state at or before the edges' stamp",
    Reason.STALE_EDGES: "leg edges stale (none received within watchdog_timeout, or older than it by their stamp)",
    Reason.STALE_JOINTS: "joint states stale (none received within watchdog_timeout, or too old for the edges)",
    Reason.MALFORMED_EDGES: "edges message malformed (need 8 edges, leg-major, legs 1..4, edges 1..2)",
    Reason.MALFORMED_JOINTS: "joint state malformed (needs positions of q1..q4)",
    Reason.NON_FINITE_INPUT: "NaN or infinite value in the edges or the joint positions",
    Reason.NON_UNIT_NORMAL: "an edge normal marked valid is not a unit vector",
    Reason.SPACES_DISAGREE: "normal_camera and normal_pixel of an edge are not the same line (c_n = K^T p_n)",
    Reason.INCONSISTENT_EDGES: "leg directions from the edges are inconsistent with the joints (closure error)",
    Reason.EDGES_OFF_SIDE: "edge on the wrong side of its leg (A_i1 . n != -R from the joints): not used",
    Reason.EDGES_DROPPED: "some edges invalid or lost: they dropped out of N",
    Reason.RANK_DEFICIENT: "too few valid edges: N has rank < 4",
    Reason.NACELLE_UNMEASURED: "leg 1 or leg 4 not measured: x_e (seed eqs. 19-22) needs both",
    Reason.DECELERATE_FOR_SINGULARITY: "approaching a singularity (cond(N) or |y_p.u|): slowing down",
    Reason.HALT_FOR_SINGULARITY: "at a singularity (cond(N) or |y_p.u|): halted",
    Reason.VELOCITY_SATURATED: "joint velocity saturated (all four scaled, direction kept)",
    Reason.DECELERATE_FOR_JOINT_BOUND: "approaching a joint limit: command scaled down",
    Reason.HALT_FOR_JOINT_BOUND: "at a joint limit, command would pass it: halted",
    Reason.CONVERGED: "||e|| below convergence_threshold",
    Reason.INVALID_GOAL: "goal invalid",
    Reason.MODEL_ERROR: "the model could not be evaluated at the measured configuration",
    Reason.SETTLED: "||e|| stopped falling at the floor the image noise explains",
    Reason.STALLED: "||e|| stopped falling above the floor the image noise explains",
}


def reason_text(reasons: Iterable[Reason], detail: str = "") -> str:
    """Join the texts of ``reasons`` with '; ', then ``detail`` (e.g. 'leg 3: ...') after ': '."""
    text = "; ".join(REASON_TEXT[r] for r in reasons if r != Reason.NONE)
    if detail:
        text = f"{text}: {detail}" if text else detail
    return text
