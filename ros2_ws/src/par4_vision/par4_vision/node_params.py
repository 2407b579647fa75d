"""The vision node's parameter schema, in one place (no rclpy import: the node turns it into descriptors).

Besides these, the node declares ``params_file`` and every key of the robot/camera parameter file
(:func:`par4_runtime.node_params.declare_model_parameters`). Tracker settings are exposed as
``tracker.<field>`` of :class:`par4_vision.config.TrackerConfig` and validated by it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from par4_runtime.param_spec import ParamSpec, non_negative, one_of, positive

from .config import TrackerConfig

__all__ = ["NODE_PARAMS", "TRACKER_PREFIX", "tracker_specs", "all_specs", "validate", "tracker_config"]

TRACKER_PREFIX = "tracker."
IMAGE_QOS = ("reliable", "sensor_data")
QUEUE_POLICIES = ("every", "newest")


def _depth(v: Any) -> str | None:
    return None if 1 <= v <= 1000 else "must be an integer in [1, 1000]"


NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("debug_image", False, "publish vision/debug_image (bgr8) with the edges drawn [bool]"),
    ParamSpec("debug_samples", False, "draw the moving-edge sites in the debug image (slower tracking) [bool]"),
    ParamSpec(
        "max_joint_state_age",
        0.5,
        "joint state older than this before the image stamp is not used for the prediction [s]",
        positive,
    ),
    ParamSpec(
        "camera_info_timeout",
        0.5,
        "how long an image waits for the first camera_info before it is answered invalid [s]",
        non_negative,
    ),
    ParamSpec("qos_depth", 10, "depth of the reliable subscriptions and publishers [messages]", _depth, read_only=True),
    ParamSpec(
        "image_queue_depth",
        32,
        "images held while one is processed: every image is answered, in order, through a burst of up to this "
        "many (the camera's frames after a stall of the host); 1: the newest only, an image not taken in time "
        "is replaced by the next one and never delays later answers [messages]",
        _depth,
        read_only=True,
    ),
    ParamSpec(
        "max_image_age",
        0.0,
        "realtime: an image older than this by its stamp against the node's clock when the vision gets to "
        "it is skipped (counted, not answered), so a vision that falls behind answers the newest frames and "
        "its latency stays bounded; 0: answer every image (lockstep, bag replays) [s]",
        non_negative,
    ),
    ParamSpec(
        "queue_policy",
        "every",
        "'every': each image is answered, in order (lockstep, bag replays); 'newest' (realtime): when the "
        "vision gets to an image it takes every image waiting and answers the newest only, the others "
        "counted as skipped, so its answers lag the camera by at most about one image's processing "
        "when it cannot keep up",
        one_of(QUEUE_POLICIES),
    ),
    ParamSpec(
        "max_image_age_periods",
        0.0,
        "realtime: also skip (counted) an image older than the freshest images' age (the least over the "
        "last 64 taken: exposure to publish and transport, which skipping cannot shorten) plus this many "
        "camera periods (measured from the image stamps), the smaller bound of the two applying; 0: off "
        "[periods]",
        non_negative,
    ),
    ParamSpec("log_throttle", 2.0, "minimum period between two repeated warnings [s]", positive),
    ParamSpec(
        "image_qos",
        "reliable",
        "QoS of the image subscription: 'reliable' (the simulator; lockstep needs every frame) or "
        "'sensor_data' (best effort, as camera drivers publish with rclpy's qos_profile_sensor_data: it "
        "also receives from a reliable publisher, but a frame lost on the way is not resent)",
        one_of(IMAGE_QOS),
        read_only=True,
    ),
)

_TRACKER_DOC = {
    "samples_per_edge": "moving-edge sites per edge [count]",
    "search_range": "largest distance of an edge from its search origin (previous or predicted line) [px]",
    "window_inner": "extent of the sub-pixel centroid window towards the leg [px]",
    "window_outer": "extent of the sub-pixel centroid window away from the leg [px]",
    "rim_refine": "refine each site with the leg's grey level at its silhouette, measured on the leg [bool]",
    "rim_slope": "that grey level follows the leg's shading where it rises steeply from the silhouette [bool]",
    "refine": "refine each line by coverage integration along pixel rows or columns after the sites' fit [bool]",
    "search_prior": "sigma of the preference for the edge nearest the origin along the normal (0: none) [px]",
    "row_blend": "each site's edge point is interpolated between the two whole rows (columns) that bracket it, "
                 "so that it moves continuously with the prediction (no lens distortion only) [bool]",
    "end_margin": "part of the edge left out at each end [fraction of its length]",
    "min_contrast": "minimum edge contrast of a site and of the initial search [grey levels]",
    "relative_contrast": "a site needs this fraction of its edge's median contrast [-]",
    "contrast_ramp": "a site's fit weight rises smoothly from 0 at its contrast threshold to 1 at (1 + this) "
                     "times it (0: full weight at the threshold) [-]",
    "irls_iterations": "Tukey IRLS iterations of the line fit [count]",
    "scale_floor": "smallest robust scale of the fit residuals [px]",
    "consensus_tolerance": "inlier distance of the consensus start of the line fit [px]",
    "consensus_trigger": "robust scale about the search origin above which the fit starts by consensus [px]",
    "min_samples": "kept sites needed for a valid edge [count]",
    "max_residual": "largest RMS fit residual of a valid edge [px]",
    "width_tolerance": "allowed relative error of the leg width between its edges [-]",
    "max_angle_error_deg": "allowed error of the angle between a leg's two edges [deg]",
    "init_samples": "sites along the predicted axis of the initial search [count]",
    "init_search_range": "initial search across the predicted axis, each side [px]",
    "init_angle_range_deg": "initial search over the leg direction, each side [deg]",
    "init_angle_steps": "directions tried by the initial search [count]",
    "min_in_image": "fraction of the predicted leg inside the image to track it [-]",
    "min_elongation": "a leg whose image is shorter than this times its width is seen end-on, not tracked [-]",
    "max_prediction_gap": "a tracked edge farther than this from its prediction is re-initialised [px]",
    "max_arm_error": "a leg whose edges pass farther than this from the arm end the joints give is invalid [m]",
    "max_closure_error": "a leg whose direction from its edges misses the predicted ball joint by more is invalid [m]",
    "closure_sigmas": "a leg beyond max_closure_error is invalid only when also by more than this many times "
                      "what its edges' fit spread explains, or by more than twice max_closure_error (0: the "
                      "fixed limit alone) [-]",
    "part_ramp": "a site's weight in its edge's fit rises from 0 to 1 over this distance beyond part_margin "
                 "from the predicted outline of another part of the robot (0: sites not weighted so) [px]",
    "part_margin": "a site this near the predicted outline of another part of the robot, or on it, has weight "
                   "0 (with part_ramp > 0) [px]",
    "part_radius_default": "radius assumed for the parts whose size the model does not give (arms, crossbars, "
                           "nacelle) in those outlines [m]",
}


def tracker_specs() -> tuple[ParamSpec, ...]:
    """``tracker.<field>`` parameters with the defaults of :class:`TrackerConfig`."""
    default = TrackerConfig()
    return tuple(
        ParamSpec(TRACKER_PREFIX + f.name, getattr(default, f.name), _TRACKER_DOC[f.name])
        for f in fields(TrackerConfig)
    )


def all_specs() -> tuple[ParamSpec, ...]:
    return NODE_PARAMS + tracker_specs()


def tracker_config(values: Mapping[str, Any]) -> TrackerConfig:
    """TrackerConfig from {'tracker.<field>': value} (missing fields keep their defaults); ValueError if invalid."""
    kw = {k[len(TRACKER_PREFIX) :]: v for k, v in values.items() if k.startswith(TRACKER_PREFIX)}
    return TrackerConfig(**kw)


def validate(values: Mapping[str, Any]) -> str | None:
    """Check a full set of node parameter values; return an error message or None."""
    for spec in NODE_PARAMS:
        if spec.name in values:
            _, err = spec.problem(values[spec.name])
            if err:
                return f"{spec.name}: {err} (got {values[spec.name]!r})"
    try:
        tracker_config(values)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return None
