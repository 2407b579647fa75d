"""Transforms of the Par4 frames and the tf2-style lookup over them."""

import math

import numpy as np
import pytest

from par4_description import load_params, names
from par4_description.geometry import arm_ends, arm_frames, igm, leg_ends
from par4_description.tf import (
    TfLookupError,
    TfTree,
    Transform,
    camera_transform,
    matrix_to_quaternion,
    quaternion_to_matrix,
    robot_transforms,
)


def random_rotation(rng):
    q = rng.normal(size=4)
    return quaternion_to_matrix(q / np.linalg.norm(q))


def test_quaternions_round_trip_through_every_branch():
    rng = np.random.default_rng(3)
    mats = [random_rotation(rng) for _ in range(200)]
    mats += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]), np.eye(3)]
    for R in mats:
        q = matrix_to_quaternion(R)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[3] >= 0.0
        np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-12)
    # a known one: 90 deg about z
    np.testing.assert_allclose(matrix_to_quaternion(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])),
                               (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)), atol=1e-15)


def test_camera_and_robot_transforms_are_the_model():
    params = load_params()
    cam = camera_transform(params.camera)
    assert (cam.parent, cam.child) == (names.BASE_FRAME, names.CAMERA_FRAME)
    T = cam.matrix()
    np.testing.assert_allclose(T[:3, :3], params.camera.bRc, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], params.camera.btc)
    X = np.array([0.05, -0.03, -0.85, math.radians(12.0)])
    q = igm(params.robot, X)
    ts = {t.child: t for t in robot_transforms(params.robot, q, X)}
    assert set(ts) == {names.NACELLE_FRAME, *names.ARM_FRAMES}
    nacelle = ts[names.NACELLE_FRAME].matrix()
    np.testing.assert_allclose(nacelle[:3, 3], X[:3])
    assert math.isclose(math.atan2(nacelle[1, 0], nacelle[0, 0]), X[3], abs_tol=1e-12)
    x_p, _y, _z = arm_frames(params.robot, q)
    A = arm_ends(params.robot, q)
    for i, frame in enumerate(names.ARM_FRAMES):  # the arm end is (l, 0, 0) in its arm frame
        T = ts[frame].matrix()
        np.testing.assert_allclose(T[:3, :3] @ [params.robot.arm_length, 0.0, 0.0] + T[:3, 3], A[i], atol=1e-12)
        np.testing.assert_allclose(T[:3, :3], np.column_stack((x_p[i], _y[i], _z[i])), atol=1e-12)
    assert leg_ends(params.robot, q, X)[0].shape == (4, 2, 3)


def test_lookup_chains_inverts_and_interpolates():
    tree = TfTree()
    Rz = lambda a: Transform("", "", (0, 0, 0), matrix_to_quaternion(  # noqa: E731
        np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]))).rotation
    tree.add(Transform("base", "cam", (0.0, 0.0, -2.5), (0.0, 0.0, 0.0, 1.0)), 0, static=True)
    tree.add(Transform("base", "arm", (1.0, 0.0, 0.0), Rz(0.0)), 100, static=False)
    tree.add(Transform("base", "arm", (3.0, 0.0, 0.0), Rz(1.0)), 200, static=False)
    # arm -> cam at t = 150: halfway (translation 2, rotation 0.5 rad)
    T = tree.lookup("cam", "arm", 150)
    p = T @ np.array([1.0, 0.0, 0.0, 1.0])  # the point (1, 0, 0) of the arm frame, in the camera frame
    np.testing.assert_allclose(p[:3], [2.0 + math.cos(0.5), math.sin(0.5), 2.5], atol=1e-12)
    np.testing.assert_allclose(tree.lookup("arm", "cam", 150), np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(tree.lookup("cam", "cam", 5), np.eye(4))
    with pytest.raises(TfLookupError, match="outside"):
        tree.lookup("cam", "arm", 250)  # no extrapolation
    with pytest.raises(TfLookupError, match="no chain"):
        tree.lookup("cam", "elsewhere", 150)
