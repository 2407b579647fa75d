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

Leg directions against the joints (the closure, seed eq. 6): the servo refuses a cycle whose
measured directions leave a ball joint more than ``max_closure_error`` from where the chain closes
(:func:`par4_description.measured.measured_legs`). A direction from two nearly parallel edge planes
is noisy (0.1 px on one edge of a leg 1.6 m away: about 14 mm at the ball joint), so beyond that
limit a leg passes when its closure is also within ``closure_sigmas`` times the spread its edges'
fits explain (:func:`closure_spread`, the statistic of :func:`par4_description.fit_noise.closure_sigma`
the vision's leg check uses too), and never beyond twice the limit nor the robot file's
``hardware_limits.max_closure_error`` (:func:`closure_problem`). Legs 1 and 4 give the nacelle
(seed eqs. 19-22): one of them refused refuses the cycle. Leg 2 or 3 refused is dropped instead
(the controller then gives it the direction its ball joint implies, as for a lost leg), so that
a leg the law can do without does not stop the servo; the cycle is refused when the chains still
do not close without it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from par4_description import fit_noise
from par4_description.geometry import UnreachablePoseError, arm_ends, igm, in_workspace
from par4_description.hardware_limits import bound_problem
from par4_description.measured import ArmTerms, closure_vectors
from par4_description.params import Par4Params, ParamError

__all__ = ["axis_points_camera", "edges_off_side", "off_side_pairs", "closure_spread", "closure_problem",
           "edges_age", "goal_pose_problem", "goal_joints_problem", "EDGE_CLOCKS", "SAFETY_BOUNDED",
           "check_hardware_bounds"]

EDGE_CLOCKS = ("joints", "ros")
# servo parameters bounded by the robot file's hardware_limits (par4_description.hardware_limits)
SAFETY_BOUNDED = ("max_joint_velocity", "watchdog_timeout", "unit_tolerance", "spaces_tolerance", "max_closure_error",
                  "goal_max_closure_error")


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


def closure_spread(params: Par4Params, arms: ArmTerms, u_c: np.ndarray, n_c: np.ndarray, n_p: np.ndarray,
                   measured: np.ndarray, residual: np.ndarray, num_samples: np.ndarray,
                   span: float) -> tuple[np.ndarray, np.ndarray]:
    """Each chain's closure and the part of it the edges' fits explain: -> (closure (4,), sigma (4,)) [m].

    arms at the joints; u_c (4, 3) the leg directions (measured, or implied for a leg not
    ``measured``); n_c, n_p (4, 2, 3) the edge normals; measured (4,) bool legs with both edges;
    residual (4, 2) RMS fit residual [px], num_samples (4, 2) samples kept; span: the fraction of
    a leg's image (between the projections of A_i1 and A_i1 + L_i u_i) the vision spreads an
    edge's samples over. The closure of leg 2 or 3 moves with the edges of legs 1 and 4 too (they
    give the nacelle it is measured against): sigma counts every measured edge it depends on.
    A leg partly outside the image or occluded has samples over less than that span: its spread is
    then underestimated (the check errs towards refusing). sigma is inf when the legs' ends are not
    in front of the camera or an edge's residual is unknown.
    """
    closure = np.sqrt((closure_vectors(params, arms, n_c, measured) ** 2).sum(axis=-1))
    K = params.camera.K
    ends = np.stack((arms.A_c, arms.A_c + params.robot.forearm_lengths[:, None] * u_c), axis=1)  # (4, 2, 3)
    if not (ends[..., 2] > 0.0).all():
        return closure, np.full(4, np.inf)
    pix = ends @ K.T
    pix = pix[..., :2] / pix[..., 2:3]  # (4, 2 ends, 2) [px]
    length = span * np.sqrt(((pix[:, 1] - pix[:, 0]) ** 2).sum(axis=-1))  # (4,)
    centre = np.repeat(pix.mean(axis=1)[:, None], 2, axis=1)  # (4, 2 edges, 2)
    used = np.repeat(np.asarray(measured, dtype=bool)[:, None], 2, axis=1)
    sigma = fit_noise.closure_sigma(lambda c: closure_vectors(params, arms, c, measured), n_p, centre,
                                    np.repeat(length[:, None], 2, axis=1), residual, num_samples, K, used)
    return closure, sigma


def closure_problem(closure: np.ndarray, sigma: np.ndarray | None, max_closure: float, sigmas: float,
                    ceiling: float = math.inf) -> tuple[list[int], str | None]:
    """The chains whose leg directions disagree with the joints and why, or ([], None) (module
    docstring): closure (4,) [m] per chain, sigma (4,) [m] its spread from the fits (None: unknown,
    the fixed limit alone), max_closure [m], sigmas: how many spreads a closure beyond max_closure
    may be (0: none); ceiling [m]: no allowance beyond it (the robot file's
    hardware_limits.max_closure_error). -> (the legs refused, 0-based; the worst one's text). A NaN
    closure is refused."""
    cap = max(max_closure, min(2.0 * max_closure, ceiling))
    known = np.zeros(4, dtype=bool) if sigma is None or sigmas <= 0.0 else np.isfinite(sigma)
    with np.errstate(invalid="ignore"):
        allowed = np.where(known, np.maximum(max_closure, np.minimum(sigmas * np.where(known, sigma, 0.0), cap)),
                           max_closure)
    bad = [i for i in range(4) if not closure[i] <= allowed[i]]  # NaN refused too
    if not bad:
        return [], None
    i = max(bad, key=lambda k: closure[k] if closure[k] == closure[k] else math.inf)
    text = f"leg {i + 1}: {closure[i] * 1e3:.1f} mm > {max_closure * 1e3:.1f} mm"
    if not known[i]:
        return bad, text
    if not sigmas * sigma[i] < cap:
        return bad, f"{text} and > {cap * 1e3:.1f} mm (the noise allowance's cap)"
    return bad, f"{text} and > {sigmas:g} x {sigma[i] * 1e3:.1f} mm the edges' fits explain"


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
