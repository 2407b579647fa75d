"""The control core: leg edges and joints -> joint velocities (seed eqs. 43-48, model.md "Control").

    e_ij = s_ij x s*_ij                          (eq. 43, geodesic error, 3 per edge)
    N_ij = -[s*_ij]x L_ij                        (eq. 46; L = cL (eq. 42) or pL (eq. 31))
    V = -lambda N+ e                             (eq. 47, N (3m, 4) stacked over the m edges used)
    qdot = D_inv V                               (eqs. 14, 48)

s is the edge normal in the feature space (``camera``: c_n, ``pixel``: p_n). L is evaluated at the
current features, at the desired ones, or as their mean (ViSP's CURRENT / DESIRED / MEAN). The leg
geometry in L and D_inv comes from the measured edges and joints only (seed eqs. 19-22): the forward
geometric model is never called. No ROS here: :mod:`par4_servo.servo_node` converts messages.

Safety (moveit_servo style, :mod:`par4_servo.safety`): inputs refused (NaN, shapes, non-unit or
inconsistent normals, edges inconsistent with the joints), edges marked invalid dropped from N while
N keeps rank 4, slow-down then halt near singularities (cond(N), |y_p . u|), joint-velocity
saturation keeping the direction, joint limits never passed. Every refusal commands zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from par4_description.interaction import (
    D_inv,
    edge_error,
    edge_interaction_camera_dinv,
    edge_interaction_pixel_dinv,
    error_matrix_N,
    skew,
)
from par4_description.params import Par4Params

from .checks import axis_points_camera, edges_off_side
from .config import ServoConfig
from .features import (
    EdgeInput,
    FastConstants,
    check_edges,
    check_edges_all,
    check_joints,
    interaction_matrices,
    leg_geometry,
    leg_geometry_all,
)
from .goal import Goal
from .safety import joint_limit_scale, ramp_scale, saturation_scale
from .status import Reason, ServoState, reason_text

__all__ = ["ServoOutput", "Controller", "solve_twist"]

_ZERO4 = np.zeros(4)
_ALL_EDGES = np.ones((4, 2), dtype=bool)
_RANK_TOL = 1e-9  # s_min / s_max below this: N has numerical rank < 4
# np.linalg.eigh's kernel without its Python wrapper (a few us of a 4 x 4 solve); the same LAPACK
# routine and result. Non-convergence gives NaN eigenvalues (then the rank test fails: hold), not
# an exception. Falls back to np.linalg.eigh if numpy ever drops it.
_eigh = getattr(getattr(np.linalg, "_umath_linalg", None), "eigh_lo", np.linalg.eigh)


@dataclass(frozen=True, eq=False)
class ServoOutput:
    """One control cycle.

    state, reasons (tuple of Reason), detail (str); qdot (4,) commanded joint velocities [rad/s]
    (zero unless SERVOING); twist (4,) V after the same scaling [m/s, rad/s]; error (4, 2, 3) e in
    the feature space (0 for edges not used); used (4, 2) bool; error_norm ||e|| (feature space);
    error_norm_camera ||e_c|| (camera space, the convergence and adaptive-gain argument);
    cond: cond(N) (0 when not computed); gain: lambda [1/s]; scale: product of the safety scales.
    """

    state: ServoState
    reasons: tuple[Reason, ...]
    detail: str
    qdot: np.ndarray
    twist: np.ndarray
    error: np.ndarray
    used: np.ndarray
    error_norm: float
    error_norm_camera: float
    cond: float
    gain: float
    scale: float

    @property
    def reason(self) -> str:
        """The status' reason string."""
        return reason_text(self.reasons, self.detail)

    @property
    def edge_error_sq(self) -> np.ndarray:
        """(8,) e_ij^T e_ij, leg-major."""
        return (self.error * self.error).sum(axis=-1).reshape(8)


