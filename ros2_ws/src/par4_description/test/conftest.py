"""Shared fixtures: the default parameters, a tilted camera, seeded workspace poses."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description.geometry import random_poses
from par4_description.params import Par4Params, load_params

N_RANDOM = 50


@pytest.fixture(scope="session")
def params() -> Par4Params:
    return load_params()


def tilted_camera_overrides() -> dict:
    """A camera rolled by 12 deg, pitched by -8 deg and yawed by 25 deg, placed 2.6 m from the
    middle of the legs along its own optical axis, so that every leg stays in view."""
    rpy = (12.0, -8.0, 25.0)
    from par4_description.params import rpy_to_matrix

    z_c = rpy_to_matrix(np.radians(rpy))[:, 2]
    target = np.array([0.0, 0.0, -0.55])
    position = target - 2.6 * z_c
    return {"camera.rpy_deg": list(rpy), "camera.position": [float(v) for v in position]}


@pytest.fixture(scope="session")
def tilted_params() -> Par4Params:
    return load_params(overrides=tilted_camera_overrides())


PERLEG_SEEDS = (11, 12, 13)


@pytest.fixture(scope="session")
def perleg_worlds(params: Par4Params) -> list[Par4Params]:
    """Per-leg geometries drawn around the default file (par4 world's default magnitudes: +-5 mm on
    every length and point coordinate, +-0.5 deg on the motor axes, camera +-1 deg / +-10 mm)."""
    from par4_description.world import draw_world

    return [draw_world(params, seed) for seed in PERLEG_SEEDS]


@pytest.fixture(scope="session")
def poses(params: Par4Params) -> np.ndarray:
    """The start pose followed by N_RANDOM poses drawn in the workspace (seeded)."""
    rng = np.random.default_rng(20240607)
    return np.vstack([params.start_pose[None, :], random_poses(params, N_RANDOM, rng)])
