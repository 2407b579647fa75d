"""Par4 geometry in the base frame F_b: arms, nacelle, leg ends, IGM and FGM.

Conventions (model.md "Frames and nominal geometry", seed Sec. II and Figs. 2-4):
q is ndarray(4) [rad]; a pose X is ndarray(4) (x, y, z, theta) of C4 in F_b [m, rad].
Per-leg arrays have leading dimension 4 (leg i is index i-1); per-edge/per-leg-end arrays are
(4, 2, ...) with the second index j-1 (A_i1 is ``A[:, 0]``, A_i2 is ``A[:, 1]``).
Everything here is in F_b; the camera frame enters in :mod:`par4_description.camera`.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ._arrays import as_array

if TYPE_CHECKING:
    from .params import Par4Params, RobotParams

__all__ = [
    "UnreachablePoseError",
    "FGMNotConvergedError",
    "motor_points",
    "motor_axes",
    "arm_frames",
    "arm_ends",
    "nacelle_frame",
    "ball_joint_centres",
    "leg_ends",
    "leg_directions",
    "igm",
    "fgm",
    "fgm_residual",
    "wrap_angle",
    "in_workspace",
    "leg_axis_distances",
    "random_poses",
]


class UnreachablePoseError(ValueError):
    """The IGM has no real solution for a leg. ``leg`` is 1..4."""

    def __init__(self, leg: int, message: str) -> None:
        self.leg = leg
        super().__init__(f"leg {leg}: {message}")


class FGMNotConvergedError(RuntimeError):
    """Newton's FGM iteration failed; ``iterations`` and ``residual`` [m] say how far it got."""

    def __init__(self, message: str, iterations: int, residual: float) -> None:
        self.iterations = iterations
        self.residual = residual
        super().__init__(f"FGM did not converge: {message} (after {iterations} iterations, residual {residual:.3e} m)")


_EZ = np.array([0.0, 0.0, 1.0])


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def motor_points(robot: RobotParams) -> np.ndarray:
    """Motor points P_i in F_b (symmetric: Rb (cos alpha_i, sin alpha_i, 0)): -> (4, 3) [m]."""
    return robot.P.copy()


def motor_axes(robot: RobotParams) -> np.ndarray:
    """Motor axes z_pi = (-sin alpha_i, cos alpha_i, 0) in F_b (seed Sec. II): -> (4, 3)."""
    return robot.z_p.copy()


_MINUS_EZ = np.array([0.0, 0.0, -1.0])


