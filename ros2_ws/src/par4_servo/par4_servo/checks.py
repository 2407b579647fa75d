"""Safety checks of the servo's inputs against the robot (no ROS): edges against the joints, the
age of the edges, goals against the workspace and the joint limits.

Edges against the joints (model.md "Edges of a leg"): the axis of leg i passes through A_i1(q),
known from the joints alone (seed eq. 5), and each edge plane is tangent to the leg's cylinder with
the interior on its negative side: ``A_i1 . n^j = -R`` (camera frame). A normal that passes every
other check (unit, the two spaces agreeing, the chains closing: negating all 8 keeps all of those)
but lies on the wrong side of its leg gives ``A . n = +R``.

The test is made on what the model's errors hardly move. With an error dA on A_i1 (a world unlike
the model: a few mm of geometry, a degree of camera rotation, 40 mm at 2.3 m),
``dA . n^j`` can reach |dA| for each edge, but the mean of the two edges of a leg,
``m_i = (A . n^1 + A . n^2) / 2``, moves by ``dA . (n^1 + n^2) / 2 = -sin(phi) dA . (u x n_hat)``,
at most (R / n) |dA| with n ~ 2.3 m (R / n ~ 0.004). So a leg with both edges passes when
``|m_i + R| <= R / 2``: all signs flipped give m_i = +R, one flipped gives 0, both refused with a
margin of R / 2 that an error of A up to n / 2 (a metre) cannot use up. A lone valid edge (its twin
lost) has no such partner: it passes when ``|A . n + R| <= R`` (on the interior side, within the
cylinder's diameter), which errors of A below R keep.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from par4_description.geometry import UnreachablePoseError, arm_ends, igm, in_workspace
from par4_description.hardware_limits import bound_problem
from par4_description.params import Par4Params, ParamError

__all__ = ["axis_points_camera", "edges_off_side", "off_side_pairs", "edges_age", "goal_pose_problem",
           "goal_joints_problem", "EDGE_CLOCKS", "SAFETY_BOUNDED", "check_hardware_bounds"]

EDGE_CLOCKS = ("joints", "ros")
# servo parameters bounded by the robot file's hardware_limits (par4_description.hardware_limits)
SAFETY_BOUNDED = ("max_joint_velocity", "watchdog_timeout", "unit_tolerance", "spaces_tolerance", "max_closure_error")


def axis_points_camera(params: Par4Params, q: np.ndarray) -> np.ndarray:
    """A_i1 = A_i - (H/2) z_pi in the camera frame from the joints only (seed eq. 5): q (4,) -> (4, 3) [m]."""
    robot, cam = params.robot, params.camera
    A_b = arm_ends(robot, q) - 0.5 * robot.parallelogram_width * robot.z_p
    return A_b @ cam.cRb.T + cam.ctb


def edges_off_side(A_c: np.ndarray, n_c: np.ndarray, valid: np.ndarray, R: float) -> np.ndarray:
    """Edges marked valid that are not on their leg's cylinder the right way round: (4, 2) bool.

    A_c (4, 3) axis points A_i1 in F_c; n_c (4, 2, 3) camera normals; valid (4, 2); R the leg radius
    [m]. See the module docstring for the relation (A . n = -R) and the tolerances (R / 2 on the
    mean of a leg's two edges, R on a lone edge). A NaN makes the edge bad.
    """
    return np.array(off_side_pairs(A_c, n_c, valid.tolist(), R), dtype=bool)


def off_side_pairs(A_c: np.ndarray, n_c: np.ndarray, valid: list, R: float) -> list[tuple[bool, bool]]:
    """:func:`edges_off_side` as a list of 4 (edge 1, edge 2) pairs of bools, from ``valid`` as a list
    (``valid.tolist()``): the form the control step tests without further numpy calls."""
    d = ((n_c @ A_c[:, :, None])[..., 0] + R).tolist()  # (4, 2): A . n^j + R, 0 on the model
    bad = []
    for (d1, d2), (v1, v2) in zip(d, valid, strict=True):  # four legs: a loop over floats
        if v1 and v2:
            off = not abs(0.5 * (d1 + d2)) <= 0.5 * R
            bad.append((off, off))
        else:
            bad.append((v1 and not abs(d1) <= R, v2 and not abs(d2) <= R))
    return bad


def edges_age(t_edges_ns: int, now_ns: int | None) -> float:
    """Age [s] of edges stamped ``t_edges_ns`` at the clock reading ``now_ns`` (None: unknown, 0).

    Negative when the edges are stamped after now (the caller's pairing with joint states refuses
    those that are far ahead).
    """
    return 0.0 if now_ns is None else (now_ns - t_edges_ns) * 1e-9


def goal_joints_problem(params: Par4Params, q: np.ndarray) -> str | None:
    """Why the joints q (4,) [rad] cannot be a goal (outside joint_limits_deg), or None."""
    lo, hi = (float(v) for v in params.joint_limits)
    bad = [i for i, v in enumerate(q.tolist()) if not lo <= v <= hi]
    if not bad:
        return None
    where = ", ".join(f"q{i + 1} = {math.degrees(q[i]):.2f} deg" for i in bad)
    return f"{where} outside the joint limits [{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg"


def goal_pose_problem(params: Par4Params, X: np.ndarray) -> str | None:
    """Why the pose X = (x, y, z [m], theta [rad]) cannot be a goal, or None: outside the workspace
    box of the parameter file, unreachable, or joints outside the joint limits."""
    X = np.asarray(X, dtype=float)
    if X.shape != (4,) or not np.isfinite(X).all():
        return f"pose must be 4 finite numbers, got {X.tolist()}"
    if not in_workspace(params, X):
        ws = params.workspace
        names = ("x", "y", "z", "theta")
        lo, hi, val = ws.lower.copy(), ws.upper.copy(), X.copy()
        lo[3], hi[3], val[3] = (math.degrees(v) for v in (lo[3], hi[3], val[3]))
        out = [f"{n} = {v:g} not in [{a:g}, {b:g}]{' deg' if n == 'theta' else ' m'}"
               for n, v, a, b in zip(names, val, lo, hi, strict=True) if not a <= v <= b]
        return "outside the workspace: " + ", ".join(out)
    try:
        q = igm(params.robot, X)
    except (UnreachablePoseError, ValueError) as exc:
        return f"unreachable ({exc})"
    return goal_joints_problem(params, q)


def check_hardware_bounds(values: Mapping[str, Any], params: Par4Params) -> None:
    """Raise ParamError for a servo safety parameter beyond the robot file's hardware_limits."""
    for name in SAFETY_BOUNDED:
        why = bound_problem(params.hardware_limits, name, values[name])
        if why is not None:
            raise ParamError(name, why)
