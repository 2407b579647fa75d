"""plumb_bob distortion: against OpenCV's projection, its Jacobian against finite differences, and the inverse."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from par4_description.distortion import distort, distort_jacobian, undistort

RNG = np.random.default_rng(7)
D_CASES = [
    np.array([-0.05, 0.0, 0.0, 0.0, 0.0]),
    np.array([0.05, -0.02, 0.001, -0.002, 0.004]),
    np.array([-0.2, 0.08, -0.003, 0.002, -0.01]),
]


@pytest.mark.parametrize("D", D_CASES)
def test_distort_matches_opencv(D):
    xy = RNG.uniform(-0.35, 0.35, size=(50, 2))
    pts = np.concatenate((xy, np.ones((50, 1))), axis=1)
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), D)
    np.testing.assert_allclose(distort(xy, D), uv.reshape(-1, 2), atol=1e-12)


@pytest.mark.parametrize("D", D_CASES)
def test_jacobian_against_finite_differences(D):
    xy = RNG.uniform(-0.35, 0.35, size=(20, 2))
    h = 1e-7
    fd = np.stack(
        [(distort(xy + h * np.eye(2)[k], D) - distort(xy - h * np.eye(2)[k], D)) / (2 * h) for k in range(2)], axis=-1
    )
    np.testing.assert_allclose(distort_jacobian(xy, D), fd, atol=1e-7)


@pytest.mark.parametrize("D", D_CASES)
def test_undistort_inverts_distort(D):
    xy = RNG.uniform(-0.35, 0.35, size=(100, 2))
    np.testing.assert_allclose(undistort(distort(xy, D), D), xy, atol=1e-12)


def test_zero_distortion_is_identity_and_bad_coefficients_are_refused():
    xy = RNG.uniform(-0.3, 0.3, size=(5, 2))
    np.testing.assert_array_equal(distort(xy, np.zeros(5)), xy)
    np.testing.assert_array_equal(undistort(xy, np.zeros(5)), xy)
    with pytest.raises(ValueError, match="5 plumb_bob"):
        distort(xy, np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        distort(xy, np.array([np.nan, 0, 0, 0, 0]))
