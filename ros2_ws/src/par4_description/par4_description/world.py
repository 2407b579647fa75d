"""A perturbed world drawn from a model: the robot and camera the simulator stands for (no ROS).

The model (the parameter file the vision and the servo read) is what one believes of the robot;
the world is what the simulator renders and moves. :func:`draw_world` draws one by adding
independent uniform errors in [-m, m] to every calibrated quantity of the model, leg by leg
(model.md "A world unlike the model"): each coordinate of the motor points P_i and of the nacelle
points b_i, the lengths l_i, L_i, H_i and h, the motor axis angles alpha_i, the joint encoder
offsets dq_i, the camera position (each coordinate) and orientation (each of roll, pitch, yaw),
the focal lengths and principal point, and k1 of the plumb_bob distortion. A draw whose start pose
or scenarios are unreachable, or whose joints there leave the limits, is drawn again.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from .geometry import UnreachablePoseError, igm
from .params import Par4Params, ParamError, params_from_dict, params_to_dict

__all__ = ["WorldMagnitudes", "draw_world", "world_header", "write_world"]


@dataclass(frozen=True)
class WorldMagnitudes:
    """Half-widths m of the uniform errors of :func:`draw_world` (file units: metres, degrees, px)."""

    length: float = 0.005  # l_i, L_i, H_i, h [m]
    point: float = 0.005  # each coordinate of P_i and b_i [m]
    axis_angle_deg: float = 0.5  # alpha_i [deg]
    joint_offset_deg: float = 0.5  # dq_i [deg]
    camera_angle_deg: float = 1.0  # each of roll, pitch, yaw [deg]
    camera_position: float = 0.010  # each coordinate of btc [m]
    focal_px: float = 0.0  # fx, fy [px]
    principal_px: float = 0.0  # cx, cy [px]
    k1: float = 0.05  # plumb_bob k1 (k2, p1, p2, k3 stay as in the model)

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: a magnitude must be finite and >= 0, got {v!r}")


def _perturbed_dict(model: Par4Params, rng: np.random.Generator, m: WorldMagnitudes) -> dict:
    def pert(base, half: float, digits: int):
        """base + U(-half, half), rounded to ``digits`` decimals (a readable file; 0.1 um and 1e-6 deg
        are far below any effect); the model's value itself when half is 0. Every quantity draws
        whatever its magnitude, so a world drawn with one magnitude set to 0 is otherwise the same."""
        b = np.asarray(base, dtype=float)
        v = rng.uniform(-1.0, 1.0, b.shape) * half
        if half == 0.0:
            return b.tolist()
        return np.round(b + v, digits).tolist()

    d = params_to_dict(model)
    r = model.robot
    legs = []
    for i in range(4):
        legs.append({
            "motor_point": pert(r.P[i], m.point, 7),
            "motor_axis_angle_deg": pert(math.degrees(float(r.alpha[i])), m.axis_angle_deg, 6),
            "arm_length": pert(r.arm_lengths[i], m.length, 7),
            "forearm_length": pert(r.forearm_lengths[i], m.length, 7),
            "parallelogram_width": pert(r.parallelogram_widths[i], m.length, 7),
            "nacelle_point": pert(r.b[i], m.point, 7),
        })
    d["robot"]["legs"] = legs
    d["robot"]["nacelle_rod"] = pert(r.nacelle_rod, m.length, 7)
    d["joint_offsets_deg"] = pert(d["joint_offsets_deg"], m.joint_offset_deg, 6)
    c = d["camera"]
    c["position"] = pert(c["position"], m.camera_position, 7)
    c["rpy_deg"] = pert(c["rpy_deg"], m.camera_angle_deg, 6)
    c["fx"], c["fy"] = pert(c["fx"], m.focal_px, 6), pert(c["fy"], m.focal_px, 6)
    c["cx"], c["cy"] = pert(c["cx"], m.principal_px, 6), pert(c["cy"], m.principal_px, 6)
    c["distortion"] = [pert(c["distortion"][0], m.k1, 6), *c["distortion"][1:]]
    return d


def _usable(world: Par4Params) -> str:
    """'' if the start pose and every scenario are reachable within the joint limits, else why not."""
    lo, hi = world.joint_limits
    for name, X in (("start_pose", world.start_pose), *world.scenarios.items()):
        try:
            q = igm(world.robot, X)
        except UnreachablePoseError as exc:
            return f"{name}: {exc}"
        if np.any(q < lo) or np.any(q > hi):
            return f"{name}: joints outside the limits"
    return ""


def draw_world(model: Par4Params, seed: int, magnitudes: WorldMagnitudes | None = None,
               max_draws: int = 100) -> Par4Params:
    """A world drawn around ``model`` with numpy's default_rng(seed) (see the module docstring).

    The same (model, seed, magnitudes) always gives the same world. Raises ValueError when
    ``max_draws`` draws in a row are unusable (magnitudes far too large for the workspace).
    """
    m = magnitudes if magnitudes is not None else WorldMagnitudes()
    rng = np.random.default_rng(seed)
    why = ""
    for _ in range(max_draws):
        try:
            world = params_from_dict(_perturbed_dict(model, rng, m))
        except ParamError as exc:
            why = str(exc)
            continue
        why = _usable(world)
        if not why:
            return world
    raise ValueError(f"no usable world in {max_draws} draws at these magnitudes (last: {why})")


def world_header(model_file: str | Path, seed: int, magnitudes: WorldMagnitudes) -> str:
    """The comment block that opens a world file: how it was drawn (to draw it again)."""
    m = magnitudes
    return "\n".join([
        "# Par4 world: the robot and camera the simulator stands for (not the model the servo uses).",
        f"# Drawn by `par4 world` with seed {seed} (numpy default_rng) from the model {model_file}",
        "# with independent uniform errors in [-m, m]:",
        f"#   lengths l_i L_i H_i h +-{m.length * 1e3:g} mm, points P_i b_i +-{m.point * 1e3:g} mm per coordinate,",
        f"#   motor axis angles +-{m.axis_angle_deg:g} deg, joint encoder offsets +-{m.joint_offset_deg:g} deg,",
        f"#   camera +-{m.camera_angle_deg:g} deg (roll, pitch, yaw), +-{m.camera_position * 1e3:g} mm per coordinate,",
        f"#   focal lengths +-{m.focal_px:g} px, principal point +-{m.principal_px:g} px, k1 +-{m.k1:g}.",
        "# Encoders: the true joint angle is the reading plus joint_offsets_deg (q = q_read + dq).",
        "",
    ])


def write_world(path: str | Path, world: Par4Params, header: str = "") -> Path:
    """Write ``world`` as a parameter file (``load_params`` reads it back exactly) under ``header``."""
    p = Path(path)
    body = yaml.safe_dump(params_to_dict(world), sort_keys=False, default_flow_style=None, width=120)
    p.write_text(header + body, encoding="utf-8")
    return p
