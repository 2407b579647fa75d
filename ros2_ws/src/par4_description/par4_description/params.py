"""Robot and camera parameters: one YAML file, validated, with dotted-key overrides.

The file layout is ``config/par4.yaml`` (package data). Lengths are metres, angles in the file
are degrees; the dataclasses hold radians. Every value is checked when loaded: an unknown key, a
missing key, a wrong type, a non-positive length or focal length, a list of the wrong length or a
NaN raises :class:`ParamError`, whose message starts with the offending dotted key.

Frame names follow ViSP: ``bRc`` is the orientation of F_c in F_b, ``btc`` the origin of F_c in
F_b, so that a point maps as ``p_b = bRc p_c + btc`` and ``p_c = cRb p_b + ctb``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from par4_description.hardware_limits import DEFAULTS as HARDWARE_DEFAULTS
from par4_description.hardware_limits import HardwareLimits

__all__ = [
    "ParamError",
    "LegParams",
    "RobotParams",
    "CameraParams",
    "Workspace",
    "Par4Params",
    "load_params",
    "params_from_dict",
    "default_params_path",
    "params_to_dict",
    "rpy_to_matrix",
]


class ParamError(ValueError):
    """A parameter file or override is invalid. ``key`` is the dotted key at fault."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def rpy_to_matrix(rpy: Any) -> np.ndarray:
    """Rotation matrix of extrinsic x-y-z angles: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    rpy: ndarray(3) (roll, pitch, yaw) [rad] -> ndarray(3, 3).
    """
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=float).reshape(3))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


LEG_KEYS = (
    "motor_point",
    "motor_axis_angle_deg",
    "arm_length",
    "forearm_length",
    "parallelogram_width",
    "nacelle_point",
)
"""Keys of one entry of the optional ``robot.legs`` list (each may be absent: the symmetric value)."""


@dataclass(frozen=True)
class LegParams:
    """One leg's own geometry where it differs from the symmetric robot (None: the symmetric value).

    motor_point: P_i in F_b [m]; motor_axis_angle: alpha_i [rad], the arm turns in the vertical
    plane of (cos alpha_i, sin alpha_i, 0) about z_pi = (-sin alpha_i, cos alpha_i, 0); arm_length
    l_i, forearm_length L_i, parallelogram_width H_i [m]; nacelle_point: b_i in F_b [m], the offset
    of B_i from C1 (legs 1, 2) or C4 (legs 3, 4) (model.md "A world unlike the model").
    """

    motor_point: tuple[float, float, float] | None = None
    motor_axis_angle: float | None = None
    arm_length: float | None = None
    forearm_length: float | None = None
    parallelogram_width: float | None = None
    nacelle_point: tuple[float, float, float] | None = None

    @property
    def is_empty(self) -> bool:
        """True when the leg overrides nothing."""
        return all(getattr(self, f) is None for f in self.__dataclass_fields__)


