"""Tuning of the leg-edge tracker: one frozen dataclass, units in the comments, validated."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["TrackerConfig"]

_FLAGS = ("rim_refine", "rim_slope", "refine", "row_blend")


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings (defaults tuned on the nominal 640 x 480 renders, legs ~9-13 px wide).

    Moving edges: ``samples_per_edge`` sites per edge, evenly spread over the predicted extent
    minus ``end_margin`` (fraction of the length) at each end; each site searches the edge within
    ``search_range`` px of its line, along the pixel row or column through it; the sub-pixel
    centroid spans ``window_inner`` px towards the leg and ``window_outer`` px away from it (whole
    pixels); the peak is weighted by a Gaussian of ``search_prior`` px around the line (nearest
    edge preferred). A site is kept when its contrast (grey levels) is at least
    max(``min_contrast``, ``relative_contrast`` x the median contrast of its edge); with
    ``contrast_ramp`` > 0 its weight in the fit rises as a smoothstep from 0 at that threshold to
    1 at (1 + ``contrast_ramp``) x it, so that a site crossing the threshold does not turn its line
    by a step. With ``row_blend`` each site is searched on the two whole rows (columns) bracketing
    it and its point interpolated between them (:func:`par4_vision.kernels.moving_edges_blended`;
    not on the lens-distortion path): the sites then move continuously as the prediction moves.
    Both on by default: on the first 100 pairs of the convergence benchmark through images,
    noise-free, 83 reached against 75 without (docs/results.md, "Sites interpolated between rows").
    Robust fit: the first weights from a line by consensus (the candidate through two sites with
    the most sites within ``consensus_tolerance`` px; ``consensus_trigger`` px: the robust scale
    about the search origin above which a fit started from the origin switches to the consensus,
    for :func:`par4_vision.linefit.fit_lines` callers), then ``irls_iterations`` Tukey iterations
    (enough for the fit to forget its start: the lines then vary smoothly with the image), scale
    floor ``scale_floor`` px. An edge is
    valid with at least ``min_samples`` kept sites and an RMS residual <= ``max_residual`` px; a
    leg is valid when both edges are and they enclose it: width within ``width_tolerance``
    (relative) of the expected one and direction within ``max_angle_error_deg``.
    Initialisation: ``init_samples`` sites along the predicted axis, the leg's light band searched
    over +-``init_search_range`` px and +-``init_angle_range_deg`` (``init_angle_steps`` values);
    the leg must be at least ``min_in_image`` (fraction of its length) inside the image, and its
    image at least ``min_elongation`` times as long as it is wide (else DEGENERATE, seen end-on;
    measured on the 30-52 px legs of 25 nominal poses, sigma 8: 20 of 22 edges >= 30 px valid at
    0.094 px RMS, 0.21 px at worst, none wrong; with 4 -- the former rule -- 18).
    ``rim_slope``: on a leg whose grey level rises steeply from its silhouette towards its axis (a
    shaded cylinder without a flat rim), the rim refinement takes the level at each anti-aliased
    sample from that rise, measured on the leg (:mod:`par4_vision.sampling`); a flat rim (the default
    renders, also with a brighter part behind the leg) is unchanged. Shading without a flat rim at
    sigma 2: mean offset -0.10 px (without it -0.21), the renderer's ``shading`` 0.6: -0.20 px
    (-0.38) (docs/results.md, "Edge locator").
    ``refine``: each line refined after the passes by coverage integration along the pixel rows or
    columns it crosses (:mod:`par4_vision.refine`); off by default: on 97 pairs of the convergence
    benchmark it reaches 13 of the 47 that fail without it and loses 5 of 50 that reach without it,
    about even over the whole benchmark (docs/results.md, "Line refinement by coverage integration").
    ``max_prediction_gap`` px: a tracked edge farther than this from its prediction is re-initialised.
    Against the joints (a prediction from joints, :mod:`par4_vision.consistency`): a leg whose edges
    pass farther than ``max_arm_error`` m from the arm end A_i1 (|A . c_n + R|: on another feature)
    is invalid and re-initialised; one whose leg direction misses the ball joint by more than
    ``max_closure_error`` m (|A + L u - B|) is invalid and kept tracked (its edges are at the leg)
    when it also misses by more than ``closure_sigmas`` times what its edges' fit spread explains
    (:func:`par4_vision.consistency.closure_sigma`; 0: the fixed limit alone) or by more than
    twice ``max_closure_error``.
    The defaults are for a calibrated model: with sigma 8 noise the arm end is within 1.4 mm and the
    closure median 5 mm (99th percentile 25 mm), the twin leg of a parallelogram H = 100 mm away.
    A model that is not calibrated to the robot needs them wider: on the true edges of 20 worlds
    drawn at `par4 world`'s default magnitudes (100 poses) the arm end was up to 62 mm and the
    closure up to 45 mm off (``par4 demo --world`` sets 0.075 and 0.07 m, WORLD_CHECKS).
    Sites near the robot's other parts (:mod:`par4_vision.occluders`; a prediction from joints): with
    ``part_ramp`` > 0, a site's weight in its edge's fit is 0 on and within ``part_margin``
    px of the predicted outline of another part (an arm, a crossbar, the twin leg, another forearm,
    the nacelle) and rises smoothly to 1 over ``part_ramp`` px beyond; ``part_radius_default`` m is
    the radius assumed for the parts whose size the model does not give (all but the legs). Where
    the weights' sum on an edge falls from 1.5 to 0.75 ``min_samples`` they blend into the plain
    fit's. Off by default: on the first 100 pairs of the convergence benchmark it brings 82 poses
    within the tolerance (78 without) but 73 runs are called reached (75): the residuals, and with
    them the servo's settle floor, fall (docs/results.md, "Sites weighted by their distance").
    """

    samples_per_edge: int = 64
    search_range: float = 5.0  # [px]
    window_inner: float = 1.0  # [px]
    window_outer: float = 2.0  # [px]
    search_prior: float = 2.5  # [px], 0: none
    rim_refine: bool = True
    rim_slope: bool = True
    refine: bool = False  # coverage refinement of each line after the passes (par4_vision.refine)
    row_blend: bool = True  # each site interpolated between the two rows (columns) bracketing it
    end_margin: float = 0.1  # [fraction of the edge length]
    min_contrast: float = 20.0  # [grey levels]
    relative_contrast: float = 0.5  # [-]
    contrast_ramp: float = 0.3  # [-] (0: a site at or above the threshold has its full weight)
    irls_iterations: int = 5
    consensus_tolerance: float = 0.5  # [px]
    consensus_trigger: float = 0.3  # [px]
    scale_floor: float = 0.07  # [px]
    min_samples: int = 16
    max_residual: float = 1.0  # [px]
    width_tolerance: float = 0.35  # [-]
    max_angle_error_deg: float = 3.0  # [deg]
    init_samples: int = 32
    init_search_range: float = 20.0  # [px]
    init_angle_range_deg: float = 3.0  # [deg]
    init_angle_steps: int = 7
    min_in_image: float = 0.3  # [fraction of the leg length]
    min_elongation: float = 2.0  # [-]
    max_prediction_gap: float = 15.0  # [px]
    max_arm_error: float = 0.04  # [m]
    max_closure_error: float = 0.028  # [m]
    closure_sigmas: float = 6.0  # [-] (0: the fixed limit alone)
    part_ramp: float = 0.0  # [px] (0: sites not weighted by the parts near them)
    part_margin: float = 2.0  # [px]
    part_radius_default: float = 0.015  # [m]

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _FLAGS:
                if not isinstance(v, bool):
                    raise ValueError(f"tracker.{f.name}: expected true or false, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"tracker.{f.name}: expected a finite number, got {v!r}")
        positive_int = ("samples_per_edge", "min_samples", "init_samples", "init_angle_steps")
        for name in positive_int:
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"tracker.{name}: expected an integer >= 1, got {v!r}")
        if self.irls_iterations < 0 or int(self.irls_iterations) != self.irls_iterations:
            raise ValueError(f"tracker.irls_iterations: expected an integer >= 0, got {self.irls_iterations!r}")
        positive = (
            "search_range",
            "window_inner",
            "window_outer",
            "min_contrast",
            "scale_floor",
            "consensus_tolerance",
            "consensus_trigger",
            "max_residual",
            "width_tolerance",
            "max_angle_error_deg",
            "init_search_range",
            "max_prediction_gap",
            "max_arm_error",
            "max_closure_error",
            "min_elongation",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"tracker.{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("end_margin",):
            if not 0.0 <= getattr(self, name) < 0.5:
                raise ValueError(f"tracker.{name}: must be in [0, 0.5), got {getattr(self, name)!r}")
        for name in ("relative_contrast", "min_in_image"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"tracker.{name}: must be in [0, 1], got {getattr(self, name)!r}")
        if not self.contrast_ramp >= 0.0:
            raise ValueError(f"tracker.contrast_ramp: must be >= 0, got {self.contrast_ramp!r}")
        if self.closure_sigmas < 0.0:
            raise ValueError(f"tracker.closure_sigmas: must be >= 0, got {self.closure_sigmas!r}")
        for name in ("part_ramp", "part_margin", "part_radius_default"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"tracker.{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.search_prior < 0.0:
            raise ValueError(f"tracker.search_prior: must be >= 0, got {self.search_prior!r}")
        if self.init_angle_range_deg < 0.0:
            raise ValueError(f"tracker.init_angle_range_deg: must be >= 0, got {self.init_angle_range_deg!r}")
        if self.min_samples > self.samples_per_edge:
            raise ValueError(
                f"tracker.min_samples: must be <= samples_per_edge ({self.samples_per_edge}), got {self.min_samples}"
            )
