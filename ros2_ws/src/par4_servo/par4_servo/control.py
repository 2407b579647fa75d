"""The control core: leg edges and joints -> joint velocities (seed eqs. 43-48, model.md "Control").

    e_ij = s_ij x s*_ij                          (eq. 43, geodesic error, 3 per edge)
    N_ij = -[s*_ij]x L_ij                        (eq. 46; L = cL (eq. 42) or pL (eq. 31))
    V = -lambda N+ e                             (eq. 47, N (3m, 4) stacked over the m edges used)
    qdot = D_inv V                               (eqs. 14, 48)

s is the edge normal in the feature space (``camera``: c_n, ``pixel``: p_n). L is evaluated at the
current features, at the desired ones, or as their mean (ViSP's CURRENT / DESIRED / MEAN). The leg
geometry in L and D_inv comes from the measured edges and joints only (seed eqs. 19-22): the forward
geometric model is never called. No ROS here: :mod:`par4_servo.servo_node` converts messages.

``Controller.step`` is one pipeline of named stages, for every input (all 8 edges or fewer, any
refusal): check (:func:`check_edges`, :func:`check_joints`, edges against the joints), geometry
(:func:`leg_geometry`), L and D_inv (:func:`interaction`), N and e, solve (:func:`solve_twist`),
filters. It is fast because its pieces are: the batched forms of the model's maths live beside
their plain versions in :mod:`par4_description` (``measured``, ``interaction.*_dinv``), which the
tests hold them equal to.

Safety (moveit_servo style, :mod:`par4_servo.safety`): inputs refused (NaN, shapes, non-unit or
inconsistent normals, edges inconsistent with the joints), edges marked invalid dropped from N while
N keeps rank 4, slow-down then halt near singularities (cond(N), |y_p . u|), joint-velocity
saturation keeping the direction, joint limits never passed. Every refusal commands zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from par4_description.interaction import D_inv, skew
from par4_description.measured import ArmTerms, arm_terms, closure_vectors
from par4_description.params import Par4Params

from .checks import closure_problem, closure_spread, off_side_pairs
from .config import WEIGHT_RATIO, ServoConfig
from .edge_noise import normal_sigma
from .features import EdgeInput, LegGeometry, check_edges, check_joints, interaction, leg_geometry
from .goal import Goal
from .safety import joint_limit_scale, ramp_scale, saturation_scale
from .status import Reason, ServoState, reason_text

__all__ = ["ServoOutput", "Controller", "solve_twist"]

_ZERO4 = np.zeros(4)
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
        self.last_fit: tuple[object, object] = (None, None)  # their fit residuals and sample counts
        self._prep: _GoalTerms | None = None  # per (goal, config)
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

    def step(self, n_c: object, n_p: object, valid: object, q: object, residual: object = None,
             num_samples: object = None) -> ServoOutput:
        """One control cycle (seed eqs. 43-48) with the safety filters; see the module docstring.

        residual [px], num_samples (4, 2): the edges' fit residuals and sample counts (LegEdges), for
        the closure check's noise allowance (:func:`par4_servo.checks.closure_problem`); without
        them the fixed limit alone.

        One pipeline of named stages, each a function of the stage before; a stage that refuses ends
        the cycle with zero velocity and its reason (:class:`_Stop`).
        """
        try:
            meas = self._check(n_c, n_p, valid, q, residual, num_samples)  # edges, joints, against the joints
            meas, geom = self._geometry(meas)  # leg geometry from the measurements (seed eqs. 19-22)
            prep = self._goal_terms()  # s*, L*, N* of the goal in use
            law = self._interaction(meas, geom, prep)  # L (eqs. 31, 42) and D_inv (eq. 13)
            err = self._error(meas, geom, law, prep)  # e = s x s*, N = -[s*]x L (eqs. 43-46)
            return self._filters(meas, law, err, self._solve(err))  # V = -lambda N+ e (eq. 47), safety
        except _Stop as stop:
            return stop.output

    # --- stages -------------------------------------------------------------------------------
    def _stop(self, state: ServoState, reasons, detail: str = "", **kw) -> _Stop:
        return _Stop(self.output(state, reasons, detail, **kw))

    def _check(self, n_c: object, n_p: object, valid: object, q: object, residual: object = None,
               num_samples: object = None) -> _Measurement:
        """The inputs refused or accepted (:func:`check_edges`, :func:`check_joints`); edges on the
        wrong side of their leg given the joints (:func:`edges_off_side`) dropped, with their reason."""
        cfg, params = self.config, self.params
        edges, reason, detail = check_edges(params, n_c, n_p, valid, cfg.unit_tolerance, cfg.spaces_tolerance)
        if edges is None:
            raise self._stop(ServoState.HOLDING, [reason], detail)
        qa, reason, detail = check_joints(q)
        if qa is None:
            raise self._stop(ServoState.HOLDING, [reason], detail)
        arms = arm_terms(params, qa)
        valid_pairs = edges.valid.tolist()
        bad = off_side_pairs(arms.A_c, edges.n_c, valid_pairs, params.robot.leg_radius)
        if not any(b1 or b2 for b1, b2 in bad):
            return _Measurement(edges, qa, arms, all(v1 and v2 for v1, v2 in valid_pairs), [], "", residual,
                                num_samples)
        which = ", ".join(f"leg {i + 1} edge {j + 1}" for i, (b1, b2) in enumerate(bad) for j, b in enumerate((b1, b2))
                          if b)
        kept = EdgeInput(edges.n_c, edges.n_p, edges.valid & ~np.array(bad, dtype=bool))
        return _Measurement(kept, qa, arms, False, [Reason.EDGES_OFF_SIDE], f"off side: {which}", residual,
                            num_samples)

    def _geometry(self, meas: _Measurement) -> tuple[_Measurement, LegGeometry]:
        """:func:`leg_geometry` and its closure check (:mod:`par4_servo.checks`: leg 2 or 3 beyond it
        dropped, leg 1 or 4 refused); the accepted measurement is kept (goal capture)."""
        geom = self._leg_geometry(meas)
        if not geom.closure_error <= self.config.max_closure_error:  # NaN refused too
            bad, why = self._closure_refusal(meas, geom)
            if why is not None and bad and not (0 in bad or 3 in bad):  # legs 2, 3: dropped
                edges = meas.edges
                valid = edges.valid.copy()
                valid[bad] = False
                which = ", ".join(str(i + 1) for i in bad)
                meas = meas._replace(edges=EdgeInput(edges.n_c, edges.n_p, valid), all_valid=False,
                                     reasons=[*meas.reasons, Reason.INCONSISTENT_EDGES],
                                     detail=_joined(meas.detail, f"{why}; leg {which} not used"))
                geom = self._leg_geometry(meas)
                bad, why = ([], None) if geom.closure_error <= self.config.max_closure_error else \
                    self._closure_refusal(meas, geom)
            if why is not None:
                reasons = [r for r in meas.reasons if r != Reason.INCONSISTENT_EDGES]
                raise self._stop(ServoState.HOLDING, [*reasons, Reason.INCONSISTENT_EDGES], _joined(meas.detail, why))
        self.last, self.last_q, self.last_fit = meas.edges, meas.q, (meas.residual, meas.num_samples)
        return meas, geom

    def _leg_geometry(self, meas: _Measurement) -> LegGeometry:
        edges = meas.edges
        geom, reason, detail = leg_geometry(self.params, meas.q, edges.n_c, edges.valid, meas.arms, meas.all_valid)
        if geom is None:
            raise self._stop(ServoState.HOLDING, [*meas.reasons, reason], _joined(meas.detail, detail))
        return geom

    def _closure_refusal(self, meas: _Measurement, geom: LegGeometry) -> tuple[list[int], str | None]:
        """A closure beyond max_closure_error: the legs refused and why, or ([], None) when the
        edges' fit spread explains it on every leg beyond the limit (:func:`closure_problem`; without
        residuals, or closure_sigmas 0, the fixed limit alone)."""
        cfg = self.config
        edges = meas.edges
        residual = count = None
        if meas.residual is not None and meas.num_samples is not None and cfg.closure_sigmas > 0.0:
            try:
                residual = np.asarray(meas.residual, dtype=float).reshape(4, 2)
                count = np.asarray(meas.num_samples, dtype=float).reshape(4, 2)
            except (TypeError, ValueError):  # residuals that do not fit the edges: nothing known
                residual = count = None
        if residual is None:
            closure = np.sqrt((closure_vectors(self.params, meas.arms, edges.n_c, geom.measured) ** 2).sum(axis=-1))
            return closure_problem(closure, None, cfg.max_closure_error, 0.0)
        closure, sigma = closure_spread(self.params, meas.arms, geom.u_c, edges.n_c, edges.n_p, geom.measured,
                                        residual, count, cfg.edge_sample_span)
        return closure_problem(closure, sigma, cfg.max_closure_error, cfg.closure_sigmas,
                               self.params.hardware_limits.max_closure_error)

    def _goal_terms(self) -> _GoalTerms:
        """The goal's constants for the configuration (cached per goal and configuration objects);
        IDLE without a goal, FAULT after an invalid one or without the L* the interaction needs."""
        goal, cfg = self.goal, self.config
        if goal is None:
            if self.fault is not None:
                raise self._stop(ServoState.FAULT, [Reason.INVALID_GOAL], self.fault)
            raise self._stop(ServoState.IDLE, [Reason.NO_GOAL])
        key = self._prep_key
        if key is None or key[0] is not goal or key[1] is not cfg:
            self._prep, self._prep_key = _GoalTerms(goal, cfg), (goal, cfg)
        prep = self._prep
        if cfg.interaction != "current" and prep.L_star is None:
            raise self._stop(ServoState.FAULT, [Reason.INVALID_GOAL],
                             f"interaction '{cfg.interaction}' needs the goal's joints (not known)")
        return prep

    def _interaction(self, meas: _Measurement, geom: LegGeometry, prep: _GoalTerms) -> _Law:
        """L at the current, desired or mean features (ViSP's CURRENT / DESIRED / MEAN) and D_inv, over
        the edges used (measured and in the goal)."""
        params, edges = self.params, meas.edges
        if prep.all_valid:
            used, all_used = edges.valid, meas.all_valid
        else:
            used = edges.valid & prep.valid
            all_used = bool(used.all())
        try:
            if prep.interaction == "desired":
                return _Law(None, D_inv(params.robot, meas.q, geom.u_b, geom.x_e), used, all_used)
            L, Dinv = interaction(params, geom, edges.n_c, used, prep.space, all_used)
        except ValueError as exc:
            raise self._stop(ServoState.HOLDING, [Reason.MODEL_ERROR], str(exc)) from None
        if prep.interaction == "mean":
            L = 0.5 * (L + prep.L_star)
        return _Law(L, Dinv, used, all_used)

    def _error(self, meas: _Measurement, geom: LegGeometry, law: _Law, prep: _GoalTerms) -> _ErrorTerms:
        """e_ij = s_ij x s*_ij = -[s*]x s (seed eq. 43) and N_ij = -[s*]x L_ij (eq. 46), stacked over the
        edges used: N (3m, 4), e (3m,); ||e|| and ||e_c|| (camera space, whatever the feature space);
        with ``edge_weighting`` the rows' weights (:meth:`_row_weights`)."""
        edges = meas.edges
        s = edges.n_p if prep.pixel else edges.n_c
        e = (prep.minus_skew @ s[..., None])[..., 0]
        N = prep.N_star if law.L is None else prep.minus_skew @ law.L  # (4, 2, 3, 4)
        used = law.used
        if law.all_used:
            Ns, es = N.reshape(24, 4), e.reshape(24)
        else:
            e = np.where(used[..., None], e, 0.0)
            Ns, es = N[used].reshape(-1, 4), e[used].reshape(-1)
        e_norm = math.sqrt(float(es @ es))
        if prep.pixel:
            ec = prep.minus_skew_c @ edges.n_c[..., None]
            ec = ec.reshape(24) if law.all_used else ec[used].reshape(-1)
            e_c_norm = math.sqrt(float(ec @ ec))
        else:
            e_c_norm = e_norm
        reasons = list(meas.reasons) if law.all_used else [*meas.reasons, Reason.EDGES_DROPPED]
        weighted = self.config.edge_weighting or self.config.rough_edge_ratio > 0.0
        w = self._row_weights(meas, geom, used) if weighted else None
        return _ErrorTerms(e, Ns, es, e_norm, e_c_norm, reasons, w)

    def _row_weights(self, meas: _Measurement, geom: LegGeometry, used: np.ndarray) -> np.ndarray | None:
        """(3m,) the weight of each row of N and e: 1 / the spread of its edge's normal from the fit
        (:func:`normal_sigma`), at most WEIGHT_RATIO times the median edge's and at least 1 / WEIGHT_RATIO
        of it (``rough_edge_ratio`` alone: 1, but k / its ratio to the median edge's above k, at least
        1 / WEIGHT_RATIO); None (unweighted) without residuals or when they explain nothing."""
        if meas.residual is None or meas.num_samples is None:
            return None
        try:
            residual = np.asarray(meas.residual, dtype=float).reshape(4, 2)
            count = np.asarray(meas.num_samples, dtype=float).reshape(4, 2)
        except (TypeError, ValueError):
            return None
        sigma = normal_sigma(self.params, geom.A_c, geom.u_c, meas.edges.n_p, used, residual, count,
                             self.config.edge_sample_span)
        if sigma is None:
            return None
        s = sigma[used]
        ref = float(np.median(s))
        if not (ref > 0.0 and math.isfinite(ref)):
            return None
        s = np.where(s > 0.0, s, ref)  # 0: nothing known
        if not self.config.edge_weighting:  # rough_edge_ratio: only the rough edges lose weight
            k = self.config.rough_edge_ratio
            return np.repeat(k * ref / np.clip(s, k * ref, k * ref * WEIGHT_RATIO), 3)
        s = np.clip(s, ref / WEIGHT_RATIO, ref * WEIGHT_RATIO)
        return np.repeat(ref / s, 3)

    def _solve(self, err: _ErrorTerms) -> _Twist:
        """V = -lambda N+ e and cond(N) (seed eq. 47), lambda from ||e_c|| (adaptive gain)."""
        lam = self.config.lambda_of(err.e_c_norm)
        if err.N.shape[0] < 4:
            return _Twist(None, 0.0, lam)
        if err.w is None:
            V, cond = solve_twist(err.N, err.e, lam)
        else:  # the weighted twist; cond(N) stays the unweighted one's (the singularity filters' measure)
            V, _ = solve_twist(err.w[:, None] * err.N, err.w * err.e, lam)
            _, cond = solve_twist(err.N, err.e, lam)
        return _Twist(V, cond, lam)

    def _filters(self, meas: _Measurement, law: _Law, err: _ErrorTerms, sol: _Twist) -> ServoOutput:
        """qdot = D_inv V (seed eq. 48), the convergence latch and the safety filters: rank, singularity
        slow-down and halt, velocity saturation keeping the direction, joint limits."""
        reasons, e, used, all_used, Dinv, qa = err.reasons, err.e_full, law.used, law.all_used, law.D_inv, meas.q
        e_norm, e_c_norm, cond, lam = err.e_norm, err.e_c_norm, sol.cond, sol.gain
        cfg, params = self.config, self.params
        info = dict(error=e, used=used, error_norm=e_norm, error_norm_camera=e_c_norm)
        if sol.V is None:
            return self.output(ServoState.HOLDING, [*reasons, Reason.RANK_DEFICIENT], f"{int(used.sum())} edges",
                               **info)
        V = sol.V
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
            return self.output(ServoState.CONVERGED, [*reasons, Reason.CONVERGED], meas.detail, **info)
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
        return ServoOutput(ServoState.SERVOING, tuple(reasons), meas.detail, qdot, V, e, used, e_norm, e_c_norm,
                           info["cond"], lam, scale)


def _joined(*details: str) -> str:
    return "; ".join(d for d in details if d)


class _Stop(Exception):  # noqa: N818 (a stage's refusal, not an error)
    """A stage ended the cycle: ``output`` (zero velocity, the reason)."""

    def __init__(self, output: ServoOutput) -> None:
        self.output = output


class _Measurement(NamedTuple):
    """Stage "check": the accepted edges (off-side ones marked invalid), the joints q (4,), the arms at
    q, whether all 8 edges are valid, the reasons and detail so far, and the edges' fit
    residuals and sample counts (None: not given)."""

    edges: EdgeInput
    q: np.ndarray
    arms: ArmTerms
    all_valid: bool
    reasons: list
    detail: str
    residual: object = None
    num_samples: object = None


class _Law(NamedTuple):
    """Stage "L": L (4, 2, 3, 4) in the feature space (None for ``desired``: N* is the goal's), D_inv
    (4, 4), the edges used (4, 2) and whether that is all 8."""

    L: np.ndarray | None
    D_inv: np.ndarray
    used: np.ndarray
    all_used: bool


class _ErrorTerms(NamedTuple):
    """Stage "N and e": e_full (4, 2, 3) (0 for edges not used), N (3m, 4), e (3m,), ||e||, ||e_c||,
    the reasons so far, the rows' weights (3m,) (None: unweighted)."""

    e_full: np.ndarray
    N: np.ndarray
    e: np.ndarray
    e_norm: float
    e_c_norm: float
    reasons: list
    w: np.ndarray | None = None


class _Twist(NamedTuple):
    """Stage "solve": V (4,) (None: fewer than 4 rows, rank < 4), cond(N) (inf: singular), lambda."""

    V: np.ndarray | None
    cond: float
    gain: float


class _GoalTerms:
    """Per (goal, configuration) constants: -[s*]x in the feature space (and in camera space for
    ||e_c||), the goal's valid edges, L* for ``desired`` / ``mean``, N* = -[s*]x L* for ``desired``
    (seed eq. 46). Rebuilt whenever the goal or configuration objects change (goals are not modified
    in place)."""

    def __init__(self, goal: Goal, config: ServoConfig) -> None:
        space = config.feature_space
        self.space, self.pixel, self.interaction = space, space == "pixel", config.interaction
        self.valid = goal.edges.valid
        self.all_valid = bool(self.valid.all())
        self.minus_skew = -skew(goal.s_star(space))
        self.minus_skew_c = -skew(goal.edges.n_c)
        self.L_star = goal.L_star(space)
        self.N_star = None if self.L_star is None else self.minus_skew @ self.L_star
