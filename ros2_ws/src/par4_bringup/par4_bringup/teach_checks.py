"""How far a taught goal may miss closing the chains when the model is not calibrated (no ROS).

A goal taught in the world (the world robot at the goal, its image tracked by the vision on the
model) is checked against the joints the model reads there: the leg directions its edges give
must close each chain (seed eq. 6, :func:`par4_servo.goal.goal_from_edges`). With a calibrated
model only the image noise and the tracker leave a closure error, which the goal check's limit
(``max_closure_error``, 30 mm by default) allows. With a model that is not the robot, the exact
edges of the world do not close the model's chains either: the chain's error moves the ball joint
the joints predict, and the camera's error turns the leg directions (a degree at L = 0.8 m: 14 mm).
That closure is the model's, not the vision's, and it depends on the pose.

:func:`model_closure_sigma` states it: for a model believed to be within the stated magnitudes of
the robot (independent uniform errors in [-m, m] on every quantity, as ``par4 world`` draws them;
k1 aside, the closure being that of the lines, not of the lens), the RMS closure of each chain at
the goal pose, linearised: for each quantity k, the closure of the world's exact edges read by the
model when the world has that quantity at +m_k and at -m_k (the others the model's), half their
difference as its effect J_k m_k, and sigma_i^2 = sum_k |J_k m_k|_i^2 / 3 (the variance of a
uniform error is m^2 / 3; over the 20 worlds of the robustness study at the general goal the RMS
of the drawn closures is within 4 % of it, per chain). :func:`taught_closure_limit` allows the larger
of the calibrated model's limit and ``sigmas`` times the largest sigma_i, and never more than the
robot file's ``hardware_limits.max_closure_error``: a closure beyond it is not the model's error but
edges on another feature or another pose. The two are not added: the calibrated model's limit is
for the image noise of one frame (its closure at sigma 8: median 5 mm, 99th percentile 25 mm), and
a taught goal is one noise-free frame or the mean of 16 noisy ones, whose noise closure is a few
millimetres, small beside the model's (3 sigma at the general goal: 46 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import igm
from par4_description.lines import model_edges
from par4_description.measured import arm_terms, closure_vectors
from par4_description.params import Par4Params, params_from_dict, params_to_dict
from par4_description.world import WorldMagnitudes

__all__ = ["TaughtClosure", "model_closure_sigma", "taught_closure_limit", "world_closure"]

BASE_CLOSURE = 0.03  # [m] the goal check's limit for a calibrated model (the servo's max_closure_error default)
SIGMAS = 3.0  # [-] the model's allowance in units of its RMS closure (a sum of ~50 uniform terms: ~99.7 %)


@dataclass(frozen=True)
class TaughtClosure:
    """limit [m] for goal_from_edges' ``max_closure``; sigma (4,) [m] the model's RMS closure per chain;
    base [m], sigmas [-], ceiling [m] as used."""

    limit: float
    sigma: np.ndarray
    base: float
    sigmas: float
    ceiling: float

    def text(self) -> str:
        return (f"closure allowed {self.limit * 1e3:.1f} mm = min({self.ceiling * 1e3:.0f}, max("
                f"{self.base * 1e3:.0f}, {self.sigmas:g} x {float(np.max(self.sigma)) * 1e3:.1f})) mm")


def world_closure(world: Par4Params, model: Par4Params, X: np.ndarray) -> np.ndarray:
    """The closure vectors (4, 3) [m] of the world's exact edges at its pose X, read by the model with
    the joints it reads there (zero when the world is the model)."""
    X = np.asarray(X, dtype=float)
    q_world = igm(world.robot, X)
    n_p = model_edges(world, q_world, X, CameraModel(world.camera)).n_p
    n_c = CameraModel(model.camera).camera_line_from_pixel(n_p)
    q_model = model.joints_from_encoders(world.encoders_from_joints(q_world))
    return closure_vectors(model, arm_terms(model, q_model), n_c)


def _explicit(model: Par4Params) -> dict:
    """The model's file layout with every leg's geometry written out (the keys a world perturbs)."""
    d = params_to_dict(model)
    r = model.robot
    d["robot"]["legs"] = [{
        "motor_point": [float(v) for v in r.P[i]],
        "motor_axis_angle_deg": math.degrees(float(r.alpha[i])),
        "arm_length": float(r.arm_lengths[i]),
        "forearm_length": float(r.forearm_lengths[i]),
        "parallelogram_width": float(r.parallelogram_widths[i]),
        "nacelle_point": [float(v) for v in r.b[i]],
    } for i in range(4)]
    d["robot"]["nacelle_rod"] = float(r.nacelle_rod)
    return d


def _quantities(m: WorldMagnitudes) -> list[tuple[tuple, float]]:
    """(path into the file layout, half-width m) of every quantity a world perturbs (k1 aside)."""
    out: list[tuple[tuple, float]] = []
    for i in range(4):
        leg = ("robot", "legs", i)
        out += [((*leg, "motor_point", c), m.point) for c in range(3)]
        out += [((*leg, "motor_axis_angle_deg"), m.axis_angle_deg)]
        out += [((*leg, key), m.length) for key in ("arm_length", "forearm_length", "parallelogram_width")]
        out += [((*leg, "nacelle_point", c), m.point) for c in range(3)]
    out += [(("robot", "nacelle_rod"), m.length)]
    out += [(("joint_offsets_deg", i), m.joint_offset_deg) for i in range(4)]
    out += [(("camera", "position", c), m.camera_position) for c in range(3)]
    out += [(("camera", "rpy_deg", c), m.camera_angle_deg) for c in range(3)]
    out += [(("camera", key), m.focal_px) for key in ("fx", "fy")]
    out += [(("camera", key), m.principal_px) for key in ("cx", "cy")]
    return [(path, half) for path, half in out if half > 0.0]


def _set(d: dict, path: tuple, value: float) -> None:
    for key in path[:-1]:
        d = d[key]
    d[path[-1]] = value


def _get(d: dict, path: tuple) -> float:
    for key in path:
        d = d[key]
    return float(d)


def model_closure_sigma(model: Par4Params, X: np.ndarray, magnitudes: WorldMagnitudes | None = None) -> np.ndarray:
    """The RMS closure (4,) [m] of each chain at pose X that a model within ``magnitudes`` of the
    robot shows on the robot's exact edges, linearised (module docstring)."""
    m = magnitudes if magnitudes is not None else WorldMagnitudes()
    d = _explicit(model)
    var = np.zeros(4)
    for path, half in _quantities(m):
        v0 = _get(d, path)
        ends = []
        for sign in (1.0, -1.0):
            _set(d, path, v0 + sign * half)
            ends.append(world_closure(params_from_dict(d), model, X))
        _set(d, path, v0)
        effect = 0.5 * (ends[0] - ends[1])  # J_k m_k, (4, 3)
        var += (effect * effect).sum(axis=1) / 3.0
    return np.sqrt(var)


def taught_closure_limit(model: Par4Params, X: np.ndarray, magnitudes: WorldMagnitudes | None = None,
                         base: float = BASE_CLOSURE, sigmas: float = SIGMAS) -> TaughtClosure:
    """The closure a goal taught at pose X may show with a model within ``magnitudes`` of the robot
    (module docstring): min(hardware_limits.max_closure_error, max(base, sigmas x max_i sigma_i))."""
    sigma = model_closure_sigma(model, X, magnitudes)
    ceiling = float(model.hardware_limits.max_closure_error)
    limit = min(ceiling, max(base, sigmas * float(np.max(sigma))))
    return TaughtClosure(limit=limit, sigma=sigma, base=base, sigmas=sigmas, ceiling=ceiling)