@dataclass(frozen=True)
class RobotParams:
    """Par4 geometry (model.md "Frames and nominal geometry"; seed Figs. 2-4).

    Lengths in metres, ``motor_angle_offset`` (alpha_1) in radians. The scalar fields describe the
    symmetric robot; ``legs`` (empty, or 4 :class:`LegParams`) overrides them leg by leg. Every
    formula of the library reads the per-leg arrays (``P``, ``alpha``, ``radial``, ``z_p``,
    ``arm_lengths``, ``forearm_lengths``, ``parallelogram_widths``, ``b``), which hold the
    symmetric values where a leg overrides nothing.
    """

    motor_radius: float  # Rb
    motor_angle_offset: float  # alpha_1 [rad]
    arm_length: float  # l
    forearm_length: float  # L
    parallelogram_width: float  # H
    leg_radius: float  # R
    nacelle_rod: float  # h
    nacelle_half_width: float  # w
    nacelle_half_depth: float  # e
    kappa: float  # beta = kappa theta
    legs: tuple[LegParams, ...] = ()  # () or 4 per-leg overrides

    def __post_init__(self) -> None:
        if len(self.legs) not in (0, 4):
            raise ValueError(f"RobotParams.legs: expected 0 or 4 LegParams, got {len(self.legs)}")

    @property
    def symmetric(self) -> bool:
        """True when no leg overrides the symmetric geometry."""
        return all(leg.is_empty for leg in self.legs)

    def _per_leg(self, name: str, symmetric: np.ndarray) -> np.ndarray:
        """The symmetric per-leg array with each leg's ``name`` override put in (read-only)."""
        out = np.array(symmetric, dtype=float)
        for i, leg in enumerate(self.legs):
            v = getattr(leg, name)
            if v is not None:
                out[i] = v
        return _readonly(out)

    @cached_property
    def alpha(self) -> np.ndarray:
        """ndarray(4): motor axis angles alpha_i [rad]; symmetric: alpha_1 + (i-1) pi/2."""
        return self._per_leg("motor_axis_angle", self.motor_angle_offset + np.arange(4) * (np.pi / 2.0))

    @cached_property
    def arm_lengths(self) -> np.ndarray:
        """ndarray(4): arm lengths l_i [m]."""
        return self._per_leg("arm_length", np.full(4, self.arm_length))

    @cached_property
    def forearm_lengths(self) -> np.ndarray:
        """ndarray(4): forearm (leg) lengths L_i [m]."""
        return self._per_leg("forearm_length", np.full(4, self.forearm_length))

    @cached_property
    def parallelogram_widths(self) -> np.ndarray:
        """ndarray(4): parallelogram widths H_i [m]."""
        return self._per_leg("parallelogram_width", np.full(4, self.parallelogram_width))

    @cached_property
    def eps(self) -> np.ndarray:
        """ndarray(4): eps_i = 1 for legs 1, 2 (on the C1 part), 0 for legs 3, 4 (seed eq. 10)."""
        return _readonly(np.array([1.0, 1.0, 0.0, 0.0]))

    @cached_property
    def radial(self) -> np.ndarray:
        """ndarray(4, 3): unit motor directions (cos alpha_i, sin alpha_i, 0) in F_b."""
        a = self.alpha
        return _readonly(np.stack((np.cos(a), np.sin(a), np.zeros(4)), axis=-1))

    @cached_property
    def P(self) -> np.ndarray:
        """ndarray(4, 3): motor points P_i in F_b [m]; symmetric: Rb (cos alpha_i, sin alpha_i, 0)
        with the symmetric alpha_i (a leg's own axis angle does not move its motor point)."""
        a = self.motor_angle_offset + np.arange(4) * (np.pi / 2.0)
        sym = self.motor_radius * np.stack((np.cos(a), np.sin(a), np.zeros(4)), axis=-1)
        return self._per_leg("motor_point", sym)

    @cached_property
    def z_p(self) -> np.ndarray:
        """ndarray(4, 3): motor axes z_pi = (-sin alpha_i, cos alpha_i, 0) in F_b."""
        a = self.alpha
        return _readonly(np.stack((-np.sin(a), np.cos(a), np.zeros(4)), axis=-1))

    @cached_property
    def eps_h(self) -> np.ndarray:
        """ndarray(4): eps_i h [m] (seed eq. 10)."""
        return _readonly(self.eps * self.nacelle_rod)

    @cached_property
    def b(self) -> np.ndarray:
        """ndarray(4, 3): offsets b_i of the fictive ball-joint centres B_i in F_b; symmetric:
        b_1 = (w, e, 0), b_2 = (-w, e, 0), b_3 = (-w, -e, 0), b_4 = (w, -e, 0)."""
        w, e = self.nacelle_half_width, self.nacelle_half_depth
        return self._per_leg("nacelle_point", np.array([[w, e, 0.0], [-w, e, 0.0], [-w, -e, 0.0], [w, -e, 0.0]]))


