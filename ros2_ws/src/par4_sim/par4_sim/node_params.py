"""The simulator node's parameters: one schema (name, default, unit, meaning, check), no rclpy here.

The robot and camera model come from the parameter file (``params_file`` and its keys, declared by
:func:`par4_runtime.node_params.declare_model_parameters`); the parameters below are the
simulator's own. :func:`sim_config_from` turns the values into a checked :class:`SimNodeConfig`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from par4_description.geometry import FGMNotConvergedError, fgm
from par4_description.hardware_limits import bound_problem
from par4_description.params import Par4Params, ParamError, load_params
from par4_runtime.param_guard import LOCK_DESCRIPTION, LOCK_PARAMETER
from par4_runtime.param_spec import ParamSpec, is_number, non_negative, positive

from .image_options import ImageOptions, check_image_option
from .render import RenderOptions
from .simulation import SimConfig

__all__ = ["SCHEMA", "RUNTIME", "SimNodeConfig", "check_value", "sim_config_from", "initial_pose",
           "load_world", "SAFETY", "hardware_problem", "sim_config", "render_options", "realtime_joint_state_rate"]

MODES = ("realtime", "lockstep")
JOINT_STATE_RATE = 500.0  # [Hz] the node's default joint_states rate
MIN_REALTIME_JOINT_STATE_RATE = 100.0
"""[Hz] The fewest joint states a second :func:`realtime_joint_state_rate` gives: ten per period of
the servo's 50 ms watchdog (``watchdog_timeout``)."""


def realtime_joint_state_rate(camera_rate: float) -> float:
    """The joint-state rate ``par4 demo`` and the launch file give a realtime sim at ``camera_rate``:
    the smallest whole multiple of it, at least twice it, that reaches
    :data:`MIN_REALTIME_JOINT_STATE_RATE` (250 Hz -> 500, 50 -> 100, 40 -> 120), but never above the
    node's default (:data:`JOINT_STATE_RATE`) unless the camera is faster (300 -> 300). Each frame has a
    joint state with its stamp whatever the rate (the sim publishes one with every frame), so the
    pairing of edges with joints does not need more; every joint state costs each subscriber's
    process a wake-up of its middleware, which at the node's 500 Hz default was most of the loop's
    CPU at low camera rates (docs/results.md, "Joint states at twice the camera rate")."""
    if not (camera_rate > 0.0 and math.isfinite(camera_rate)):
        raise ValueError(f"camera rate must be a positive number of Hz, got {camera_rate!r}")
    n = max(2, math.ceil(MIN_REALTIME_JOINT_STATE_RATE / camera_rate - 1e-9))
    if n * camera_rate > JOINT_STATE_RATE:
        n = max(1, math.floor(JOINT_STATE_RATE / camera_rate + 1e-9))
    return n * float(camera_rate)


def _rate(limit: float) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        return None if is_number(v) and 0.0 < v <= limit else f"must be in (0, {limit:g}] Hz"

    return check


def _mode(v: Any) -> str | None:
    return None if v in MODES else f"must be one of {', '.join(MODES)}"


def _four_or_empty(what: str) -> Callable[[Any], str | None]:
    """A check of 4 finite numbers, or none (None or an empty list); ``what`` names them."""

    def check(v: Any) -> str | None:
        if v is None or (isinstance(v, (list, tuple)) and len(v) == 0):
            return None
        if not isinstance(v, (list, tuple)) or len(v) != 4 or not all(is_number(x) and math.isfinite(x) for x in v):
            return f"must be 4 finite numbers {what}"
        return None

    return check


_pose = _four_or_empty("[x, y, z (m), theta (deg)] (or empty for the file's start_pose)")
_joints = _four_or_empty("[q1..q4 (deg)] (or empty)")


def _string(v: Any) -> str | None:
    return None if isinstance(v, str) else "must be a string"


def _bool(v: Any) -> str | None:
    return None if isinstance(v, bool) else "must be true or false"


