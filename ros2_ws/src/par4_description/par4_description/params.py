"""Robot and camera parameters: one YAML file, validated, with dotted-key overrides.

The file layout is ``config/par4.yaml`` (package data). Lengths are metres, angles in the file
are degrees; the dataclasses hold radians. Every value is checked when loaded: an unknown key, a
missing key, a wrong type, a non-positive length or focal length, a list of the wrong length or a
NaN raises :class:`ParamError`, whose message starts with the offending dotted key.

Frame names follow ViSP: ``bRc`` is the orientation of F_c in F_b, ``btc`` the origin of F_c in
F_b, so that a point maps as ``p_b = bRc p_c + btc`` and ``p_c = cRb p_b + ctb``.

The records are in :mod:`.robot_params` (LegParams, RobotParams) and :mod:`.camera_params`
(CameraParams), the file's schema and its checks in :mod:`.params_schema`; this module builds the
parameter set and reads and writes the file, and every public name is imported from here.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from par4_description._arrays import readonly as _readonly
from par4_description.camera_params import CameraParams, rpy_to_matrix
from par4_description.hardware_limits import HardwareLimits
from par4_description.params_schema import SCHEMA, ParamError, apply_overrides, check_tree
from par4_description.robot_params import LEG_KEYS, LegParams, RobotParams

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
        apply_overrides(raw, overrides)
    params = _build(check_tree(SCHEMA, raw, ""), p.resolve())
    from par4_description.camera_check import camera_problem  # geometry imports this module

    problem = camera_problem(params)
    if problem is not None:
        raise ParamError(*problem)
    return params


def params_from_dict(raw: Mapping[str, Any], source: Path | None = None) -> Par4Params:
    """Validate a mapping in the file's layout and units (as :func:`load_params` does a file's)."""
    return _build(check_tree(SCHEMA, copy.deepcopy(dict(raw)), ""), source)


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
