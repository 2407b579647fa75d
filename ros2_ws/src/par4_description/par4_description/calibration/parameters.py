"""The calibration's parameter vector (:data:`NAMES`: metres and radians) and its conversion to and
from a parameter set (par4_description.calibration has the model and the gauge)."""

from __future__ import annotations

import math

import numpy as np

from ..params import Par4Params, params_from_dict, params_to_dict


def _names() -> list[str]:
    n = ["camera.x", "camera.y", "camera.z", "camera.roll", "camera.pitch", "camera.yaw"]
    for i in range(1, 5):
        n += [f"P{i}.x", f"P{i}.y", f"P{i}.z", f"alpha{i}", f"l{i}", f"L{i}", f"H{i}", f"b{i}.x", f"b{i}.y", f"b{i}.z"]
    n += ["h", "dq1", "dq2", "dq3", "dq4", "k1"]
    return n


NAMES: list[str] = _names()
NP = len(NAMES)  # 52
IDX = {n: k for k, n in enumerate(NAMES)}
ANGLES = {k for k, n in enumerate(NAMES) if n.startswith(("camera.r", "camera.p", "camera.yaw", "alpha", "dq"))}
K1 = IDX["k1"]
# Scale of each parameter in the solver and in the identifiability figures: 1 mm, 1 mrad, 0.01 (k1)
SCALE = np.array([1e-2 if k == K1 else 1e-3 for k in range(NP)])


class CalibrationError(ValueError):
    """The data cannot give a calibration (too few configurations, a leg never seen, ...)."""


def _leg(i: int, k: int) -> int:
    return 6 + 10 * i + k


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`par4_description.params.rpy_to_matrix` (|pitch| < 90 deg): -> (roll, pitch, yaw)."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def vector_from_params(p: Par4Params) -> np.ndarray:
    """The full parameter vector (NP,) of a parameter set (metres, radians)."""
    r, c = p.robot, p.camera
    v = np.zeros(NP)
    v[0:3] = c.btc
    v[3:6] = c.rpy
    for i in range(4):
        v[_leg(i, 0):_leg(i, 3)] = r.P[i]
        v[_leg(i, 3)] = r.alpha[i]
        v[_leg(i, 4)] = r.arm_lengths[i]
        v[_leg(i, 5)] = r.forearm_lengths[i]
        v[_leg(i, 6)] = r.parallelogram_widths[i]
        v[_leg(i, 7):_leg(i, 10)] = r.b[i]
    v[IDX["h"]] = r.nacelle_rod
    v[IDX["dq1"]:IDX["dq1"] + 4] = p.joint_offsets
    v[K1] = c.D[0]
    return v


def params_dict_from_vector(model: Par4Params, v: np.ndarray) -> dict:
    """The model's file layout with the calibrated quantities of ``v`` put in (file units)."""
    d = params_to_dict(model)
    legs = []
    for i in range(4):
        legs.append({
            "motor_point": [float(x) for x in v[_leg(i, 0):_leg(i, 3)]],
            "motor_axis_angle_deg": math.degrees(float(v[_leg(i, 3)])),
            "arm_length": float(v[_leg(i, 4)]),
            "forearm_length": float(v[_leg(i, 5)]),
            "parallelogram_width": float(v[_leg(i, 6)]),
            "nacelle_point": [float(x) for x in v[_leg(i, 7):_leg(i, 10)]],
        })
    d["robot"]["legs"] = legs
    d["robot"]["nacelle_rod"] = float(v[IDX["h"]])
    d["joint_offsets_deg"] = [math.degrees(float(a)) for a in v[IDX["dq1"]:IDX["dq1"] + 4]]
    d["camera"]["position"] = [float(x) for x in v[0:3]]
    d["camera"]["rpy_deg"] = [math.degrees(float(a)) for a in v[3:6]]
    d["camera"]["distortion"] = [float(v[K1]), *[float(x) for x in d["camera"]["distortion"][1:]]]
    return d


def params_from_vector(model: Par4Params, v: np.ndarray) -> Par4Params:
    """A validated parameter set: the model with the quantities of ``v``."""
    return params_from_dict(params_dict_from_vector(model, v))