def solve_twist(N: np.ndarray, e: np.ndarray, gain: float) -> tuple[np.ndarray, float]:
    """V = -gain N+ e and cond(N) for a full-column-rank N (3m, 4) (seed eq. 47).

    Uses the symmetric eigen-decomposition of N^T N (4 x 4): N+ e = W diag(1/w) W^T N^T e,
    cond(N) = sqrt(w_max / w_min). Returns (zeros, inf) when N^T N is numerically singular.
    """
    NtN = N.T @ N
    w, W = _eigh(NtN)
    w0, _, _, w3 = w.tolist()
    if not w0 > (_RANK_TOL * _RANK_TOL) * w3:
        return _ZERO4.copy(), float("inf")
    V = W @ ((e @ N @ W) * (-gain / w))
    return V, math.sqrt(w3 / w0)


class Controller:
    """Stateful servo core: a goal, a configuration, the converged latch.

    ``step(n_c, n_p, valid, q)`` takes one LegEdges (as arrays) and the joint positions paired with
    it and returns a :class:`ServoOutput`. Staleness is the caller's (the node's watchdog); this class
    has no notion of time except ``config.joint_limit_horizon``.
    """

    def __init__(self, params: Par4Params, config: ServoConfig | None = None, goal: Goal | None = None) -> None:
        self.params = params
        self.config = config if config is not None else ServoConfig()
        self.goal = goal
        self.fault: str | None = None  # set by reject_goal: FAULT until a valid goal is set
        self.converged = False
        self.last: EdgeInput | None = None  # last accepted edges (for goal capture)
        self.last_q: np.ndarray | None = None
        self._const: FastConstants | None = None  # per params (nominal path)
        self._prep: _Prepared | None = None  # per (goal, config) (nominal path)
        self._prep_key: tuple | None = None

    def set_goal(self, goal: Goal | None) -> None:
        """Replace the goal (None: idle); clears the converged latch and any fault."""
        self.goal = goal
        self.fault = None
        self.converged = False

    def reject_goal(self, detail: str) -> None:
        """An invalid goal was given: drop the goal, FAULT (zero velocity) until the next valid one."""
        self.goal = None
        self.fault = detail
        self.converged = False

    def set_config(self, config: ServoConfig) -> None:
        self.config = config
        self.converged = False

    # ----------------------------------------------------------------------------------------
    def output(self, state: ServoState, reasons, detail: str = "", **kw) -> ServoOutput:
        """A ServoOutput with zero command unless ``kw`` says otherwise (the node uses it for its own
        refusals: stale or unpaired inputs)."""
        base = dict(qdot=_ZERO4.copy(), twist=_ZERO4.copy(), error=np.zeros((4, 2, 3)),
                    used=np.zeros((4, 2), dtype=bool), error_norm=0.0, error_norm_camera=0.0, cond=0.0,
                    gain=0.0, scale=0.0)
        base.update(kw)
        return ServoOutput(state=state, reasons=tuple(reasons), detail=detail, **base)

    def step(self, n_c: object, n_p: object, valid: object, q: object) -> ServoOutput:
        """One control cycle (seed eqs. 43-48) with the safety filters; see the module docstring.

        The nominal cycle (all 8 edges valid in the measurement and the goal, every check passed)
        takes a batched path (:meth:`_step_nominal`); anything else, including every refusal, takes
        the general one, which says why. Both give the same result to rounding.
        """
        out = self._step_nominal(n_c, n_p, valid, q)
        return out if out is not None else self._step_general(n_c, n_p, valid, q)

    # ----------------------------------------------------------------------------------------
    def _prepared(self) -> _Prepared | None:
        """The constants of the nominal path for the current params, goal and configuration (None:
        no nominal path, e.g. no goal, a goal with missing edges, or no L* for desired / mean)."""
        goal, cfg, params = self.goal, self.config, self.params
        key = self._prep_key
        if key is not None and key[0] is goal and key[1] is cfg and key[2] is params:
            return self._prep
        prep = None
        if goal is not None and goal.edges.valid.all() and (cfg.interaction == "current"
                                                            or goal.L_star(cfg.feature_space) is not None):
            if self._const is None or self._const.params is not params:
                self._const = FastConstants(params)
            prep = _Prepared(self._const, goal, cfg)
        self._prep_key, self._prep = (goal, cfg, params), prep
        return prep

    def _step_nominal(self, n_c: object, n_p: object, valid: object, q: object) -> ServoOutput | None:
        """The cycle when all 8 edges are valid and consistent and the goal has all 8; None otherwise
        (nothing changed: the caller runs :meth:`_step_general`).

        Same quantities as the general path: checks (check_edges), leg geometry from the edges and
        joints (seed eqs. 19-22), cL (eq. 42) or pL = pJ_c cL (eq. 31) and D_inv (eq. 13) in one pass,
        N = -[s*]x L (eq. 46) with -[s*]x and, for ``desired``, N itself precomputed per goal.
        """
        prep = self._prepared()
        if prep is None:
            return None
        cfg = self.config
        edges = check_edges_all(prep.const, n_c, n_p, valid, cfg.unit_tolerance, cfg.spaces_tolerance)
        if edges is None:
            return None
        qa, _, _ = check_joints(q)
        if qa is None:
            return None
        geom = leg_geometry_all(prep.const, qa, edges.n_c)
        if geom is None or not geom[5] <= cfg.max_closure_error:
            return None
        u_c, u_b, A_c, x_e, y_b, _ = geom
        params = self.params
        if edges_off_side(A_c, edges.n_c, _ALL_EDGES, params.robot.leg_radius).any():
            return None
        try:
            if prep.interaction == "desired":
                N = prep.N_star
                Dinv = D_inv(params.robot, qa, u_b, x_e)
            else:
                fused = edge_interaction_pixel_dinv if prep.pixel else edge_interaction_camera_dinv
                L, Dinv = fused(params, qa, A_c, u_c, edges.n_c, x_e, y_b, u_b)
                if prep.interaction == "mean":
                    L = 0.5 * (L + prep.L_star)
                N = (prep.minus_skew @ L).reshape(24, 4)
        except ValueError:
            return None
        self.last, self.last_q = edges, qa
        s = edges.n_p if prep.pixel else edges.n_c
        e = (prep.minus_skew @ s[..., None])[..., 0]  # s x s* = -[s*]x s (seed eq. 43)
        es = e.reshape(24)
        e_norm = math.sqrt(float(es @ es))
        if prep.pixel:
            ec = (prep.minus_skew_c @ edges.n_c[..., None]).reshape(24)
            e_c_norm = math.sqrt(float(ec @ ec))
        else:
            e_c_norm = e_norm
        return self._finish([], e, _ALL_EDGES.copy(), True, N, es, e_norm, e_c_norm, Dinv, qa)

    def _step_general(self, n_c: object, n_p: object, valid: object, q: object) -> ServoOutput:
        """The cycle for any input: every check with its reason, dropped edges, missing goal joints."""
        cfg, params = self.config, self.params
        edges, reason, detail = check_edges(params, n_c, n_p, valid, cfg.unit_tolerance, cfg.spaces_tolerance)
        if edges is None:
            return self.output(ServoState.HOLDING, [reason], detail)
        qa, reason, detail = check_joints(q)
        if qa is None:
            return self.output(ServoState.HOLDING, [reason], detail)
        edges, side, side_detail = _drop_off_side(params, edges, qa)
        geom, reason, detail = leg_geometry(params, qa, edges.n_c, edges.valid)
        if geom is None:
            return self.output(ServoState.HOLDING, [*side, reason], _joined(side_detail, detail))
        if not geom.closure_error <= cfg.max_closure_error:  # NaN refused too
            return self.output(ServoState.HOLDING, [*side, Reason.INCONSISTENT_EDGES],
                               f"{geom.closure_error * 1e3:.1f} mm > {cfg.max_closure_error * 1e3:.1f} mm")
        self.last, self.last_q = edges, qa
        goal = self.goal
        if goal is None:
            if self.fault is not None:
                return self.output(ServoState.FAULT, [Reason.INVALID_GOAL], self.fault)
            return self.output(ServoState.IDLE, [Reason.NO_GOAL])
        space = cfg.feature_space
        s, s_star = edges.normals(space), goal.s_star(space)
        used = edges.valid & goal.edges.valid
        all_used = bool(used.all())
        if cfg.interaction != "current":
            L_star = goal.L_star(space)
            if L_star is None:
                return self.output(ServoState.FAULT, [Reason.INVALID_GOAL],
                                   f"interaction '{cfg.interaction}' needs the goal's joints (not known)")
        reasons: list[Reason] = list(side)
        if not all_used:
            reasons.append(Reason.EDGES_DROPPED)
        try:
            if cfg.interaction == "desired":
                L = L_star
            else:
                L = interaction_matrices(params, geom, edges.n_c, used, space, all_used)
                if cfg.interaction == "mean":
                    L = 0.5 * (L + L_star)
            e = edge_error(s, s_star)
            N = error_matrix_N(s_star, L)
            Dinv = D_inv(params.robot, qa, geom.u_b, geom.x_e)
        except ValueError as exc:
            return self.output(ServoState.HOLDING, [Reason.MODEL_ERROR], str(exc))
        if all_used:
            Ns, es = N.reshape(24, 4), e.reshape(24)
        else:
            e = np.where(used[..., None], e, 0.0)
            Ns, es = N[used].reshape(-1, 4), e[used].reshape(-1)
        e_norm = math.sqrt(float(es @ es))
        if space == "camera":
            e_c_norm = e_norm
        else:
            ec = edge_error(edges.n_c, goal.edges.n_c)[used]
            e_c_norm = math.sqrt(float((ec * ec).sum()))
        return self._finish(reasons, e, used, all_used, Ns, es, e_norm, e_c_norm, Dinv, qa)

    def _finish(self, reasons: list[Reason], e: np.ndarray, used: np.ndarray, all_used: bool, Ns: np.ndarray,
                es: np.ndarray, e_norm: float, e_c_norm: float, Dinv: np.ndarray, qa: np.ndarray) -> ServoOutput:
        """From N (3m, 4), e (3m,) and D_inv: V = -lambda N+ e (eq. 47), qdot = D_inv V (eq. 48), the
        convergence latch and the safety filters."""
        cfg, params = self.config, self.params
        info = dict(error=e, used=used, error_norm=e_norm, error_norm_camera=e_c_norm)
        lam = cfg.lambda_of(e_c_norm)
        if Ns.shape[0] < 4:
            return self.output(ServoState.HOLDING, [*reasons, Reason.RANK_DEFICIENT], f"{int(used.sum())} edges",
                               **info)
        V, cond = solve_twist(Ns, es, lam)
        finite_cond = math.isfinite(cond)
        info.update(cond=cond if finite_cond else 0.0, gain=lam)
        if not finite_cond:
            why = Reason.RANK_DEFICIENT if not all_used else Reason.HALT_FOR_SINGULARITY
            return self.output(ServoState.HOLDING, [*reasons, why], "cond(N) = inf", **info)
        # Convergence latch (on the camera-space error, whatever the feature space).
        if self.converged and e_c_norm > cfg.resume_factor * cfg.convergence_threshold:
            self.converged = False
        if not self.converged and e_c_norm < cfg.convergence_threshold:
            self.converged = True
        if self.converged:
            return self.output(ServoState.CONVERGED, [*reasons, Reason.CONVERGED], **info)
        qdot = Dinv @ V
        if not math.isfinite(sum(qdot.tolist())):
            return self.output(ServoState.HOLDING, [*reasons, Reason.MODEL_ERROR], "qdot not finite", **info)
        # Singularities: cond(N) and the serial singularity of each leg (D_inv's denominator).
        # |y_p . u_i| from D_inv's rows: |D_inv,i[:3]| = |u_i| / (l_i |y_p . u_i|) (seed eq. 13).
        yu_min = min(1.0 / (l_i * math.sqrt(a * a + b * b + c * c))
                     for l_i, (a, b, c, _) in zip(params.robot.arm_lengths.tolist(), Dinv.tolist(), strict=True))
        s_sing = min(ramp_scale(cond, cfg.cond_slowdown, cfg.cond_halt),
                     ramp_scale(yu_min, cfg.yu_slowdown, cfg.yu_halt))
        if s_sing <= 0.0:
            return self.output(ServoState.HOLDING, [*reasons, Reason.HALT_FOR_SINGULARITY],
                               f"cond(N) = {cond:.3g}, min |y_p.u| = {yu_min:.3g}", **info)
        if s_sing < 1.0:
            reasons.append(Reason.DECELERATE_FOR_SINGULARITY)
        scale = s_sing
        s_sat = saturation_scale(qdot, cfg.max_joint_velocity / scale)
        if s_sat < 1.0:
            reasons.append(Reason.VELOCITY_SATURATED)
            scale *= s_sat
        if scale != 1.0:  # (x * 1.0 is x: skip the copies in the common case)
            qdot, V = qdot * scale, V * scale
        s_lim = joint_limit_scale(qa, qdot, cfg.joint_limits, cfg.joint_limit_horizon)
        if s_lim <= 0.0:
            return self.output(ServoState.HOLDING, [*reasons, Reason.HALT_FOR_JOINT_BOUND],
                               f"q = {np.degrees(qa).round(2).tolist()} deg", **info)
        if s_lim < 1.0:
            reasons.append(Reason.DECELERATE_FOR_JOINT_BOUND)
            scale *= s_lim
            qdot, V = qdot * s_lim, V * s_lim
        return ServoOutput(ServoState.SERVOING, tuple(reasons), "", qdot, V, e, used, e_norm, e_c_norm, info["cond"],
                           lam, scale)


