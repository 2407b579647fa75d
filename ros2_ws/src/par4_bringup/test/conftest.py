"""Fixtures of the par4_bringup tests: the parameters and rendered frames with their truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from par4_description.geometry import igm
from par4_description.params import Par4Params, load_params
from par4_sim.render import Renderer, RenderOptions, RenderResult
from par4_vision.evaluation import all_leg_edges


@dataclass
class Frame:
    q: np.ndarray
    X: np.ndarray
    res: RenderResult
    all_edges: np.ndarray


class Scene:
    """Frames of the default robot from a noise-free and a noisy renderer (seeded)."""

    def __init__(self, params: Par4Params) -> None:
        self.params = params
        self.clean = Renderer(params, RenderOptions(noise_sigma=0.0, seed=1))
        self.noisy = Renderer(params, RenderOptions(noise_sigma=8.0, seed=2))

    def frame(self, X: np.ndarray, noise: bool = False) -> Frame:
        X = np.asarray(X, dtype=float)
        q = igm(self.params.robot, X)
        res = (self.noisy if noise else self.clean).render(q, X)
        return Frame(q=q, X=X, res=res, all_edges=all_leg_edges(self.params, q, X))


@pytest.fixture(scope="session")
def params() -> Par4Params:
    return load_params()


@pytest.fixture(scope="session")
def scene(params) -> Scene:
    return Scene(params)
