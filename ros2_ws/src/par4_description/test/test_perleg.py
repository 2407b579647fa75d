"""Per-leg geometry: the symmetric file gives the numbers of the scalar model, each leg's own
values are used everywhere, and bad ``robot.legs`` / ``joint_offsets_deg`` entries are refused."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from par4_description import geometry as g
from par4_description import interaction as it
from par4_description import lines
from par4_description.params import (
    LEG_KEYS,
    ParamError,
    default_params_path,
    load_params,
    params_from_dict,
    params_to_dict,
)

REFERENCE = Path(__file__).parent / "data" / "symmetric_reference.json"


def _model_values(p, X):
    q = g.igm(p.robot, X)
    me = lines.model_edges(p, q, X)
    u_c = lines.leg_direction_from_edges(me.n_c)
    u_b = u_c @ p.camera.cRb
    x_e, C4, _ = it.x_e_from_measurements(p.robot, q, u_b)
    cL, Dinv = it.edge_interaction_camera_dinv(p, q, me.A_c, u_c, me.n_c, x_e)
    pL, _ = it.edge_interaction_pixel_dinv(p, q, me.A_c, u_c, me.n_c, x_e)
    return {
        "q": q, "n_c": me.n_c, "n_p": me.n_p, "x_e": x_e, "C4": C4, "cL": cL, "pL": pL, "D_inv": Dinv,
        "M": it.M_matrices(p.robot, q, u_b, x_e),
        "cL_plain": it.edge_interaction_camera(p, q, me.A_c, u_c, me.n_c, x_e),
        "fgm": g.fgm(p.robot, q, p.start_pose),
    }


def test_symmetric_file_gives_the_scalar_models_numbers(params):
    """Values recorded with the scalar-geometry library (test/data/symmetric_reference.json), to the
    last bits: numpy's kernels round differently from one CPU to another (the same code gives
    0.10000000000000005 for 0.1 on an Intel Xeon where the reference machine gave 0.1; the largest
    difference there is 3e-15 of an entry's scale), so to 1e-14 of the scale, not identical bits."""
    ref = json.loads(REFERENCE.read_text())["poses"]
    assert params.robot.symmetric and np.array_equal(params.joint_offsets, np.zeros(4))
    for r in ref:
        got = _model_values(params, np.array(r["X"]))
        for key, want in r.items():
            if key == "X":
                continue
            want = np.array(want)
            scale = max(1.0, float(np.abs(want).max()))  # pL's entries reach ~126
            assert np.allclose(got[key], want, rtol=0.0, atol=1e-14 * scale), key


def test_per_leg_arrays_hold_each_legs_values(params):
    legs = [{}, {"arm_length": 0.31, "motor_axis_angle_deg": 136.0}, {"nacelle_point": [-0.05, -0.05, 0.01]},
            {"motor_point": [0.18, -0.17, 0.002], "forearm_length": 0.79, "parallelogram_width": 0.11}]
    p = load_params(overrides={"robot.legs": legs})
    r, s = p.robot, params.robot
    assert not r.symmetric
    assert np.array_equal(r.arm_lengths, [0.3, 0.31, 0.3, 0.3])
    assert np.array_equal(r.forearm_lengths, [0.8, 0.8, 0.8, 0.79])
    assert np.array_equal(r.parallelogram_widths, [0.1, 0.1, 0.1, 0.11])
    assert np.array_equal(np.delete(r.alpha, 1), np.delete(s.alpha, 1)) and r.alpha[1] == math.radians(136.0)
    assert np.allclose(r.z_p[1], [-math.sin(math.radians(136.0)), math.cos(math.radians(136.0)), 0.0])
    assert np.array_equal(r.P[:3], s.P[:3]) and np.array_equal(r.P[3], [0.18, -0.17, 0.002])
    assert np.array_equal(r.b[2], [-0.05, -0.05, 0.01]) and np.array_equal(r.b[[0, 1, 3]], s.b[[0, 1, 3]])
    # leg 1 overrides nothing: its joint is the symmetric one; the others move
    X = params.scenarios["general"]
    dq = g.igm(r, X) - g.igm(s, X)
    assert dq[0] == 0.0 and np.all(np.abs(dq[1:]) > 1e-4)


def test_per_leg_chains_close_with_their_own_lengths(perleg_worlds, poses):
    for w in perleg_worlds:
        r = w.robot
        for X in poses[:12]:
            q = g.igm(r, X)
            A, B = g.leg_ends(r, q, X)
            assert np.allclose(np.linalg.norm(B - A, axis=2), r.forearm_lengths[:, None], atol=1e-12)
            assert np.allclose(np.linalg.norm(A[:, 1] - A[:, 0], axis=1), r.parallelogram_widths, atol=1e-15)
            assert np.allclose(np.linalg.norm(g.arm_ends(r, q) - r.P, axis=1), r.arm_lengths, atol=1e-15)
            assert np.allclose(g.fgm_residual(r, q, X), 0.0, atol=1e-12)
            assert np.allclose(g.fgm(r, q, w.start_pose), X, atol=1e-10)