def _arm_xy(robot: RobotParams, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x_pi and y_pi (4, 3) for a checked q (4,)."""
    cq, sq = np.cos(q)[:, None], np.sin(q)[:, None]
    rad = robot.radial
    return cq * rad + sq * _MINUS_EZ, cq * _MINUS_EZ - sq * rad


def arm_frames(robot: RobotParams, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arm frames F_pi in F_b (seed Sec. II): q (4,) -> (x_p, y_p, z_p), each (4, 3).

    x_pi = (cos q cos a, cos q sin a, -sin q), z_pi = (-sin a, cos a, 0),
    y_pi = z_pi x x_pi = d x_pi / d q_i = (-sin q cos a, -sin q sin a, -cos q).
    """
    x_p, y_p = _arm_xy(robot, as_array(q, (4,), "q"))
    return x_p, y_p, robot.z_p.copy()


def arm_ends(robot: RobotParams, q: np.ndarray) -> np.ndarray:
    """Arm ends A_i = P_i + l_i x_pi in F_b (seed eq. 5): q (4,) -> (4, 3) [m]."""
    x_p, _ = _arm_xy(robot, as_array(q, (4,), "q"))
    return robot.P + robot.arm_lengths[:, None] * x_p


def nacelle_frame(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nacelle frame in F_b: X (4,) -> (x_e, y_e, z_e), each (3,).

    y_e = (-sin th, cos th, 0), x_e = y_e x z_e = (cos th, sin th, 0), z_e = z_b.
    """
    X = as_array(X, (4,), "X")
    c, s = np.cos(X[3]), np.sin(X[3])
    return np.array([c, s, 0.0]), np.array([-s, c, 0.0]), _EZ.copy()


def ball_joint_centres(robot: RobotParams, X: np.ndarray) -> np.ndarray:
    """Fictive-leg ball-joint centres B_i in F_b: X (4,) -> (4, 3) [m].

    B_i = C4 + eps_i h y_e + b_i, i.e. B_i = C1 + b_i for legs 1, 2 and C4 + b_i for 3, 4
    (model.md; seed eq. 8 and Fig. 4).
    """
    X = as_array(X, (4,), "X")
    y_e = np.array([-np.sin(X[3]), np.cos(X[3]), 0.0])
    return X[:3] + robot.b + robot.eps_h[:, None] * y_e


def leg_ends(robot: RobotParams, q: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ends of the two legs of each forearm in F_b: -> (A_ij, B_ij), each (4, 2, 3) [m].

    A_i1 = A_i - (H_i/2) z_pi, A_i2 = A_i + (H_i/2) z_pi, same for B_ij around B_i (model.md).
    q and X are not checked for consistency: with q = igm(X), |B_ij - A_ij| = L_i.
    """
    half = (0.5 * robot.parallelogram_widths)[:, None] * robot.z_p  # (4, 3)
    off = np.stack((-half, half), axis=1)  # (4, 2, 3)
    A = arm_ends(robot, q)[:, None, :] + off
    B = ball_joint_centres(robot, X)[:, None, :] + off
    return A, B


def leg_directions(robot: RobotParams, q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Unit leg directions u_i = (B_i - A_i) / |B_i - A_i| in F_b (seed eq. 6): -> (4, 3)."""
    d = ball_joint_centres(robot, X) - arm_ends(robot, q)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def igm(robot: RobotParams, X: np.ndarray) -> np.ndarray:
    """Inverse geometric model: X (4,) -> q (4,) [rad], branch of model.md.

    With D = B_i - P_i, r = D.(cos a_i, sin a_i, 0), v = D_z, k = (D.D + l_i^2 - L_i^2) / (2 l_i),
    rho = hypot(r, v), phi = atan2(v, r): |A_i - B_i| = L_i reads r cos q - v sin q = k, and
    q_i = -phi - acos(k / rho) (arm elbows out, q ~ 40 deg at the start pose), wrapped to [-pi, pi).
    Raises UnreachablePoseError naming the leg when |k / rho| > 1 (forearm too short or too long).
    """
    X = as_array(X, (4,), "X")
    if not np.isfinite(X).all():
        raise ValueError(f"X: not finite: {X}")
    arm, fore = robot.arm_lengths, robot.forearm_lengths
    D = ball_joint_centres(robot, X) - robot.P
    r = (D * robot.radial).sum(axis=1)
    v = D[:, 2]
    k = ((D * D).sum(axis=1) + arm * arm - fore * fore) / (2.0 * arm)
    rho = np.hypot(r, v)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = k / rho
    bad = ~(np.abs(ratio) <= 1.0)
    if bad.any():
        i = int(np.argmax(bad))
        dist = float(np.linalg.norm(D[i]))
        why = "too close to" if ratio[i] < -1.0 else "too far from"  # the arm circle is out of the forearm sphere
        raise UnreachablePoseError(
            i + 1,
            f"pose {X.tolist()} unreachable: ball joint B_{i + 1} is {why} the motor "
            f"(|P B| = {dist:.4f} m, |k/rho| = {abs(float(ratio[i])):.4f} > 1)",
        )
    return wrap_angle(-np.arctan2(v, r) - np.arccos(ratio))


def fgm_residual(robot: RobotParams, q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Closure residual f_i = (|B_i - A_i|^2 - L_i^2) / (2 L_i) [m] (seed eq. 6): -> (4,)."""
    d = ball_joint_centres(robot, X) - arm_ends(robot, q)
    fore = robot.forearm_lengths
    return ((d * d).sum(axis=1) - fore * fore) / (2.0 * fore)


def fgm(
    robot: RobotParams,
    q: np.ndarray,
    X0: np.ndarray,
    tol: float = 1e-12,
    max_iter: int = 50,
    check_branch: bool = True,
) -> np.ndarray:
    """Forward geometric model by Newton's method: q (4,), guess X0 (4,) -> X (4,).

    Solves f(X) = 0 (:func:`fgm_residual`) with the geometry Jacobian
    df_i/dX = (B_i - A_i)^T G_i / L_i, G_i = [I3 | -eps_i h x_e] (the numerator of D_inv, seed
    eq. 13). Stops when max |f| < tol [m]. Raises FGMNotConvergedError on a singular Jacobian,
    a non-finite or growing residual (divergence), too many iterations, or, with
    ``check_branch``, a solution in another mode, never returned silently: |theta| >= 90 deg
    (nacelle assembly mode with y_e . y_b <= 0, which the same q and IGM branch also admit), or a
    pose whose IGM (chosen branch) does not give back q (working mode).
    """
    q = as_array(q, (4,), "q")
    X = as_array(X0, (4,), "X0")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(X))):
        raise ValueError("fgm: q and X0 must be finite")
    # Scalar arithmetic: 4 legs are too few for numpy's per-call cost; only the 4x4 inverse uses it.
    k = _fgm_constants(robot)
    inv_fore = [1.0 / f for f in k.fore]
    half_inv = [0.5 * v for v in inv_fore]
    fore2 = [f * f for f in k.fore]
    q_l = q.tolist()
    # base_i = b_i - A_i (arm ends, seed eq. 5), so that B_i - A_i = (x, y, z) + eps_i h y_e + base_i
    base = []
    for i in range(4):
        cq, sq = math.cos(q_l[i]), math.sin(q_l[i])
        bx, by, bz = k.b_minus_P[i]
        rx, ry, rz = k.radial[i]
        arm = k.arm[i]
        base.append((bx - arm * cq * rx, by - arm * cq * ry, bz - arm * cq * rz + arm * sq))
    eh = k.eps_h
    x, y, z, th = X.tolist()
    J = np.empty((4, 4))
    best = math.inf
    growing = 0
    res = math.inf
    for it in range(max_iter + 1):
        c, s = math.cos(th), math.sin(th)
        f = [0.0] * 4
        rows = [None] * 4
        for i in range(4):
            bx, by, bz = base[i]
            dx = x + bx - eh[i] * s
            dy = y + by + eh[i] * c
            dz = z + bz
            f[i] = (dx * dx + dy * dy + dz * dz - fore2[i]) * half_inv[i]
            g = inv_fore[i]
            rows[i] = (dx * g, dy * g, dz * g, -eh[i] * (dx * c + dy * s) * g)
        res = max(abs(v) for v in f)
        if not all(math.isfinite(v) for v in f):
            res = math.nan if any(math.isnan(v) for v in f) else math.inf
            raise FGMNotConvergedError("residual is not finite", it, res)
        if res < tol:
            break
        if it == max_iter:
            raise FGMNotConvergedError("too many iterations", it, res)
        if res < best:
            best, growing = res, 0
        else:
            growing += 1
            if growing >= 5:
                raise FGMNotConvergedError("diverging (residual grew 5 times in a row)", it, res)
        J[:] = rows
        step, cond = _newton_step(J, f)
        if step is None:
            raise FGMNotConvergedError(f"singular Jacobian (cond {cond:.2e})", it, res)
        x, y, z, th = x - step[0], y - step[1], z - step[2], th - step[3]
        if x * x + y * y + z * z > k.reach2:
            raise FGMNotConvergedError("diverging (pose left the reachable region)", it + 1, res)
    th = (th + math.pi) % (2.0 * math.pi) - math.pi  # wrap_angle
    X = np.array((x, y, z, th))
    if check_branch:
        if not abs(th) < 0.5 * np.pi:
            raise FGMNotConvergedError(
                f"converged to another assembly mode of the nacelle X = {X.tolist()} (|theta| >= 90 deg: "
                "the C1 part would pass through the C4 part)",
                it,
                res,
            )
        dq = _igm_mismatch(k, x, y, z, th, q_l)
        if dq is None:
            try:  # cannot happen for an exact solution; the IGM says which leg, be explicit
                q_back = igm(robot, X)
            except UnreachablePoseError as exc:
                raise FGMNotConvergedError(f"solution fails the IGM ({exc})", it, res) from None
            dq = float(np.max(np.abs(wrap_angle(q_back - q))))
        if dq > 1e-6:
            raise FGMNotConvergedError(
                f"converged to another assembly/working mode X = {X.tolist()} (IGM gives q off by {dq:.3g} rad)",
                it,
                res,
            )
    return X


class _FGMConstants(NamedTuple):
    """Per-robot constants of :func:`fgm` as Python floats."""

    fore: tuple  # 4 floats: L_i
    arm: tuple  # 4 floats: l_i
    b_minus_P: tuple  # 4 x (3 floats): b_i - P_i
    radial: tuple  # 4 x (3 floats)
    eps_h: tuple  # 4 floats
    reach2: float  # squared radius beyond which the iteration is diverging [m^2]


@functools.lru_cache(maxsize=16)
def _fgm_constants(robot: RobotParams) -> _FGMConstants:
    reach = float(np.max(np.linalg.norm(robot.P, axis=1) + robot.arm_lengths + robot.forearm_lengths))
    return _FGMConstants(
        fore=tuple(robot.forearm_lengths.tolist()),
        arm=tuple(robot.arm_lengths.tolist()),
        b_minus_P=tuple(map(tuple, (robot.b - robot.P).tolist())),
        radial=tuple(map(tuple, robot.radial.tolist())),
        eps_h=tuple(robot.eps_h.tolist()),
        reach2=(10.0 * reach) ** 2,
    )


def _newton_step(J: np.ndarray, f: list) -> tuple[list | None, float]:
    """(J^-1 f, cond) or (None, cond) when cond(J) >= 1e12 (2-norm, as np.linalg.cond; NaN: not computed).

    The inverse gives the Frobenius condition number, an upper bound of the 2-norm one: the SVD is
    computed only when that bound is not already below the limit.
    """
    try:
        J_inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        J_inv = None
    if J_inv is not None:
        Ji = J_inv.tolist()
        fro = sum(v * v for row in Ji for v in row) * float((J * J).sum())
        if fro < 1e24:
            return [r[0] * f[0] + r[1] * f[1] + r[2] * f[2] + r[3] * f[3] for r in Ji], math.nan
    cond = float(np.linalg.cond(J))
    if not cond < 1e12:
        return None, cond
    return (np.linalg.solve(J, np.asarray(f)) if J_inv is None else J_inv @ np.asarray(f)).tolist(), cond


def _igm_mismatch(k: _FGMConstants, x: float, y: float, z: float, th: float, q: list) -> float | None:
    """max_i |wrap(igm(X)_i - q_i)| for X = (x, y, z, th), as :func:`igm`; None when a leg is unreachable."""
    c, s = math.cos(th), math.sin(th)
    two_pi = 2.0 * math.pi
    worst = 0.0
    for i in range(4):
        arm, fore = k.arm[i], k.fore[i]
        k0 = arm * arm - fore * fore
        bx, by, bz = k.b_minus_P[i]
        rx, ry, _ = k.radial[i]
        dx = x + bx - k.eps_h[i] * s
        dy = y + by + k.eps_h[i] * c
        dz = z + bz
        r = dx * rx + dy * ry
        ratio = ((dx * dx + dy * dy + dz * dz + k0) / (2.0 * arm)) / math.hypot(r, dz)
        if not abs(ratio) <= 1.0:
            return None
        dq = abs((-math.atan2(dz, r) - math.acos(ratio) - q[i] + math.pi) % two_pi - math.pi)
        worst = max(worst, dq)
    return worst


def in_workspace(params: Par4Params, X: np.ndarray) -> bool:
    """True if X (4,) is inside the workspace box of the parameters (bounds included)."""
    X = as_array(X, (4,), "X")
    ws = params.workspace
    return bool(np.all(X >= ws.lower) and np.all(X <= ws.upper))


def leg_axis_distances(params: Par4Params, X: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """Distances n_i = |O_c A_i1 x u_i| of the observed leg axes to the camera centre [m]: -> (4,).

    The edges exist only for n_i > R and degrade as n_i -> R (sin(phi) = R / n, model.md "Edges").
    q None: q = igm(X).
    """
    robot = params.robot
    q = igm(robot, X) if q is None else q
    A, B = leg_ends(robot, q, X)
    u = B[:, 0] - A[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.linalg.norm(np.cross(A[:, 0] - params.camera.btc, u), axis=1)


def random_poses(params: Par4Params, n: int, rng: np.random.Generator, min_axis_distance: float = 0.0) -> np.ndarray:
    """n poses drawn uniformly in the workspace box: -> (n, 4).

    min_axis_distance [m] > 0 redraws the poses where a leg axis passes closer than that to the
    camera centre (:func:`leg_axis_distances`): the nominal box holds a thin set of poses where the
    axis of leg 1 or 2 goes through the camera centre and the edges degenerate. 0 (default): plain
    uniform sampling.
    """
    ws = params.workspace
    out = rng.uniform(ws.lower, ws.upper, size=(int(n), 4))
    if min_axis_distance > 0.0:
        for k in range(len(out)):
            for _ in range(1000):
                if leg_axis_distances(params, out[k]).min() >= min_axis_distance:
                    break
                out[k] = rng.uniform(ws.lower, ws.upper)
            else:
                raise ValueError(f"random_poses: no pose found with leg axes >= {min_axis_distance} m from the camera")
    return out