@dataclass(frozen=True)
class CameraParams:
    """Pinhole camera fixed in F_b, with optional ``plumb_bob`` lens distortion.

    ``position`` is btc [m]; ``rpy`` (roll, pitch, yaw) [rad] gives bRc = Rz Ry Rx.
    ``distortion`` is (k1, k2, p1, p2, k3), the layout of sensor_msgs/CameraInfo ``D`` for
    ``plumb_bob`` (OpenCV's): all zero means an ideal pinhole.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple[float, float, float]
    rpy: tuple[float, float, float]
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return any(d != 0.0 for d in self.distortion)

    @cached_property
    def D(self) -> np.ndarray:
        """ndarray(5): plumb_bob coefficients (k1, k2, p1, p2, k3)."""
        return _readonly(np.array(self.distortion, dtype=float))

    @cached_property
    def K(self) -> np.ndarray:
        """ndarray(3, 3): intrinsic matrix."""
        return _readonly(np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]))

    @cached_property
    def K_inv(self) -> np.ndarray:
        """ndarray(3, 3): inverse of K (closed form)."""
        return _readonly(
            np.array(
                [
                    [1.0 / self.fx, 0.0, -self.cx / self.fx],
                    [0.0, 1.0 / self.fy, -self.cy / self.fy],
                    [0.0, 0.0, 1.0],
                ]
            )
        )

    @cached_property
    def bRc(self) -> np.ndarray:
        """ndarray(3, 3): orientation of F_c in F_b (columns: x_c, y_c, z_c in F_b)."""
        return _readonly(rpy_to_matrix(self.rpy))

    @cached_property
    def cRb(self) -> np.ndarray:
        """ndarray(3, 3): orientation of F_b in F_c, cRb = bRc^T."""
        return _readonly(np.ascontiguousarray(self.bRc.T))

    @cached_property
    def btc(self) -> np.ndarray:
        """ndarray(3): origin of F_c in F_b [m]."""
        return _readonly(np.array(self.position, dtype=float))

    @cached_property
    def ctb(self) -> np.ndarray:
        """ndarray(3): origin of F_b in F_c [m], ctb = -cRb btc."""
        return _readonly(-self.cRb @ self.btc)


@dataclass(frozen=True)
class Workspace:
    """Box of poses (x, y, z [m], theta [rad]) of C4; each field is (min, max)."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]
    theta: tuple[float, float]

    @cached_property
    def lower(self) -> np.ndarray:
        """ndarray(4): lower corner (x, y, z, theta)."""
        return _readonly(np.array([self.x[0], self.y[0], self.z[0], self.theta[0]]))

    @cached_property
    def upper(self) -> np.ndarray:
        """ndarray(4): upper corner (x, y, z, theta)."""
        return _readonly(np.array([self.x[1], self.y[1], self.z[1], self.theta[1]]))


@dataclass(frozen=True, eq=False)
class Par4Params:
    """Everything in the parameter file. Angles in radians.

    joint_limits: ndarray(2) (min, max) of each q_i; start_pose: ndarray(4) (x, y, z, theta);
    scenarios: name -> ndarray(4); source: the file read (None if built in memory);
    joint_offsets: ndarray(4) encoder offsets dq_i [rad] (:meth:`joints_from_encoders`).
    """

    robot: RobotParams
    camera: CameraParams
    joint_limits: np.ndarray
    workspace: Workspace
    start_pose: np.ndarray
    scenarios: dict[str, np.ndarray] = field(default_factory=dict)
    source: Path | None = None
    hardware_limits: HardwareLimits = field(default_factory=HardwareLimits)
    joint_offsets: np.ndarray = field(default_factory=lambda: _readonly(np.zeros(4)))

    # The encoder convention, stated once: the true joint angle is the reading plus the offset,
    # q_i = q_i(read) + dq_i (model.md "A world unlike the model"). In a world file dq are the
    # robot's true offsets (the simulator reports q - dq); in a model file, what the model believes.
    def joints_from_encoders(self, q_read: np.ndarray) -> np.ndarray:
        """Joint angles q = q_read + dq from encoder readings: (4,) -> (4,) [rad]."""
        return np.asarray(q_read, dtype=float) + self.joint_offsets

    def encoders_from_joints(self, q: np.ndarray) -> np.ndarray:
        """Encoder readings q_read = q - dq of joint angles: (4,) -> (4,) [rad]."""
        return np.asarray(q, dtype=float) - self.joint_offsets


# --------------------------------------------------------------------------------------------
# Schema: each leaf is a checker (value, key) -> converted value, raising ParamError.