def _drop_off_side(params: Par4Params, edges: EdgeInput, q: np.ndarray) -> tuple[EdgeInput, list[Reason], str]:
    """Edges on the wrong side of their leg given the joints (:func:`par4_servo.checks.edges_off_side`)
    marked invalid: -> (edges kept, [EDGES_OFF_SIDE] or [], which ones)."""
    bad = edges_off_side(axis_points_camera(params, q), edges.n_c, edges.valid, params.robot.leg_radius)
    if not bad.any():
        return edges, [], ""
    which = ", ".join(f"leg {i + 1} edge {j + 1}" for i, j in np.argwhere(bad))
    return EdgeInput(edges.n_c, edges.n_p, edges.valid & ~bad), [Reason.EDGES_OFF_SIDE], f"off side: {which}"


def _joined(*details: str) -> str:
    return "; ".join(d for d in details if d)


class _Prepared:
    """Per (goal, configuration) constants of the nominal path: -[s*]x in the feature space (and in
    camera space for ||e_c||), L* for ``mean``, N* = -[s*]x L* (24, 4) for ``desired`` (seed eq. 46).
    Rebuilt whenever the goal, configuration or parameter objects change (goals are not modified in
    place)."""

    def __init__(self, const: FastConstants, goal: Goal, config: ServoConfig) -> None:
        self.const, self.goal, self.config = const, goal, config
        space = config.feature_space
        self.pixel = space == "pixel"
        self.interaction = config.interaction
        self.minus_skew = -skew(goal.s_star(space))
        self.minus_skew_c = -skew(goal.edges.n_c)
        self.L_star = goal.L_star(space)
        self.N_star = None
        if self.interaction == "desired":
            self.N_star = error_matrix_N(goal.s_star(space), self.L_star).reshape(24, 4)
