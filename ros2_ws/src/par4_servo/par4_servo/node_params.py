"""The servo node's parameter schema: one place for name, default, units, validation (no rclpy).

The robot/camera model (``params_file`` and every key of it, including ``joint_limits_deg``) is
declared by :func:`par4_runtime.node_params.declare_model_parameters`; the entries below are
the servo's own. :func:`servo_config` turns validated values into a :class:`ServoConfig`.
Each entry is a :class:`par4_runtime.param_spec.ParamSpec` (its type is its default's: a float
parameter takes an integer, ``goal_pose`` is a list); a bad value is a ParamError naming it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from par4_description import names
from par4_description.params import Par4Params, ParamError
from par4_runtime.param_guard import LOCK_DESCRIPTION, LOCK_PARAMETER
from par4_runtime.param_spec import ParamSpec, non_negative, one_of, positive

from .checks import EDGE_CLOCKS, check_hardware_bounds
from .config import FEATURE_SPACES, INTERACTIONS, ServoConfig
from .outcome import OutcomeConfig

QUEUE_POLICIES = ("every", "newest")
GOAL_MAX_CLOSURE_ERROR = "goal_max_closure_error"  # par4 demo --world sets it (the model's error at the goal)

__all__ = ["GOAL_MAX_CLOSURE_ERROR", "QUEUE_POLICIES", "SCHEMA", "SCHEMA_BY_NAME", "servo_config",
           "goal_pose_from_param", "outcome_config"]


def _pose(v: Any) -> str | None:
    if v is None or len(v) == 0:
        return None
    if len(v) != 4:
        return "must be [] or [x, y, z, theta] (m, m, m, deg)"
    if not all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in v):
        return "must hold 4 finite numbers"
    return None


SCHEMA: tuple[ParamSpec, ...] = (
    # --- control law (seed eqs. 43-48) ---
    ParamSpec("feature_space", "camera", "edge normals servoed: 'camera' (normalised c_n, cL) or 'pixel' "
              "(p_n, pL as printed in the seed)", one_of(FEATURE_SPACES), group="law"),
    ParamSpec("interaction", "mean", "where N is evaluated: 'current' features (the seed's law), "
              "'desired' features, or 'mean' ((L + L*)/2, ViSP MEAN)", one_of(INTERACTIONS), group="law"),
    ParamSpec("edge_weighting", False, "weight each edge's rows of N and e by the inverse of the spread its "
              "fit residuals explain (weighted least squares, V = -lambda (W N)+ W e; weights within "
              "a ratio of 10; unweighted without residuals)", group="law"),
    ParamSpec("rough_edge_ratio", 0.0, "weight down only the rows of an edge whose fit residuals explain over "
              "this many times the median edge's normal error, by that ratio (at most 10), the others 1; "
              "0: off (edge_weighting, when on, weighs every edge)",
              lambda v: None if v == 0.0 or v >= 1.0 else "must be 0 or >= 1", group="law"),
    # --- gain ---
    ParamSpec("gain", 1.0, "constant gain lambda [1/s] (adaptive_gain false)", positive, group="gain"),
    ParamSpec("adaptive_gain", True, "use ViSP's adaptive gain lambda(x) = (l0 - linf) exp(-l0' x / "
              "(l0 - linf)) + linf on x = ||e_c||", group="gain"),
    ParamSpec("gain_zero", 4.0, "adaptive gain at ||e|| = 0, l0 [1/s] (>= gain_inf)", positive, group="gain"),
    ParamSpec("gain_inf", 1.0, "adaptive gain at ||e|| -> inf, linf [1/s]", positive, group="gain"),
    ParamSpec("gain_slope", 30.0, "adaptive gain slope at ||e|| = 0, l0' [1/s per unit ||e||]",
              non_negative, group="gain"),
    # --- convergence ---
    ParamSpec("convergence_threshold", 1e-5, "||e_c|| (camera-space error, whatever feature_space) below "
              "which the servo declares converged and holds [unitless]", positive, group="convergence"),
    ParamSpec("resume_factor", 2.0, "after convergence, servoing resumes when ||e_c|| exceeds "
              "resume_factor * convergence_threshold", lambda v: None if v >= 1.0 else "must be >= 1",
              group="convergence"),
    # --- safety ---
    ParamSpec("max_joint_velocity", 1.0, "joint-velocity saturation [rad/s]; all four joints scaled by the "
              "same factor", positive, group="safety"),
    ParamSpec("joint_limit_horizon", 0.05, "a command never brings a joint past its limit "
              "(joint_limits_deg of the params file) within this time [s]", positive, group="safety"),
    ParamSpec("watchdog_timeout", 0.05, "zero velocity (HOLDING) when leg edges or joint states were not "
              "received for this long (node steady clock), or the newest edges' stamp is this old (edge_clock) "
              "[s]", positive, group="safety"),
    ParamSpec("watchdog_rate", 200.0, "rate of the watchdog timer [Hz]; its period must be below "
              "watchdog_timeout", positive, read_only=True, group="safety"),
    ParamSpec("cond_slowdown", 1e3, "cond(N) above which the command is scaled down (linearly to 0 at "
              "cond_halt) [unitless; values for camera space, pixel-space N reach 6e4 at valid goals]",
              positive, group="safety"),
    ParamSpec("cond_halt", 1e4, "cond(N) at which the servo halts (HOLDING)", positive, group="safety"),
    ParamSpec("yu_slowdown", 0.1, "min_i |y_pi . u_i| (serial singularity of a leg, D_inv) below which the "
              "command is scaled down [unitless, workspace minimum 0.73]", positive, group="safety"),
    ParamSpec("yu_halt", 0.02, "min_i |y_pi . u_i| at which the servo halts", non_negative, group="safety"),
    ParamSpec("max_closure_error", 0.03, "refuse edges whose leg directions disagree with the joints by "
              "more than this [m] (max_i |A_i1 B_i1(q, X_meas) - L u_i|: ball-joint mismatch)", positive,
              group="safety"),
    ParamSpec("closure_sigmas", 6.0, "a leg beyond max_closure_error passes when its closure is also within "
              "this many times what its edges' fit residuals explain, never beyond twice max_closure_error "
              "nor hardware_limits.max_closure_error (0: the fixed limit alone) [-]", non_negative, group="safety"),
    ParamSpec(GOAL_MAX_CLOSURE_ERROR, 0.0, "a goal's edges (~/capture_goal, goal_edges_file, servo/goal_edges) "
              "may disagree with its joints by this much [m] (as max_closure_error); 0: max_closure_error "
              "(`par4 demo --world` sets the allowance for the model's error at the goal, "
              "par4_bringup.teach_checks.taught_closure_limit)", non_negative, group="safety"),
    ParamSpec("goal_max_spread_ratio", 0.0, "a captured goal (~/capture_goal) leaves out of s* a leg 2 or 3 "
              "with an edge whose fit residuals explain a normal error over this many times the median "
              "edge's (a leg seen short, tracked with a path-dependent bias; par4_servo.goal.rough_legs); "
              "0: never (`par4 demo --world` sets 20)", non_negative, group="safety"),
    ParamSpec("unit_tolerance", 1e-6, "allowed | |n| - 1 | of a valid edge normal", positive, group="safety"),
    ParamSpec("spaces_tolerance", 1e-6, "allowed |c_n - K^T p_n / |K^T p_n|| between the two normals "
              "of an edge", positive, group="safety"),
    ParamSpec("edge_clock", "ros", "clock the edges' age is read on (edges older than watchdog_timeout by "
              "their stamp are never used): 'ros' (the node's clock: wall, or /clock with use_sim_time) or "
              "'joints' (the newest joint-state stamp: the sim's clock in lockstep, where it stands still while "
              "the sim waits; replays)", one_of(EDGE_CLOCKS), group="safety"),
    ParamSpec(LOCK_PARAMETER, False, LOCK_DESCRIPTION, read_only=True, group="safety"),
    # --- goal ---
    ParamSpec("goal_pose", [], "desired pose of C4 [x, y, z (m), theta (deg)]; s* = the model's edges "
              "there; [] = no goal (idle)", _pose, group="goal"),
    ParamSpec("goal_edges_file", "", "recorded goal: a bag (folder or .mcap) or a LegEdges YAML file; "
              "'' = none (goal_pose wins when both are set)", group="goal"),
    ParamSpec("goal_edges_topic", names.LEG_EDGES, "topic of the LegEdges in goal_edges_file (a bag)",
              lambda v: None if v else "must not be empty", group="goal"),
    ParamSpec("goal_edges_time", -1.0, "time of the goal edges in the bag [s from its start]; < 0: the "
              "last message", lambda v: None if math.isfinite(v) else "must be finite", group="goal"),
    # --- inputs ---
    ParamSpec("joint_history", 200, "joint states kept to pair each edges message with the joint state "
              "closest not after its stamp", lambda v: None if v >= 1 else "must be >= 1", read_only=True,
              group="inputs"),
    ParamSpec("joint_sync_timeout", 0.005, "edges newer than every joint state received wait this long "
              "for a joint state stamped at or after them (topics have no mutual order); then the closest "
              "before is used; 0: never wait [s]", non_negative, group="inputs"),
    ParamSpec("queue_policy", "every", "'every': each edges message is answered, in order (lockstep "
              "protocol); 'newest' (realtime): the servo takes every edges message waiting and answers the "
              "newest only, the others counted as skipped; the joint states are taken with the edges and at "
              "each watchdog tick, not each by a wake-up", one_of(QUEUE_POLICIES), group="inputs"),
    # --- outcome (par4_servo.outcome: SETTLED / STALLED) ---
    ParamSpec("outcome_window", 1.0, "||e_c|| has stopped falling when the median of the last window fell "
              "by less than outcome_min_decrease from the window before [s of edges stamps]", positive,
              group="outcome"),
    ParamSpec("outcome_min_decrease", 0.05, "fraction ||e_c|| must fall per outcome_window to count as "
              "falling", lambda v: None if 0.0 < v < 1.0 else "must be in (0, 1)", group="outcome"),
    ParamSpec("settle_noise_factor", 2.0, "SETTLED when ||e_c|| stopped falling at or below this multiple "
              "of the floor the image noise explains (else STALLED)",
              lambda v: None if 1.0 <= v < math.inf else "must be finite and >= 1", group="outcome"),
    ParamSpec("settle_bias_share", 0.025, "share of the tracker's deterministic line error (of the size its "
              "fit residuals give) that does not cancel between s and s* taken from an image",
              lambda v: None if 0.0 <= v <= 1.0 else "must be in [0, 1]", group="outcome"),
    ParamSpec("settle_roughness_share", 1.0, "share of the tracker's roughness counted in the settle floor: "
              "the RMS part of each edge normal that is not affine in the joints over the last 2 "
              "outcome_window (the lines' non-smooth dependence on the pose, which does not cancel between s "
              "and s*); 0: not counted", lambda v: None if 0.0 <= v <= 1.0 else "must be in [0, 1]",
              group="outcome"),
    ParamSpec("settle_still_step", 1e-5, "the roughness counts in the settle floor while the law's pose "
              "correction |V_xyz| / lambda (median over outcome_window) is below this, not beyond twice it, "
              "linear between: a robot the lines' jumps move back and forth dithers, it is not at a floor [m]",
              lambda v: None if 0.0 < v < math.inf else "must be finite and > 0", group="outcome"),
    ParamSpec("edge_sample_span", 0.8, "fraction of a leg's image length the vision spreads an edge's "
              "samples over (the vision's 1 - 2 end_margin)", lambda v: None if 0.0 < v <= 1.0 else
              "must be in (0, 1]", group="outcome"),
    ParamSpec("outcome_max_refused", 2, "consecutive refused cycles (HOLDING: a leg invalid on one noisy "
              "image) that do not restart the outcome watch [count]",
              lambda v: None if v >= 0 else "must be >= 0", group="outcome"),
    ParamSpec("stall_hold_time", 2.0, "STALLED for this long: zero velocity, HOLDING with reason STALLED "
              "(level and duration in the reason) until a new goal, a parameter change, or ||e_c|| rising to "
              "twice the stalled level (median over outcome_window) [s of edges stamps]; 0: hold at once",
              lambda v: None if 0.0 <= v < math.inf else "must be finite and >= 0", group="outcome"),
)
SCHEMA_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SCHEMA}


def servo_config(values: Mapping[str, Any], params: Par4Params) -> ServoConfig:
    """ServoConfig from the node's values (joint limits from the parameter file). Raises ParamError."""
    v = values
    if not 1.0 / v["watchdog_rate"] < v["watchdog_timeout"]:
        raise ParamError("watchdog_rate", f"period 1/{v['watchdog_rate']} s must be below watchdog_timeout "
                          f"{v['watchdog_timeout']} s")
    check_hardware_bounds(v, params)
    return ServoConfig(
        feature_space=v["feature_space"], interaction=v["interaction"], gain=v["gain"], adaptive=v["adaptive_gain"],
        gain_zero=v["gain_zero"], gain_inf=v["gain_inf"], gain_slope=v["gain_slope"],
        convergence_threshold=v["convergence_threshold"], resume_factor=v["resume_factor"],
        max_joint_velocity=v["max_joint_velocity"],
        joint_limits=(float(params.joint_limits[0]), float(params.joint_limits[1])),
        joint_limit_horizon=v["joint_limit_horizon"], cond_slowdown=v["cond_slowdown"], cond_halt=v["cond_halt"],
        yu_slowdown=v["yu_slowdown"], yu_halt=v["yu_halt"], max_closure_error=v["max_closure_error"],
        closure_sigmas=v["closure_sigmas"], goal_max_closure_error=v[GOAL_MAX_CLOSURE_ERROR],
        goal_max_spread_ratio=v["goal_max_spread_ratio"],
        edge_sample_span=v["edge_sample_span"],
        edge_weighting=v["edge_weighting"], rough_edge_ratio=v["rough_edge_ratio"],
        unit_tolerance=v["unit_tolerance"], spaces_tolerance=v["spaces_tolerance"],
    )


def outcome_config(values: Mapping[str, Any]) -> OutcomeConfig:
    """OutcomeConfig from the node's values (validated by the schema)."""
    return OutcomeConfig(window=values["outcome_window"], min_decrease=values["outcome_min_decrease"],
                         noise_factor=values["settle_noise_factor"], bias_share=values["settle_bias_share"],
                         span=values["edge_sample_span"], stall_hold=values["stall_hold_time"],
                         max_refused=values["outcome_max_refused"],
                         roughness_share=values["settle_roughness_share"],
                         still_step=values["settle_still_step"])


def goal_pose_from_param(value: Any) -> list[float] | None:
    """[x, y, z, theta_deg] -> [x, y, z, theta_rad]; [] -> None."""
    if value is None or len(value) == 0:
        return None
    x, y, z, th = (float(a) for a in value)
    return [x, y, z, math.radians(th)]
