"""Configuration of the control core (plain dataclass, validated; no ROS).

The node's parameter schema (:mod:`par4_servo.node_params`) maps one to one onto these fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from par4_description.params import ParamError

__all__ = ["FEATURE_SPACES", "INTERACTIONS", "WEIGHT_RATIO", "ServoConfig", "adaptive_gain"]

FEATURE_SPACES = ("camera", "pixel")
INTERACTIONS = ("current", "desired", "mean")
# edge_weighting: no edge weighs more than this many times the median one (an edge whose fit
# explains next to nothing does not take the law over)
WEIGHT_RATIO = 10.0


def adaptive_gain(x: float, gain_zero: float, gain_inf: float, gain_slope: float) -> float:
    """ViSP's adaptive gain (vpAdaptiveGain): lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf.

    x = ||e|| >= 0; lambda(0) = gain_zero, lambda(inf) = gain_inf, d lambda / dx (0) = -gain_slope.
    gain_zero == gain_inf gives the constant gain.
    """
    a = gain_zero - gain_inf
    if a == 0.0:
        return gain_inf
    return a * math.exp(-gain_slope * x / a) + gain_inf


@dataclass(frozen=True)
class ServoConfig:
    """Control-core options. Units: gains [1/s], velocities [rad/s], times [s], angles [rad].

    feature_space: "camera" (normalised normals c_n, cL) or "pixel" (p_n, pL, as printed in the seed).
    interaction: where N is evaluated: "current" features, "desired" features (constant per goal),
    or "mean" ((L + L*) / 2, as ViSP's MEAN).
    rough_edge_ratio: only an edge whose fit explains over this many times the median edge's normal
    error is weighted down, by that ratio (at most WEIGHT_RATIO); the others weigh 1 (0: off).
    edge_weighting: the rows of N and e of each edge weighted by the inverse of the spread its fit
    residuals explain (:func:`par4_servo.edge_noise.normal_sigma`), V = -lambda (W N)+ W e: a weighted
    least-squares twist that trusts short or poorly fitted edges less; the weights within a ratio of
    ``WEIGHT_RATIO``; unweighted when the residuals are not given or explain nothing.
    gain: constant lambda, used when adaptive is False.
    adaptive: use :func:`adaptive_gain` on ||e_c|| (the camera-space error, whatever the feature space).
    convergence_threshold: ||e_c|| below which the servo declares converged and holds; it resumes
    above ``resume_factor`` times it.
    max_joint_velocity: saturation; all four scaled by the same factor (direction kept).
    joint_limits: (min, max) of every q_i [rad]; joint_limit_horizon: a command never brings a joint
    past its limit within this time (the longest a command may be applied before the watchdog).
    cond_slowdown, cond_halt: cond(N) where the command starts to be scaled down / is zero.
    yu_slowdown, yu_halt: min_i |y_pi . u_i| (D_inv's denominator / l) where the same happens.
    max_closure_error: a cycle is refused when the measured leg directions disagree with the joints
    by more than this [m]: max_i |A_i1 B_i1(q, X_meas) - L u_i|, the mismatch of a ball joint;
    closure_sigmas: beyond it, a leg passes when its closure is within this many times what its
    edges' fit residuals explain, never beyond twice max_closure_error nor the robot file's
    hardware_limits.max_closure_error (0: the fixed limit alone;
    without residuals too; :func:`par4_servo.checks.closure_problem`); edge_sample_span: the
    fraction of a leg's image the vision spreads an edge's samples over (that spread's extent).
    goal_max_closure_error: a goal's edges (captured, from a file or a topic) may disagree with its
    joints by this much [m]; 0: max_closure_error (:attr:`goal_closure`).
    goal_max_spread_ratio: a captured goal's leg 2 or 3 with an edge whose fit explains over this many
    times the median edge's normal error is left out of s* (:func:`par4_servo.goal.rough_legs`); 0: never.
    unit_tolerance: |1 - |n|| allowed for a valid normal; spaces_tolerance: allowed |c_n - K^T p_n / |K^T p_n||.
    """

    feature_space: str = "camera"
    interaction: str = "mean"
    edge_weighting: bool = False
    rough_edge_ratio: float = 0.0
    gain: float = 1.0
    adaptive: bool = True
    gain_zero: float = 4.0
    gain_inf: float = 1.0
    gain_slope: float = 30.0
    convergence_threshold: float = 1e-5
    resume_factor: float = 2.0
    max_joint_velocity: float = 1.0
    joint_limits: tuple[float, float] = (math.radians(-20.0), math.radians(90.0))
    joint_limit_horizon: float = 0.05
    cond_slowdown: float = 1e3
    cond_halt: float = 1e4
    yu_slowdown: float = 0.1
    yu_halt: float = 0.02
    max_closure_error: float = 0.03
    closure_sigmas: float = 6.0
    goal_max_closure_error: float = 0.0
    goal_max_spread_ratio: float = 0.0
    edge_sample_span: float = 0.8
    unit_tolerance: float = 1e-6
    spaces_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ParamError(f.name, f"must be finite, got {v!r}")
        if self.feature_space not in FEATURE_SPACES:
            raise ParamError("feature_space", f"one of {FEATURE_SPACES}, got {self.feature_space!r}")
        if self.interaction not in INTERACTIONS:
            raise ParamError("interaction", f"one of {INTERACTIONS}, got {self.interaction!r}")
        for key in ("gain", "gain_inf", "max_joint_velocity", "joint_limit_horizon", "convergence_threshold",
                    "max_closure_error", "unit_tolerance", "spaces_tolerance"):
            if not getattr(self, key) > 0.0:
                raise ParamError(key, f"must be > 0, got {getattr(self, key)!r}")
        if not self.gain_zero >= self.gain_inf:
            raise ParamError("gain_zero", f"must be >= gain_inf ({self.gain_inf}), got {self.gain_zero}")
        if not self.gain_slope >= 0.0:
            raise ParamError("gain_slope", f"must be >= 0, got {self.gain_slope}")
        if not self.closure_sigmas >= 0.0:
            raise ParamError("closure_sigmas", f"must be >= 0, got {self.closure_sigmas!r}")
        if not self.goal_max_closure_error >= 0.0:
            raise ParamError("goal_max_closure_error", f"must be >= 0, got {self.goal_max_closure_error!r}")
        if not (self.rough_edge_ratio == 0.0 or self.rough_edge_ratio >= 1.0):
            raise ParamError("rough_edge_ratio", f"must be 0 or >= 1, got {self.rough_edge_ratio!r}")
        if not self.goal_max_spread_ratio >= 0.0:
            raise ParamError("goal_max_spread_ratio", f"must be >= 0, got {self.goal_max_spread_ratio!r}")
        if not 0.0 < self.edge_sample_span <= 1.0:
            raise ParamError("edge_sample_span", f"must be in (0, 1], got {self.edge_sample_span!r}")
        if not self.resume_factor >= 1.0:
            raise ParamError("resume_factor", f"must be >= 1, got {self.resume_factor}")
        if not 1.0 <= self.cond_slowdown < self.cond_halt:
            raise ParamError("cond_slowdown", f"need 1 <= cond_slowdown < cond_halt, got {self.cond_slowdown}, "
                              f"{self.cond_halt}")
        if not 0.0 <= self.yu_halt < self.yu_slowdown <= 1.0:
            raise ParamError("yu_slowdown", f"need 0 <= yu_halt < yu_slowdown <= 1, got {self.yu_halt}, "
                              f"{self.yu_slowdown}")
        lo, hi = (float(v) for v in self.joint_limits)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ParamError("joint_limits", f"need finite min < max, got {self.joint_limits}")
        object.__setattr__(self, "joint_limits", (lo, hi))

    def lambda_of(self, x: float) -> float:
        """The gain for an error norm x [1/s]."""
        if not self.adaptive:
            return self.gain
        return adaptive_gain(x, self.gain_zero, self.gain_inf, self.gain_slope)

    def with_(self, **changes: object) -> ServoConfig:
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    @property
    def goal_closure(self) -> float:
        """The closure a goal's edges may show against its joints [m] (goal_from_edges' ``max_closure``)."""
        return self.goal_max_closure_error if self.goal_max_closure_error > 0.0 else self.max_closure_error

    @property
    def limits_array(self) -> np.ndarray:
        """ndarray(2): joint limits (min, max) [rad]."""
        return np.array(self.joint_limits)