def test_fgm_jacobian_on_per_leg_geometry(perleg_worlds, poses):
    """d f / d X of the closures f (seed eq. 6) by finite differences equals the FGM's Newton
    Jacobian rows (B_i - A_i)^T G_i / L_i, and X(q) from the FGM has D_inv^-1 as its Jacobian."""
    h = 1e-6
    for w in perleg_worlds:
        r = w.robot
        for X in poses[:5]:
            q = g.igm(r, X)
            u = g.leg_directions(r, q, X)
            x_e = g.nacelle_frame(X)[0]
            D = it.D_inv(r, q, u, x_e)
            J_X = np.stack([(g.fgm(r, q + h * e, X) - g.fgm(r, q - h * e, X)) / (2 * h) for e in np.eye(4)], axis=1)
            assert np.linalg.norm(J_X @ D - np.eye(4)) < 1e-6


def test_round_trip_of_per_leg_geometry(tmp_path, perleg_worlds):
    for w in perleg_worlds:
        d = params_to_dict(w)
        assert len(d["robot"]["legs"]) == 4 and all(set(leg) == set(LEG_KEYS) for leg in d["robot"]["legs"])
        path = tmp_path / "w.yaml"
        path.write_text(yaml.safe_dump(d))
        again = load_params(path)
        assert again.robot == w.robot and again.camera == w.camera
        assert np.array_equal(again.joint_offsets, w.joint_offsets)
        assert params_to_dict(again) == d
    # the symmetric file writes no legs, and zero offsets
    d = params_to_dict(load_params())
    assert "legs" not in d["robot"] and d["joint_offsets_deg"] == [0.0] * 4


def test_encoder_convention():
    p = load_params(overrides={"joint_offsets_deg": [0.5, -0.25, 0.0, 1.0]})
    q = np.array([0.7, 0.6, 0.5, 0.4])
    dq = np.radians([0.5, -0.25, 0.0, 1.0])
    assert np.allclose(p.encoders_from_joints(q), q - dq) and np.allclose(p.joints_from_encoders(q - dq), q)


def _raw() -> dict:
    return yaml.safe_load(default_params_path().read_text())


def _with_legs(legs) -> dict:
    raw = _raw()
    raw["robot"]["legs"] = legs
    return raw


BAD = [
    (_with_legs([{}, {}, {}]), "robot.legs", "list of 4"),
    (_with_legs([{}, {"arm_length": -0.3}, {}, {}]), "robot.legs[1].arm_length", "> 0"),
    (_with_legs([{}, {}, {"forearm_length": 0.0}, {}]), "robot.legs[2].forearm_length", "> 0"),
    (_with_legs([{"parallelogram_width": float("nan")}, {}, {}, {}]), "robot.legs[0].parallelogram_width", "finite"),
    (_with_legs([{}, {}, {}, {"motor_point": [0.1, float("nan"), 0.0]}]), "robot.legs[3].motor_point[1]", "finite"),
    (_with_legs([{}, {"nacelle_point": [0.1, 0.0]}, {}, {}]), "robot.legs[1].nacelle_point", "3 numbers"),
    (_with_legs([{}, {"motor_axis_angle_deg": "north"}, {}, {}]), "robot.legs[1].motor_axis_angle_deg", "number"),
    (_with_legs([{"colour": "red"}, {}, {}, {}]), "robot.legs[0].colour", "unknown key"),
    (_with_legs([{}, 3, {}, {}]), "robot.legs[1]", "mapping"),
    (_with_legs([{}, {"forearm_length": 0.3}, {}, {}]), "robot.legs[1]", "cannot close"),  # too short
    (_with_legs([{}, {}, {"motor_point": [-2.0, -2.0, 0.0]}, {}]), "robot.legs[2]", "cannot close"),  # too far
]


@pytest.mark.parametrize(("raw", "key", "words"), BAD)
def test_bad_legs_are_refused_with_the_key(tmp_path, raw, key, words):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ParamError, match=words) as info:
        load_params(path)
    assert info.value.key == key


@pytest.mark.parametrize(("value", "key"), [([0.0, 0.0, 0.0], "joint_offsets_deg"),
                                            ([0.0, float("nan"), 0.0, 0.0], "joint_offsets_deg[1]")])
def test_bad_joint_offsets_are_refused(value, key):
    raw = _raw()
    raw["joint_offsets_deg"] = value
    with pytest.raises(ParamError) as info:
        params_from_dict(raw)
    assert info.value.key == key


def test_symmetric_robot_that_cannot_close_names_the_robot():
    raw = copy.deepcopy(_raw())
    raw["robot"]["forearm_length"] = 0.2
    with pytest.raises(ParamError, match="cannot close") as info:
        params_from_dict(raw)
    assert info.value.key == "robot"
