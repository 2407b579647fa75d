"""Leg-edge tracker: from an image and the camera matrix, the 8 oriented, labelled edges of the legs.

Pipeline per frame (ViSP moving edges in spirit, no rclpy; steps 2-3 are one compiled pass,
:func:`par4_vision.kernels.moving_edges`):

1. Search origin of each leg: the previous lines moved by the change of the prediction since the
   previous frame (unchanged without a prediction). A leg not tracked, or farther than
   ``max_prediction_gap`` px from its prediction, is (re)initialised: :func:`init_search` looks
   for the leg's light band near the predicted axis.
2. Moving edges: sites along each edge, an intensity profile along the pixel row or column
   through each (with ``row_blend``, the two whole rows bracketing the site, its point
   interpolated between them), the sub-pixel edge of the right polarity nearest the origin, refined
   with the leg's grey level at its silhouette measured on the previous pass
   (:mod:`par4_vision.sampling`), contrast thresholds (with ``contrast_ramp``, a weight rising from
   0 at the threshold): neither a site's row nor its threshold makes the lines step as the
   prediction and the image move (the search's window and peak choice still can).
3. Robust TLS line fit per edge, Tukey IRLS, first weights from the origin line or, where that is
   poor, from a deterministic consensus line (:mod:`par4_vision.linefit`).
4. Leg check: both edges valid and enclosing the leg (each one's middle on the other's negative
   side), width and angle between them close to the expected ones; orientation (interior
   negative) and labels (edge 1: c_n . (a x b) > 0) per model.md; camera normals
   c_n = K^T p_n / |K^T p_n| (seed eq. 2).

Each edge is held as a unit-normal pixel line (n_x, n_y, c), |(n_x, n_y)| = 1, interior on the
negative side, and its two "feet": the points of the line level with the axis ends A_i1, B_i1,
between which the sites are spread. A leg that fails is reported invalid with a reason
(:class:`EdgeStatus`) and re-initialised from the prediction (in the same frame when a
prediction is given, else at the next frame that has one).

One module over 400 lines: :class:`Tracker` is one per-frame pipeline over the tracker's state
(lines, feet, rim levels, the lens maps); its compiled steps are in :mod:`par4_vision.kernels`
and :mod:`par4_vision.refine`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from par4_description.distortion import distort, undistort

from .config import TrackerConfig
from .consistency import closure_sigma
from .edges import EdgeSet, EdgeStatus
from .init_search import init_search, twin_prediction
from .kernels import (
    FitSettings,
    PassSettings,
    anchor_feet,
    check_legs,
    finish_pass,
    follow,
    moving_edges,
    moving_edges_blended,
    outputs,
    predicted_geometry,
    search_sites,
)
from .occluders import projected_parts, site_weights
from .predict_kernels import joint_errors
from .prediction import Prediction
from .refine import DEFAULT_REFINE, refine_lines
from .sampling import SiteSearch, rim_args

__all__ = ["Tracker", "TrackerConfig", "prepare_image", "SampleState"]


_WARM = [False]  # the kernels have been compiled or loaded in this process
_LEG_OF_EDGE = np.repeat(np.arange(4, dtype=np.int64), 2)  # edge e = 2 i + j belongs to leg i


class SampleState:
    """Values of EdgeSet.sample_state (why a site was dropped, as ViSP's vpMeSite states)."""

    KEPT, OUTSIDE, NO_EDGE, LOW_CONTRAST, REJECTED, UNUSED = 0, 1, 2, 3, 4, 5


def prepare_image(image: np.ndarray, width: int, height: int) -> tuple[np.ndarray | None, str]:
    """Check a grey image: -> (H, W) uint8 or float32 array (uint16 is scaled to 0-255 floats), or
    (None, reason) when unusable (wrong shape or type, non-finite values)."""
    a = np.asarray(image)
    if a.ndim != 2:
        return None, f"expected a single-channel (H, W) image, got shape {a.shape}"
    if a.shape != (height, width):
        return None, f"image is {a.shape[1]} x {a.shape[0]}, the camera is {width} x {height}"
    if a.dtype == np.uint8:
        return a, ""
    if a.dtype == np.uint16:
        return a.astype(np.float32) * np.float32(1.0 / 256.0), ""
    if a.dtype in (np.float32, np.float64):
        f = a.astype(np.float32)
        if not np.all(np.isfinite(f)):
            return None, "image has non-finite values"
        return f, ""
    return None, f"unsupported pixel type {a.dtype}"


def _feet(lines: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Feet of the axis ends on each edge: lines (L, 2, 3) unit, ends (L, 2, 2) -> (L, 2 edges, 2 ends, 2)."""
    n = lines[:, :, None, :2]
    d = (n * ends[:, None]).sum(axis=-1) + lines[:, :, None, 2]
    return ends[:, None] - d[..., None] * n


def _pair_angle(lines: np.ndarray) -> np.ndarray:
    """(L, 2, 3) -> (L,) signed angle from edge 1's normal to minus edge 2's normal [rad]."""
    a, b = lines[:, 0], lines[:, 1]
    return np.arctan2(-(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), -(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))


def _width(lines: np.ndarray, feet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(L, 2, 3), (L, 2, 2, 2) -> width (L,), enclosed (L,) [px].

    width: mean distance of each edge's middle from the other edge; enclosed: the smaller of the
    two, positive when each middle is on the other's negative side (the edges enclose the leg)."""
    mid = 0.5 * (feet[:, :, 0] + feet[:, :, 1])  # (L, 2, 2) middle of each edge
    # d[:, 0]: edge 1's line at edge 2's middle, d[:, 1]: edge 2's line at edge 1's middle
    d = (lines[:, :, :2] * mid[:, ::-1]).sum(axis=-1) + lines[:, :, 2]
    return -0.5 * (d[:, 0] + d[:, 1]), -d.max(axis=1)


@dataclass
class _Predicted:
    """What the tracker uses of a Prediction, computed once per frame."""

    lines: np.ndarray  # (4, 2, 3) unit 2D normals
    ends: np.ndarray  # (4, 2, 2)
    feet: np.ndarray  # (4, 2, 2, 2)
    width: np.ndarray  # (4,) [px]
    angle: np.ndarray  # (4,) [rad]
    usable: np.ndarray  # (4,) bool: in front, mostly inside the image, not seen end-on
    in_image: np.ndarray  # (4,) bool: in front and mostly inside the image
    occluders: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # occluders.projected_parts, or None


@dataclass
class _Pass:
    """One moving-edges pass over E = 2L edges."""

    lines: np.ndarray  # (E, 3)
    feet: np.ndarray  # (E, 2, 2)
    residual: np.ndarray  # (E,)
    count: np.ndarray  # (E,)
    samples: np.ndarray | None  # (E, M, 2), with diagnostics
    state: np.ndarray | None  # (E, M), with diagnostics
    segments: np.ndarray  # (E, 2, 2)
    rim: np.ndarray  # (E,) grey level at the silhouette measured in this pass (NaN: none)


class Tracker:
    """Tracks the two edges of the four observed legs i1 (see the module docstring).

    K: (3, 3) camera matrix; width, height: image size [px]; config: :class:`TrackerConfig`;
    diagnostics: also return the sites and their states (EdgeSet.samples, sample_state), for
    drawing and diagnosis (costs some time). Call :meth:`track` once per image, with the
    prediction of that image when there is one.
    """

    def __init__(
        self,
        K: np.ndarray,
        width: int,
        height: int,
        config: TrackerConfig | None = None,
        diagnostics: bool = False,
        distortion: np.ndarray | None = None,
    ) -> None:
        self.diagnostics = bool(diagnostics)
        self.set_config(config if config is not None else TrackerConfig())
        self.set_camera(K, width, height, distortion)
        self.reset()
        if not _WARM[0]:
            self._warm_up()
            _WARM[0] = True

    def _warm_up(self) -> None:
        """Compile (numba cache empty: 13-19 s here) or load (about 50 ms) the kernels for every image
        type prepare_image gives, once per process: the first image is then not late."""
        lines, feet = np.zeros((4, 2, 3)), np.zeros((4, 2, 2, 2))
        ro = np.zeros(self.width * self.height, dtype=np.uint8)
        ro.setflags(write=False)  # an image over a read-only message buffer
        lens, self.distortion = self.distortion, np.array([1e-3, 0.0, 0.0, 0.0, 0.0])  # and the lens path
        try:
            for flat in (np.zeros_like(ro), ro, np.zeros(ro.size, dtype=np.float32)):
                self._moving_edges(flat, lines, feet, np.full(8, 100.0))
        finally:
            self.distortion = lens
        for flat in (np.zeros_like(ro), ro, np.zeros(ro.size, dtype=np.float32)):
            res = self._moving_edges(flat, lines, feet, np.full(8, 100.0))
            refine_lines(flat, self.width, self.height, res.lines, res.segments, np.ones(8, dtype=bool), DEFAULT_REFINE)
        self._check_legs(res, np.ones(4), np.zeros(4), labels=True)
        site_weights(feet.reshape(8, 2, 2), self._t, _LEG_OF_EDGE, np.zeros((1, 2, 2)), np.zeros((1, 2)),
                     np.ones(1, dtype=bool), 1.0, 1.0)  # fmt: skip
        geo = predicted_geometry(lines, np.zeros((4, 2, 2)))
        follow(lines, feet, geo[0], geo[2], feet, True)
        anchor_feet(lines, feet)
        rim = np.zeros((4, 2))
        outputs(lines, feet, np.ones(4, dtype=bool), rim.astype(np.float32), lines, feet, rim, rim, self.K)

    def set_config(self, config: TrackerConfig) -> None:
        """Change the settings (keeps the tracked lines)."""
        self.config = config
        M = int(config.samples_per_edge)
        self._t = np.linspace(config.end_margin, 1.0 - config.end_margin, M)
        self._t_ends = self._t[[0, -1]]
        self._search = SiteSearch(config.search_range, config.window_inner, config.window_outer, config.search_prior,
                                  config.rim_slope)
        self._settings = PassSettings(
            search=self._search.settings(),
            fit=FitSettings(
                min_contrast=float(config.min_contrast),
                relative_contrast=float(config.relative_contrast),
                irls_iterations=int(config.irls_iterations),
                scale_floor=float(config.scale_floor),
                consensus_trigger=float(config.consensus_trigger),
                consensus_tolerance=float(config.consensus_tolerance),
                min_rim_samples=max(4, int(config.min_samples) // 2),
                contrast_ramp=float(config.contrast_ramp),
            ),
        )
        self._pred_memo: tuple[Prediction, _Predicted] | None = None
        self._box: tuple[np.ndarray, np.ndarray] | None = None  # (lo, hi) [px] of the profiles' room in the image
        self._no_prior = np.ones((8, M))
        self._occluders: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # of the frame being tracked

    def set_camera(self, K: np.ndarray, width: int, height: int, distortion: np.ndarray | None = None) -> None:
        """Change the camera matrix, image size or lens distortion (``plumb_bob`` k1 k2 p1 p2 k3, the
        CameraInfo D; None or zeros: none). Keeps the tracked lines. ValueError if invalid."""
        D = None
        if distortion is not None:
            D = np.asarray(distortion, dtype=float).reshape(-1)
            if D.size != 5 or not np.all(np.isfinite(D)):
                raise ValueError(f"distortion: expected 5 finite plumb_bob coefficients, got {D.tolist()}")
            D = D if np.any(D != 0.0) else None
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] != 0):
            raise ValueError(f"camera matrix: expected a finite 3x3 K with fx, fy > 0, got {np.asarray(K).tolist()}")
        if int(width) < 64 or int(height) < 64:
            raise ValueError(f"image size {width} x {height} is too small")
        self.K = K / K[2, 2]
        self.K_inv = np.linalg.inv(self.K)
        self.width, self.height = int(width), int(height)
        self.distortion = D
        self._pred_memo = None
        self._box = None

    def reset(self) -> None:
        """Forget the tracked lines: every leg is re-initialised from the next prediction."""
        self._lines = np.zeros((4, 2, 3))
        self._feet = np.zeros((4, 2, 2, 2))
        self._tracking = np.zeros(4, dtype=bool)
        self._exp_width = np.zeros(4)
        self._exp_angle = np.zeros(4)
        self._rim = np.full((4, 2), np.nan)
        self._prev: _Predicted | None = None

    @property
    def tracking(self) -> np.ndarray:
        """(4,) bool: legs currently tracked."""
        return self._tracking.copy()

    # ------------------------------------------------------------------------------------------
    def track(self, image: np.ndarray, prediction: Prediction | None = None) -> EdgeSet:
        """The 8 edges in ``image`` ((H, W) grey, uint8/uint16/float). Never raises on image content:
        an unusable image gives 8 invalid edges with status BAD_IMAGE and resets the tracking."""
        cfg = self.config
        img, _why = prepare_image(image, self.width, self.height)
        if img is None:
            self._tracking[:] = False
            return EdgeSet.invalid(EdgeStatus.BAD_IMAGE)
        flat = img.reshape(-1)
        tracked = self._tracking.copy()
        lines, feet = self._lines, self._feet
        exp_width, exp_angle = self._exp_width, self._exp_angle
        status = np.full((4, 2), int(EdgeStatus.NO_PREDICTION), dtype=np.int64)
        init = np.zeros(4, dtype=bool)
        pred = None
        if prediction is not None:  # the same Prediction object again (joints unchanged): same use of it
            memo = self._pred_memo
            pred = memo[1] if memo is not None and memo[0] is prediction else self._predicted(prediction)
            self._pred_memo = (prediction, pred)
        if pred is not None:
            exp_width, exp_angle = pred.width, pred.angle
            move = self._prev is not None and bool(tracked.any())  # move with the prediction
            prev_feet = self._prev.feet if move else pred.feet
            lines, feet, gap = self._follow(lines, feet, pred, prev_feet, move)
            init = pred.usable & ~(tracked & (gap <= cfg.max_prediction_gap))
            tracked &= pred.usable & ~init
            status[~pred.usable] = int(EdgeStatus.DEGENERATE)
            status[~pred.in_image] = int(EdgeStatus.OUT_OF_IMAGE)
        self._prev = pred
        self._occluders = None if pred is None else pred.occluders
        initialised = np.zeros(4, dtype=bool)
        unpublished = np.zeros(4, dtype=bool)  # tracked legs reported invalid (closure check)
        res: _Pass | None = None
        for attempt in range(2):
            if init.any() and pred is not None:
                idx = np.flatnonzero(init)
                twin = None if prediction.twin_ends is None else twin_prediction(
                    prediction.twin_ends[idx], prediction.radius, self.K)  # the bar not observed (init_search)
                o_lines, o_ends, found = init_search(
                    img.astype(np.float32, copy=False), pred.lines[idx], pred.ends[idx], cfg, twin
                )
                status[idx[~found]] = int(EdgeStatus.NOT_FOUND)
                ok_idx = idx[found]
                lines = lines.copy()
                feet = feet.copy()
                lines[ok_idx] = o_lines[found]
                feet[ok_idx] = _feet(o_lines[found], o_ends[found])
                initialised[idx] = True
            fresh = init & initialised & (status[:, 0] != int(EdgeStatus.NOT_FOUND))
            todo = tracked | fresh
            if not todo.any():
                break
            # Two passes, each fit started from the consensus of its sites (a function of the sites
            # alone): the first without rim refinement, the second from the first's lines with the
            # rim levels the first measured on this image. The lines are then a function of the image
            # and the prediction (the sites are placed from it, _anchor), not of the search origin
            # nor of the levels of earlier frames (issue 19: a goal taught from a fresh start must
            # be the goal reached after any approach).
            new = self._moving_edges(flat, lines, self._anchor(lines, feet, pred), None, from_origin=False)
            rim2 = None
            if cfg.rim_refine:
                rim2 = np.where(np.isfinite(new.rim), new.rim, self._rim.reshape(8))
                rim2 = rim2 if np.isfinite(rim2).any() else None
            lines2 = new.lines.reshape(4, 2, 3)
            feet2 = self._anchor(lines2, new.feet.reshape(4, 2, 2, 2), pred)
            new = self._moving_edges(flat, lines2, feet2, rim2, from_origin=False)
            if cfg.refine and self.distortion is None:
                new = self._refine(flat, new, todo)
            res = new if res is None else _select(todo, new, res)
            valid, st = self._check_legs(res, exp_width, exp_angle, labels=initialised.any())
            off_arm, off_closure = self._joints_disagree(res, todo & valid[:, 0], prediction)
            bad = off_arm | off_closure
            if bad.any():
                valid[bad] = False
                st[bad] = int(EdgeStatus.JOINTS_DISAGREE)
            status = np.where(todo[:, None], st, status)
            # Edges at the arm end but with a poor direction (closure only) are on the leg: reported
            # invalid, still tracked (a re-initialisation would find the same edges).
            unpublished = np.where(todo, off_closure & ~off_arm, unpublished)
            tracked = todo & (valid[:, 0] | unpublished)
            # A leg that was tracked (not just initialised) and failed is re-initialised at once.
            init = (todo & ~tracked & ~initialised) if (pred is not None and attempt == 0) else np.zeros(4, dtype=bool)
            init &= pred.usable if pred is not None else init
            if not init.any():
                break
        if res is None:  # nothing was tracked
            self._tracking = np.zeros(4, dtype=bool)
            out = EdgeSet.invalid(EdgeStatus.NO_PREDICTION)
            out.status = status
            out.initialised = initialised
            return out
        ok = tracked
        valid = np.repeat((ok & ~unpublished)[:, None], 2, axis=1)
        out_lines = res.lines.reshape(4, 2, 3)
        out_feet = res.feet.reshape(4, 2, 2, 2)
        self._tracking = ok
        residual = res.residual.reshape(4, 2)
        p_n, c_n, finite = self._outputs(out_lines, out_feet, ok, res.rim.reshape(4, 2), residual)
        if unpublished.any():
            p_n, c_n = np.where(valid[..., None], p_n, 0.0), np.where(valid[..., None], c_n, 0.0)
        if pred is None:
            if ok.any():
                w, _ = _width(out_lines, out_feet)
                self._exp_width = np.where(ok, w, self._exp_width)
                self._exp_angle = np.where(ok, _pair_angle(out_lines), self._exp_angle)
        else:
            self._exp_width, self._exp_angle = pred.width, pred.angle
        M = int(cfg.samples_per_edge)
        out = EdgeSet(
            normal_pixel=p_n,
            normal_camera=c_n,
            residual=residual,
            num_samples=res.count.reshape(4, 2),
            valid=valid,
            status=status,
            segments=res.segments.reshape(4, 2, 2, 2),
            initialised=initialised,
            samples=None if res.samples is None else res.samples.reshape(4, 2, M, 2),
            sample_state=None if res.state is None else res.state.reshape(4, 2, M),
        )
        return out if finite else out.sanitised()

    # ------------------------------------------------------------------------------------------
    def _refine(self, flat: np.ndarray, res: _Pass, legs: np.ndarray) -> _Pass:
        """The pass with the lines of the legs ``legs`` refined by coverage integration
        (:mod:`par4_vision.refine`), their feet and segments moved onto the refined lines."""
        lines = np.ascontiguousarray(res.lines, dtype=np.float64)
        segs = np.ascontiguousarray(res.segments, dtype=np.float64)
        new, _refined, _w, _rms = refine_lines(flat, self.width, self.height, lines, segs, np.repeat(legs, 2),
                                               DEFAULT_REFINE)  # fmt: skip

        def onto(p: np.ndarray) -> np.ndarray:
            d = np.einsum("ek,ejk->ej", new[:, :2], p) + new[:, 2:3]
            return p - d[..., None] * new[:, None, :2]

        return _Pass(lines=new, feet=onto(res.feet), residual=res.residual, count=res.count, samples=res.samples,
                     state=res.state, segments=onto(res.segments), rim=res.rim)

    def _predicted(self, prediction: Prediction) -> _Predicted:
        cfg = self.config
        lines, ends, feet, width, angle, length, finite = self._prediction_geometry(prediction)
        # Fraction of the axis inside the image, with room for the profiles (16 points; 1 when both
        # ends are inside, the image being convex).
        if self._box is None:
            m = cfg.search_range * 1.5 + cfg.window_outer + 2.0
            self._box = np.array([m, m]), np.array([self.width - 1 - m, self.height - 1 - m])
        lo, hi = self._box
        in_image = finite & np.asarray(prediction.in_front, dtype=bool)
        if not ((ends >= lo) & (ends <= hi)).all():  # else inside = 1 >= min_in_image for every leg
            t = np.linspace(0.0, 1.0, 16)[None, :, None]
            pts = ends[:, 0:1] + t * (ends[:, 1:2] - ends[:, 0:1])
            inside = ((pts >= lo) & (pts <= hi)).all(axis=-1).mean(axis=1)
            in_image &= inside >= cfg.min_in_image
        elongated = (width > 1.0) & (length > cfg.min_elongation * width)
        occluders = None
        parts = prediction.parts if cfg.part_ramp > 0.0 and prediction.axis_ends is not None else None
        if parts is not None:
            occluders = projected_parts(self.K, prediction.axis_ends, prediction.radius, parts[0], parts[1],
                                        cfg.part_radius_default)
        return _Predicted(
            lines=lines,
            ends=ends,
            feet=feet,
            width=width,
            angle=angle,
            usable=in_image & elongated,
            in_image=in_image,
            occluders=occluders,
        )

    def _prediction_geometry(self, prediction: Prediction) -> tuple:
        """The predicted edges as the tracker holds lines (kernels.predicted_geometry): -> unit lines
        (4, 2, 3), axis ends (4, 2, 2), feet (4, 2, 2, 2), width (4,) [px], angle (4,) [rad], length
        (4,) [px], finite (4,) bool (a non-finite leg's lines and ends are zeros)."""
        return predicted_geometry(
            np.ascontiguousarray(prediction.n_pixel, dtype=np.float64),
            np.ascontiguousarray(prediction.ends, dtype=np.float64),
        )

    def _follow(
        self, lines: np.ndarray, feet: np.ndarray, pred: _Predicted, prev_feet: np.ndarray, move: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step 1, the search origin: -> lines (4, 2, 3), feet (4, 2, 2, 2), gap (4,) [px] (kernels.follow)."""
        return follow(lines, feet, pred.lines, pred.feet, prev_feet, move)

    def _joints_disagree(
        self, res: _Pass, legs: np.ndarray, prediction: Prediction | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(4,) bool each: the legs ``legs`` whose pair of edges misses the arm end the joints give
        (then on another feature: re-initialised), and those at the arm end whose direction misses
        the ball joint (closure) beyond the configured errors (:mod:`par4_vision.consistency`);
        none without a prediction that carries the axis ends."""
        none = np.zeros(4, dtype=bool)
        if prediction is None or prediction.axis_ends is None or not legs.any():
            return none, none
        # legs that passed the leg check (two distinct edges), compiled (predict_kernels.joint_errors)
        ends = np.ascontiguousarray(prediction.axis_ends, dtype=np.float64)
        arm, closure = joint_errors(res.lines.reshape(4, 2, 3), self.K, ends, float(prediction.radius), legs)
        cfg = self.config
        off_arm = legs & ~(arm <= cfg.max_arm_error)  # NaN fails
        off_closure = legs & ~(closure <= cfg.max_closure_error) & ~off_arm
        # Beyond the fixed limit, the noise of this frame may explain it: the servo's closure check
        # allows the same statistic (par4_description.fit_noise), so a direction kept here is not
        # one the servo refuses with the whole frame.
        if off_closure.any() and cfg.closure_sigmas > 0.0:
            sigma = closure_sigma(res.lines.reshape(4, 2, 3), res.segments.reshape(4, 2, 2, 2),
                                  res.residual.reshape(4, 2), res.count.reshape(4, 2), self.K, ends)
            # at most twice the fixed limit: edges too poor to bound the direction are not a licence
            # nor is a spread nothing is known of (inf: the fixed limit alone)
            allowed = np.where(np.isfinite(sigma), np.minimum(cfg.closure_sigmas * sigma, 2.0 * cfg.max_closure_error),
                               0.0)
            off_closure &= ~(closure <= allowed)
        return off_arm, off_closure

    def _anchor(self, lines: np.ndarray, feet: np.ndarray, pred: _Predicted | None) -> np.ndarray:
        """The feet the sites are spread between: with a prediction, its feet moved onto each edge's
        search-origin line along the edge's search direction (kernels.anchor_feet), so that the image
        rows or columns searched depend on the image and the prediction only, not on the history of
        the tracking (a site moved by one row gives another sub-pixel phase, and on a short or
        partly occluded edge another line); without one, ``feet`` (carried from frame to frame)."""
        return feet if pred is None else anchor_feet(np.ascontiguousarray(lines), pred.feet)

    def _outputs(
        self, lines: np.ndarray, feet: np.ndarray, ok: np.ndarray, rim: np.ndarray, residual: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """The published normals p_n, c_n (4, 2, 3) of the legs ``ok`` and whether every published
        number is finite; keeps the lines, feet and rim levels for the next frame (kernels.outputs)."""
        p_n, c_n, self._lines, self._feet, self._rim, finite = outputs(
            lines, feet, ok, rim, self._lines, self._feet, self._rim, residual, self.K
        )
        return p_n, c_n, finite

    def _moving_edges(
        self,
        flat: np.ndarray,
        lines: np.ndarray,
        feet: np.ndarray,
        rim: np.ndarray | None = None,
        from_origin: bool = True,
    ) -> _Pass:
        """One pass over the 4 legs: lines (4, 2, 3), feet (4, 2, 2, 2), rim (8,) levels or None,
        from_origin: first robust weights from the search origin (else from a consensus) -> E = 8 edges."""
        rim_f, rim_f32 = rim_args(rim, 8)
        prior = self._site_prior(feet)
        if self.distortion is not None:
            return self._moving_edges_distorted(flat, lines, feet, rim_f, rim_f32, from_origin, prior)
        kernel = moving_edges_blended if self.config.row_blend else moving_edges
        new, new_feet, residual, count, pts, state, seg, rim_level = kernel(
            flat,
            self.width,
            self.height,
            np.ascontiguousarray(lines.reshape(8, 3)),
            np.ascontiguousarray(feet.reshape(8, 2, 2)),
            self._t,
            self._t_ends,
            rim_f,
            rim_f32,
            bool(from_origin),
            self._settings,
            prior,
        )
        return self._pass(new, new_feet, residual, count, pts, state, seg, rim_level)

    def _site_prior(self, feet: np.ndarray) -> np.ndarray:
        """(8, M) weights of the sites spread between ``feet`` (4, 2, 2, 2) in their edges' fits: from
        the occluders predicted for this frame (:func:`par4_vision.occluders.site_weights`), else ones."""
        occ = self._occluders
        if occ is None:
            return self._no_prior
        cfg = self.config
        w = site_weights(np.ascontiguousarray(feet.reshape(8, 2, 2), dtype=np.float64), self._t, _LEG_OF_EDGE,
                         occ[0], occ[1], occ[2], float(cfg.part_margin), float(cfg.part_ramp))
        # An edge mostly over or near other parts (a leg seen along its own arm) would keep too few
        # sites to be valid: as the weights' sum falls from 1.5 to 0.75 times min_samples, they blend
        # linearly into the plain fit's (continuous in the pose, as the weights themselves).
        n = float(cfg.min_samples)
        blend = np.clip((1.5 * n - w.sum(axis=1)) / (0.75 * n), 0.0, 1.0)[:, None]
        return w + blend * (1.0 - w)

    def _pass(self, lines, feet, residual, count, pts, state, segments, rim) -> _Pass:
        """A pass's outputs (the sample points and states kept for diagnostics only)."""
        return _Pass(lines=lines, feet=feet, residual=residual, count=count,
                     samples=pts if self.diagnostics else None, state=state if self.diagnostics else None,
                     segments=segments, rim=rim)

    def _moving_edges_distorted(
        self, flat: np.ndarray, lines: np.ndarray, feet: np.ndarray, rim: np.ndarray, rim_f32: bool, from_origin: bool,
        prior: np.ndarray,
    ) -> _Pass:
        """A pass through a distorting lens: the lines and feet are in undistorted pixels (where a
        cylinder's silhouette is straight), the sites are searched in the image at their distorted
        places, the edge points found are undistorted and fitted there (model.md, "A world unlike
        the model"). The search direction is the undistorted line's normal: the lens turns it by
        well under a degree over a leg, which the row/column search does not notice."""
        ln = np.ascontiguousarray(lines.reshape(8, 3), dtype=np.float64)
        ln = ln / np.maximum(np.hypot(ln[:, 0], ln[:, 1]), 1e-300)[:, None]
        ft = np.ascontiguousarray(feet.reshape(8, 2, 2), dtype=np.float64)
        sites = ft[:, :1] + self._t[None, :, None] * (ft[:, 1:] - ft[:, :1])  # (8, M, 2) undistorted
        sites_d = self._distort_pixels(sites)
        pts_d, contrast, found, inside, rim_value, rim_ok, _sh = search_sites(
            flat, self.width, self.height, ln, np.ascontiguousarray(sites_d), rim, rim_f32, self._settings.search
        )
        pts = self._undistort_pixels(pts_d)
        ok = np.isfinite(pts).all(axis=-1)
        pts = np.where(ok[..., None], pts, sites)
        new, new_feet, residual, count, pts, state, seg, rim_level = finish_pass(
            np.ascontiguousarray(pts), contrast, found & ok, inside, rim_value, rim_ok & ok, ln, ft, self._t_ends,
            bool(from_origin), self._settings.fit, prior,
        )
        return self._pass(new, new_feet, residual, count, pts, state, seg, rim_level)

    def _distort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted pixels (..., 2) -> where the lens puts them in the image (par4_description.distortion)."""
        xy = (uv @ self.K_inv[:2, :2].T) + self.K_inv[:2, 2]
        return distort(xy, self.distortion) @ self.K[:2, :2].T + self.K[:2, 2]

    def _undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Image pixels (..., 2) -> undistorted pixels (NaN where the inversion fails)."""
        xy = (uv @ self.K_inv[:2, :2].T) + self.K_inv[:2, 2]
        return undistort(xy, self.distortion) @ self.K[:2, :2].T + self.K[:2, 2]

    def _check_legs(
        self, res: _Pass, exp_width: np.ndarray, exp_angle: np.ndarray, labels: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per-edge then per-leg validity: -> valid (4, 2) bool (same for both edges), status (4, 2).

        labels: also check the label rule (needed after an initialisation; a tracked leg keeps the
        sides of its edges, the fits being oriented by the previous lines)."""
        cfg = self.config
        leg_ok, st = check_legs(
            res.count.reshape(4, 2),
            res.residual.reshape(4, 2),
            res.lines.reshape(4, 2, 3),
            res.feet.reshape(4, 2, 2, 2),
            np.ascontiguousarray(exp_width, dtype=np.float64),
            np.ascontiguousarray(exp_angle, dtype=np.float64),
            bool(labels),
            self.K,
            self.K_inv,
            int(cfg.min_samples),
            float(cfg.max_residual),
            float(cfg.width_tolerance),
            math.radians(cfg.max_angle_error_deg),
        )
        return np.repeat(leg_ok[:, None], 2, axis=1), st


def _select(mask: np.ndarray, a: _Pass, b: _Pass) -> _Pass:
    """Per leg (mask (4,)): the results of ``a`` where True, of ``b`` elsewhere."""
    e = np.repeat(mask, 2)
    out = {}
    for name in ("lines", "feet", "residual", "count", "samples", "state", "segments", "rim"):
        x, y = getattr(a, name), getattr(b, name)
        out[name] = None if x is None or y is None else np.where(e.reshape((8,) + (1,) * (x.ndim - 1)), x, y)
    return _Pass(**out)