def _seed(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= -1 else "must be an integer >= -1"


def _count(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 1 else "must be an integer >= 1"


def _flicker(v: Any) -> str | None:
    return None if is_number(v) and 0.0 <= v < 1.0 else "must be in [0, 1)"


SCHEMA: tuple[ParamSpec, ...] = (
    # Mode and rates
    ParamSpec(
        "mode",
        "realtime",
        "realtime (wall clock, latest servo/commands_stamped) or lockstep (one servo/status per frame, "
        "deterministic)",
        _mode,
    ),
    ParamSpec(
        "joint_state_rate",
        JOINT_STATE_RATE,
        "joint_states publication rate [Hz] (in lockstep: per simulated second; par4 demo and the launch file "
        "in realtime: twice the camera rate, at least 100 Hz, a multiple of it)",
        _rate(5000.0),
    ),
    ParamSpec(
        "camera_rate",
        100.0,
        "camera image and camera_info rate [Hz] (lockstep: frame period 1/rate of simulated time)",
        _rate(2000.0),
    ),
    ParamSpec("marker_rate", 10.0, "robot_markers rate [Hz] (wall clock)", _rate(100.0)),
    # The world: the robot and camera simulated
    ParamSpec(
        "world_file",
        "",
        "parameter file of the simulated robot and camera (e.g. from par4 world): rendering, joint states "
        "(encoder offsets), camera_info, ground truth; '' = the model (params_file and its keys)",
        _string,
    ),
    # Initial state
    ParamSpec(
        "initial_pose", None, "initial pose of C4 [x, y, z (m), theta (deg)]; empty: the file's start_pose", _pose
    ),
    ParamSpec(
        "initial_scenario",
        "",
        "name of a scenario of the parameter file (or 'start') used as the initial pose; '' = use initial_pose",
        _string,
    ),
    ParamSpec(
        "initial_joints",
        None,
        "initial encoder readings q1..q4 [deg] (the pose: the world's FGM from start_pose); empty: initial_pose",
        _joints,
    ),
    # Robot limits and timing
    ParamSpec("velocity_limit", 2.0, "largest |qdot_i| [rad/s] (at most hardware_limits.max_joint_velocity); a "
              "command beyond it is refused (zero velocity, counted)", positive),
    ParamSpec("acceleration_limit", 50.0, "largest |qddot_i| [rad/s^2]; velocity changes are scaled to it", positive),
    ParamSpec("command_timeout", 0.1, "realtime: zero velocity when no command came for this long [s] (at most "
              "hardware_limits.max_command_timeout)", positive),
    ParamSpec("max_command_age", 0.05, "realtime: a servo/commands_stamped command stamped more than this before "
              "the sim's clock (or after it) is refused (zero velocity, counted), and one accepted acts at most "
              "until its stamp + this, so the robot never moves on an image older than this [s] (the servo's "
              "watchdog_timeout; at most hardware_limits.max_command_timeout)", positive),
    ParamSpec(
        "lockstep_timeout",
        2.0,
        "lockstep: wait this long for the servo/status of a frame before warning and holding [s]",
        positive,
    ),
    ParamSpec("command_latency", 0.0, "a command acts this long after it is received [s]", non_negative),
    ParamSpec(
        "encoder_noise", 0.0, "standard deviation of the noise on the published joint positions [rad]", non_negative
    ),
    ParamSpec(LOCK_PARAMETER, False, LOCK_DESCRIPTION + " (velocity_limit, acceleration_limit, command_timeout, "
              "max_command_age, lockstep_timeout)", _bool),
    # Image
    ParamSpec("noise_sigma", 0.0, "Gaussian image noise [grey levels]", non_negative),
    ParamSpec("blur_sigma", 0.0, "Gaussian image blur [px] (0: none)", non_negative),
    ParamSpec("image_gain", 1.0, "illumination gain (grey' = gain grey + offset)", positive),
    ParamSpec(
        "image_offset",
        0.0,
        "illumination offset [grey levels]",
        lambda v: None if is_number(v) and math.isfinite(v) else "must be a finite number",
    ),
    ParamSpec("flicker_amplitude", 0.0, "relative gain oscillation, gain (1 + a sin(2 pi t / 2 s))", _flicker),
    ParamSpec("distractor", False, "draw a light bar moving over the image", _bool),
    ParamSpec(
        "seed", 0, "seed of the image noise, background texture and encoder noise (-1: different every run)", _seed
    ),
    # Outputs
    ParamSpec(
        "min_image_subscribers", 1, "lockstep: frame 0 waits for this many image subscribers (vision, recorder)", _count
    ),
    ParamSpec(
        "min_status_subscribers",
        1,
        "lockstep: and for this many servo/status subscribers (this node, recorder, demo monitor)",
        _count,
    ),
    ParamSpec(
        "lockstep_start_delay", 0.0, "lockstep: then waits this long, for every subscriber to match [s]", non_negative
    ),
    ParamSpec("publish_markers", True, "publish robot_markers for Foxglove / RViz", _bool),
)



def _image_check(name: str) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        return check_image_option(name, list(v) if isinstance(v, (list, tuple)) else v)

    return check


# Harder images (par4_sim.image_options.ImageOptions: the same names; all off by default).
_IMAGE = (
    ("shading", "Lambertian shading across each cylinder, 0 (none) to 1 (grey (1-s) + s cos at the silhouette)"),
    ("light_angle", "angle of the light from the line of sight, towards each cylinder's edge 2 [deg]"),
    ("background_texture", "standard deviation of a fixed random background texture [grey levels] (0: none)"),
    ("background_texture_scale", "feature size of the background texture (Gaussian filter sigma) [px]"),
    ("background_gradient", "extra background change across the image [grey levels] (0: none)"),
    ("background_gradient_angle", "direction of that change (0: left to right, 90: top to bottom) [deg]"),
    ("motion_blur_exposure", "exposure time of motion blur at the robot's joint velocities [s] (0: none)"),
    ("motion_blur_samples", "renders averaged over the exposure"),
    ("lighting_drift_gain", "slow lighting change: gain (1 + a sin(2 pi t / period)) (0: none)"),
    ("lighting_drift_offset", "slow lighting change: offset b sin(2 pi t / period) [grey levels]"),
    ("lighting_drift_period", "period of the lighting drift [s]"),
    ("occluder", "object fixed over the image: none, disc or rect (covered edges become invisible)"),
    ("occluder_center", "occluder centre [u, v] [px]"),
    ("occluder_size", "occluder [width, height] [px] (disc: diameter = width)"),
    ("occluder_angle", "rotation of the rect occluder [deg]"),
    ("occluder_grey", "grey level of the occluder [0-255]"),
)
_IMAGE_DEFAULTS = ImageOptions()
IMAGE_SCHEMA: tuple[ParamSpec, ...] = tuple(
    ParamSpec(
        name,
        list(getattr(_IMAGE_DEFAULTS, name)) if isinstance(getattr(_IMAGE_DEFAULTS, name), tuple)
        else getattr(_IMAGE_DEFAULTS, name),
        text,
        _image_check(name),
    )  # fmt: skip
    for name, text in _IMAGE
)
IMAGE_NAMES = frozenset(name for name, _ in _IMAGE)
SCHEMA = SCHEMA + IMAGE_SCHEMA

# Parameters that may be changed while the node runs (the others are read-only).
RUNTIME = frozenset(
    {
        "noise_sigma",
        "blur_sigma",
        "image_gain",
        "image_offset",
        "flicker_amplitude",
        "distractor",
        "publish_markers",
        "velocity_limit",
        "acceleration_limit",
        "command_timeout",
        "max_command_age",
        "lockstep_timeout",
    }
    | IMAGE_NAMES
)

_BY_NAME = {p.name: p for p in SCHEMA}


def check_value(name: str, value: Any) -> str | None:
    """None if ``value`` is valid for parameter ``name``, else the reason (starting with the name)."""
    spec = _BY_NAME.get(name)
    if spec is None:
        return None
    converted, why = spec.problem(value)
    return None if why is None else f"{name}: {why} (got {converted!r})"


@dataclass(frozen=True)
class SimNodeConfig:
    """Checked values of :data:`SCHEMA` (units as there)."""

    mode: str
    joint_state_rate: float
    camera_rate: float
    marker_rate: float
    initial_pose: tuple[float, ...] | None
    initial_scenario: str
    initial_joints: tuple[float, ...] | None
    world_file: str
    velocity_limit: float
    acceleration_limit: float
    command_timeout: float
    max_command_age: float
    lockstep_timeout: float
    command_latency: float
    encoder_noise: float
    lock_safety_parameters: bool
    noise_sigma: float
    blur_sigma: float
    image_gain: float
    image_offset: float
    flicker_amplitude: float
    distractor: bool
    seed: int
    min_image_subscribers: int
    min_status_subscribers: int
    lockstep_start_delay: float
    publish_markers: bool
    image: ImageOptions = ImageOptions()  # the IMAGE_SCHEMA values (texture_seed: seed)

    @property
    def seed_or_none(self) -> int | None:
        return None if self.seed < 0 else self.seed


def sim_config_from(values: Mapping[str, Any]) -> SimNodeConfig:
    """Check every value (missing ones take the default); raise ParamError with the first bad one."""
    out: dict[str, Any] = {}
    image = values.get("image", _IMAGE_DEFAULTS)  # SimNodeConfig.__dict__ holds the image options as one record
    image_values: dict[str, Any] = {}
    for spec in SCHEMA:
        if spec.name in IMAGE_NAMES:
            v = spec.validate(values.get(spec.name, getattr(image, spec.name)))
            image_values[spec.name] = tuple(float(x) for x in v) if isinstance(v, list) else v
            continue
        v = spec.validate(values.get(spec.name, spec.default))
        if spec.name in ("initial_pose", "initial_joints"):
            v = None if v is None or len(v) == 0 else tuple(float(x) for x in v)
        out[spec.name] = v
    given = [k for k in ("initial_pose", "initial_scenario", "initial_joints") if out[k]]
    if len(given) > 1:
        both = "both" if len(given) == 2 else "all"
        raise ParamError(given[0], f"{' and '.join(given)} are {both} set: give only one")
    seed = None if out["seed"] < 0 else out["seed"]
    return SimNodeConfig(**out, image=ImageOptions(**image_values, texture_seed=seed))


# Safety parameters: bounded by the robot file's hardware_limits, read-only with lock_safety_parameters.
SAFETY = ("velocity_limit", "acceleration_limit", "command_timeout", "max_command_age", "lockstep_timeout")


def sim_config(c: SimNodeConfig) -> SimConfig:
    """The simulated robot of a sim node with configuration ``c`` (lockstep: commands never time out)."""
    return SimConfig(
        velocity_limit=c.velocity_limit,
        acceleration_limit=c.acceleration_limit,
        command_timeout=math.inf if c.mode == "lockstep" else c.command_timeout,
        command_latency=c.command_latency,
        encoder_noise=c.encoder_noise,
        seed=None if c.seed_or_none is None else c.seed_or_none + 1,
        # realtime: one FGM per timer tick is enough (exact for a constant velocity); lockstep: substeps
        max_step=0.01,
    )


def render_options(c: SimNodeConfig) -> RenderOptions:
    """The renderer's noise and illumination options of a sim node with configuration ``c``."""
    return RenderOptions(noise_sigma=c.noise_sigma, blur_sigma=c.blur_sigma, gain=c.image_gain, offset=c.image_offset,
                         distractor=c.distractor, seed=c.seed_or_none, flicker_amplitude=c.flicker_amplitude)


def hardware_problem(config: SimNodeConfig, params: Par4Params) -> str | None:
    """Why ``config`` goes beyond the robot file's hardware_limits (velocity_limit, command_timeout,
    max_command_age), or None."""
    for name in SAFETY:
        why = bound_problem(params.hardware_limits, name, getattr(config, name))
        if why is not None:
            return f"{name}: {why}"
    return None


def initial_pose(config: SimNodeConfig, params: Par4Params) -> np.ndarray:
    """The initial pose (x, y, z [m], theta [rad]) the configuration asks for; ValueError if unknown
    (or, for ``initial_joints``, when the FGM has no solution at those joints)."""
    if config.initial_joints is not None:
        q = params.joints_from_encoders(np.radians(np.array(config.initial_joints)))
        try:
            return fgm(params.robot, q, params.start_pose)
        except FGMNotConvergedError as exc:
            raise ValueError(f"initial_joints {list(config.initial_joints)} deg: {exc}") from None
    if config.initial_scenario:
        name = config.initial_scenario
        if name == "start":
            return np.array(params.start_pose, dtype=float)
        if name not in params.scenarios:
            known = ", ".join(["start", *sorted(params.scenarios)])
            raise ValueError(f"initial_scenario: unknown scenario '{name}' (known: {known})")
        return np.array(params.scenarios[name], dtype=float)
    if config.initial_pose is None:
        return np.array(params.start_pose, dtype=float)
    x, y, z, th = config.initial_pose
    return np.array([x, y, z, math.radians(th)])


def load_world(config: SimNodeConfig, model: Par4Params) -> Par4Params:
    """The simulated robot and camera: ``world_file`` (read as it is: the model's ROS parameter
    overrides are the model's), or the model itself when it is ''. Raises ParamError naming the
    file or key."""
    if not config.world_file:
        return model
    return load_params(config.world_file)