_Checker = Callable[[Any, str], Any]


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(key, f"expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(key, f"must be finite, got {value!r}")
    return v


def _positive(value: Any, key: str) -> float:
    v = _number(value, key)
    if v <= 0.0:
        raise ParamError(key, f"must be > 0, got {v!r}")
    return v


def _positive_int(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(key, f"expected an integer, got {type(value).__name__} {value!r}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise ParamError(key, f"expected an integer, got {value!r}")
    v = int(value)
    if v <= 0:
        raise ParamError(key, f"must be > 0, got {v}")
    return v


def _vector(n: int) -> _Checker:
    def check(value: Any, key: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise ParamError(key, f"expected a list of {n} numbers, got {type(value).__name__} {value!r}")
        if len(value) != n:
            raise ParamError(key, f"expected a list of {n} numbers, got {len(value)}")
        return tuple(_number(v, f"{key}[{k}]") for k, v in enumerate(value))

    return check


def _interval(value: Any, key: str) -> tuple[float, float]:
    lo, hi = _vector(2)(value, key)
    if not lo < hi:
        raise ParamError(key, f"expected [min, max] with min < max, got [{lo}, {hi}]")
    return lo, hi


def _scenarios(value: Any, key: str) -> dict[str, tuple[float, ...]]:
    if not isinstance(value, Mapping):
        raise ParamError(key, f"expected a mapping name -> [x, y, z, theta_deg], got {type(value).__name__}")
    out = {}
    for name, pose in value.items():
        if not isinstance(name, str):
            raise ParamError(f"{key}.{name}", "scenario names must be strings")
        out[name] = _vector(4)(pose, f"{key}.{name}")
    return out


def _point(value: Any, key: str) -> tuple[float, ...]:
    return _vector(3)(value, key)


_LEG_SCHEMA: dict[str, _Checker] = {
    "motor_point": _point,
    "motor_axis_angle_deg": _number,
    "arm_length": _positive,
    "forearm_length": _positive,
    "parallelogram_width": _positive,
    "nacelle_point": _point,
}


def _legs(value: Any, key: str) -> tuple[dict[str, Any], ...] | None:
    """``robot.legs``: None (absent: symmetric) or a list of 4 mappings with keys of LEG_KEYS."""
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        got = f"{len(value)} entries" if isinstance(value, (list, tuple)) else type(value).__name__
        raise ParamError(key, f"expected a list of 4 mappings (legs 1..4), got {got}")
    out = []
    for i, leg in enumerate(value):
        where = f"{key}[{i}]"
        if leg is None:
            leg = {}
        if not isinstance(leg, Mapping):
            raise ParamError(where, f"expected a mapping of {', '.join(LEG_KEYS)}, got {type(leg).__name__}")
        for k in leg:
            if k not in _LEG_SCHEMA:
                raise ParamError(f"{where}.{k}", f"unknown key (known: {', '.join(LEG_KEYS)})")
        out.append({k: _LEG_SCHEMA[k](v, f"{where}.{k}") for k, v in leg.items()})
    return tuple(out)


@dataclass(frozen=True)
class _Optional:
    """A schema leaf that may be absent from the file; ``default`` (file units) is used then."""

    check: _Checker
    default: Any

    def __call__(self, value: Any, key: str) -> Any:
        return self.check(value, key)


_SCHEMA: dict[str, Any] = {
    "robot": {
        "motor_radius": _positive,
        "motor_angle_offset_deg": _number,
        "arm_length": _positive,
        "forearm_length": _positive,
        "parallelogram_width": _positive,
        "leg_radius": _positive,
        "nacelle_rod": _positive,
        "nacelle_half_width": _positive,
        "nacelle_half_depth": _positive,
        "kappa": _number,
        "legs": _Optional(_legs, None),
    },
    "joint_limits_deg": _interval,
    "joint_offsets_deg": _Optional(_vector(4), [0.0, 0.0, 0.0, 0.0]),
    "camera": {
        "width": _positive_int,
        "height": _positive_int,
        "fx": _positive,
        "fy": _positive,
        "cx": _number,
        "cy": _number,
        "position": _vector(3),
        "rpy_deg": _vector(3),
        "distortion": _Optional(_vector(5), [0.0, 0.0, 0.0, 0.0, 0.0]),
    },
    "workspace": {
        "x": _interval,
        "y": _interval,
        "z": _interval,
        "theta_deg": _interval,
    },
    "start_pose": _vector(4),
    "scenarios": _scenarios,
    "hardware_limits": {k: _Optional(_positive, v) for k, v in HARDWARE_DEFAULTS.items()},  # section optional
}


def _check(schema: Mapping[str, Any], raw: Any, prefix: str) -> dict[str, Any]:
    where = prefix.rstrip(".") or "<top level>"
    if not isinstance(raw, Mapping):
        raise ParamError(where, f"expected a mapping, got {type(raw).__name__}")
    for k in raw:
        if k not in schema:
            raise ParamError(f"{prefix}{k}", f"unknown key (known: {', '.join(schema)})")
    out = {}
    for k, sub in schema.items():
        if k not in raw:
            if isinstance(sub, _Optional):
                out[k] = sub(sub.default, f"{prefix}{k}")
                continue
            if isinstance(sub, dict) and all(isinstance(v, _Optional) for v in sub.values()):
                out[k] = _check(sub, {}, f"{prefix}{k}.")  # a section of optional keys may be absent
                continue
            raise ParamError(f"{prefix}{k}", "missing key")
        if isinstance(sub, dict):
            out[k] = _check(sub, raw[k], f"{prefix}{k}.")
        else:
            out[k] = sub(raw[k], f"{prefix}{k}")
    return out


def _apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    """Set each dotted key of ``overrides`` in ``raw`` (in place); unknown keys raise."""
    for dotted, value in overrides.items():
        if not isinstance(dotted, str) or not dotted:
            raise ParamError(str(dotted), "override keys must be non-empty dotted strings")
        parts = dotted.split(".")
        schema: Any = _SCHEMA
        node: Any = raw
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            if schema is _scenarios:  # free mapping: scenarios.<name> may add a scenario
                if not last:
                    raise ParamError(dotted, "unknown override key")
                schema = None
            elif isinstance(schema, dict) and part in schema:
                schema = schema[part]
            else:
                raise ParamError(dotted, "unknown override key")
            if last:
                if isinstance(schema, dict):
                    raise ParamError(dotted, "override a leaf key, not a section")
                if not isinstance(node, dict):
                    raise ParamError(".".join(parts[:depth]) or dotted, "expected a mapping")
                node[part] = value
            else:
                if not isinstance(node, dict):
                    raise ParamError(".".join(parts[:depth]) or dotted, "expected a mapping")
                node = node.setdefault(part, {})


def default_params_path() -> Path:
    """Path of the packaged ``config/par4.yaml``."""
    return Path(str(resources.files("par4_description").joinpath("config", "par4.yaml")))


def _build(checked: dict[str, Any], source: Path | None) -> Par4Params:
    r = checked["robot"]
    robot = RobotParams(
        motor_radius=r["motor_radius"],
        motor_angle_offset=math.radians(r["motor_angle_offset_deg"]),
        arm_length=r["arm_length"],
        forearm_length=r["forearm_length"],
        parallelogram_width=r["parallelogram_width"],
        leg_radius=r["leg_radius"],
        nacelle_rod=r["nacelle_rod"],
        nacelle_half_width=r["nacelle_half_width"],
        nacelle_half_depth=r["nacelle_half_depth"],
        kappa=r["kappa"],
        legs=_leg_params(r["legs"]),
    )
    c = checked["camera"]
    camera = CameraParams(
        width=c["width"],
        height=c["height"],
        fx=c["fx"],
        fy=c["fy"],
        cx=c["cx"],
        cy=c["cy"],
        position=c["position"],
        rpy=tuple(math.radians(a) for a in c["rpy_deg"]),
        distortion=c["distortion"],
    )
    w = checked["workspace"]
    workspace = Workspace(
        x=w["x"], y=w["y"], z=w["z"], theta=(math.radians(w["theta_deg"][0]), math.radians(w["theta_deg"][1]))
    )

    def pose(v: tuple[float, ...]) -> np.ndarray:
        return _readonly(np.array([v[0], v[1], v[2], math.radians(v[3])]))

    params = Par4Params(
        robot=robot,
        camera=camera,
        joint_limits=_readonly(np.radians(np.array(checked["joint_limits_deg"]))),
        workspace=workspace,
        start_pose=pose(checked["start_pose"]),
        scenarios={name: pose(v) for name, v in checked["scenarios"].items()},
        source=source,
        joint_offsets=_readonly(np.radians(np.array(checked["joint_offsets_deg"]))),
        hardware_limits=HardwareLimits(**checked["hardware_limits"]),
    )
    _check_closure(params)
    return params


def _leg_params(legs: tuple[dict[str, Any], ...] | None) -> tuple[LegParams, ...]:
    if legs is None:
        return ()
    out = []
    for leg in legs:
        kw = {k: v for k, v in leg.items() if k != "motor_axis_angle_deg"}
        if "motor_axis_angle_deg" in leg:
            kw["motor_axis_angle"] = math.radians(leg["motor_axis_angle_deg"])
        out.append(LegParams(**kw))
    return tuple(out)


def _check_closure(params: Par4Params) -> None:
    """Every leg must close (the IGM has a solution, seed eq. 6) at the start pose: a ParamError
    names ``robot.legs[i]`` when leg i+1 has its own geometry, else ``robot``."""
    from .geometry import UnreachablePoseError, igm  # geometry imports this module

    try:
        igm(params.robot, params.start_pose)
    except UnreachablePoseError as exc:
        leg = exc.leg - 1
        own = params.robot.legs and not params.robot.legs[leg].is_empty
        raise ParamError(f"robot.legs[{leg}]" if own else "robot", f"cannot close at start_pose ({exc})") from None


def load_params(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Par4Params:
    """Load and validate the parameter file.

    path: YAML file; None reads the packaged default (:func:`default_params_path`).
    overrides: dotted keys applied before validation, e.g. ``{"camera.fx": 900.0,
    "scenarios.mine": [0, 0, -0.8, 10]}`` (file units: metres and degrees).
    Raises ParamError (a ValueError) naming the key at fault; a missing or unreadable file or
    malformed YAML names the file.
    """
    p = default_params_path() if path is None else Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamError(str(p), f"cannot read parameter file ({exc.strerror or exc})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ParamError(str(p), f"malformed YAML{at}: {getattr(exc, 'problem', None) or exc}") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ParamError("<top level>", f"{p}: expected a mapping, got {type(raw).__name__}")
    if overrides:
        _apply_overrides(raw, overrides)
    params = _build(_check(_SCHEMA, raw, ""), p.resolve())
    from par4_description.camera_check import camera_problem  # geometry imports this module

    problem = camera_problem(params)
    if problem is not None:
        raise ParamError(*problem)
    return params


def params_from_dict(raw: Mapping[str, Any], source: Path | None = None) -> Par4Params:
    """Validate a mapping in the file's layout and units (as :func:`load_params` does a file's)."""
    return _build(_check(_SCHEMA, copy.deepcopy(dict(raw)), ""), source)


def params_to_dict(p: Par4Params) -> dict[str, Any]:
    """The parameters in the file's layout and units (metres, degrees): JSON/YAML-ready.

    ``load_params`` of a YAML dump of this dict gives back the same parameters. Angles are
    rounded to 1e-12 deg, so that an angle read from a file (a few digits) is written back as it
    was, not as the nearest float to degrees(radians(value)).
    """
    r, c, w = p.robot, p.camera, p.workspace

    def pose(v: np.ndarray) -> list[float]:
        return [float(v[0]), float(v[1]), float(v[2]), _deg(float(v[3]))]

    return {
        "robot": {
            "motor_radius": r.motor_radius,
            "motor_angle_offset_deg": _deg(r.motor_angle_offset),
            "arm_length": r.arm_length,
            "forearm_length": r.forearm_length,
            "parallelogram_width": r.parallelogram_width,
            "leg_radius": r.leg_radius,
            "nacelle_rod": r.nacelle_rod,
            "nacelle_half_width": r.nacelle_half_width,
            "nacelle_half_depth": r.nacelle_half_depth,
            "kappa": r.kappa,
            **({"legs": [_leg_to_dict(leg) for leg in r.legs]} if not r.symmetric else {}),
        },
        "joint_limits_deg": [_deg(float(a)) for a in p.joint_limits],
        "joint_offsets_deg": [_deg(float(a)) for a in p.joint_offsets],
        "camera": {
            "width": c.width,
            "height": c.height,
            "fx": c.fx,
            "fy": c.fy,
            "cx": c.cx,
            "cy": c.cy,
            "position": [float(v) for v in c.position],
            "rpy_deg": [_deg(a) for a in c.rpy],
            "distortion": [float(v) for v in c.distortion],
        },
        "workspace": {
            "x": list(w.x),
            "y": list(w.y),
            "z": list(w.z),
            "theta_deg": [_deg(a) for a in w.theta],
        },
        "start_pose": pose(p.start_pose),
        "scenarios": {name: pose(v) for name, v in p.scenarios.items()},
        "hardware_limits": asdict(p.hardware_limits),
    }


def _leg_to_dict(leg: LegParams) -> dict[str, Any]:
    """One ``robot.legs`` entry in file units, only the keys the leg overrides."""
    out: dict[str, Any] = {}
    for k in LEG_KEYS:
        name = "motor_axis_angle" if k == "motor_axis_angle_deg" else k
        v = getattr(leg, name)
        if v is None:
            continue
        out[k] = _deg(v) if name == "motor_axis_angle" else (list(v) if isinstance(v, tuple) else v)
    return out


def _deg(a: float) -> float:
    """An angle [rad] in degrees, rounded to 1e-12 deg (see :func:`params_to_dict`)."""
    return round(math.degrees(float(a)), 12)
