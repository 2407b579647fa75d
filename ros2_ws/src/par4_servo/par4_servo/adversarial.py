"""Bad inputs for the servo core, for the safety campaign (tests and ``benchmarks/faults.py``; no ROS).

Each kind makes one (n_c, n_p, valid, q) that must never move the robot: the controller must
answer with zero joint velocities (or, for ``one_leg_flipped``, never use the flipped edges).
Every kind starts from the model's edges at a random workspace pose, so the input is as close to a
good one as the kind allows (unit normals, both spaces agreeing, unless the kind breaks that).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from par4_description.geometry import random_poses
from par4_description.lines import model_edges
from par4_description.params import Par4Params

__all__ = ["KINDS", "bad_input", "pixel_of"]

Input = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
ALL = np.ones((4, 2), dtype=bool)


def pixel_of(params: Par4Params, n_c: np.ndarray) -> np.ndarray:
    """The pixel normals p_n = K^-T c_n / |K^-T c_n| of camera normals (so the spaces agree)."""
    p = n_c @ params.camera.K_inv  # row-wise K^-T c_n
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _nominal(params: Par4Params, rng: np.random.Generator):
    X = random_poses(params, 1, rng, min_axis_distance=0.05)[0]
    return model_edges(params, None, X), X


def _all_flipped(params, rng) -> Input:
    me, _ = _nominal(params, rng)
    return -me.n_c, -me.n_p, ALL.copy(), me.q


def _random_unit_consistent(params, rng) -> Input:
    """Well-formed but meaningless: random unit normals, the two spaces agreeing."""
    me, _ = _nominal(params, rng)
    n_c = _unit(rng.normal(size=(4, 2, 3)))
    return n_c, pixel_of(params, n_c), ALL.copy(), me.q


def _joints_of_another_pose(params, rng) -> Input:
    """Edges of one pose with the joints of a pose at least 0.1 m away."""
    me, X = _nominal(params, rng)
    for _ in range(100):
        other, X2 = _nominal(params, rng)
        if np.linalg.norm(X2[:3] - X[:3]) >= 0.1:
            return me.n_c, me.n_p, ALL.copy(), other.q
    raise RuntimeError("no pose 0.1 m away")


def _legs_swapped(params, rng) -> Input:
    """Every leg given another leg's edges (a permutation without a fixed point: a leg left in place
    is a good measurement, which the servo may use)."""
    me, _ = _nominal(params, rng)
    order = rng.permutation(4)
    while (order == np.arange(4)).any():
        order = rng.permutation(4)
    return me.n_c[order], me.n_p[order], ALL.copy(), me.q


def _edges_swapped(params, rng) -> Input:
    """The two edges of every leg exchanged (the labels of seed eq. 3 broken)."""
    me, _ = _nominal(params, rng)
    return me.n_c[:, ::-1].copy(), me.n_p[:, ::-1].copy(), ALL.copy(), me.q


def _non_finite(params, rng) -> Input:
    me, _ = _nominal(params, rng)
    n_c, n_p, q = me.n_c.copy(), me.n_p.copy(), me.q.copy()
    target = [n_c, n_p, q][int(rng.integers(0, 3))]
    flat = target.reshape(-1)
    flat[int(rng.integers(0, flat.size))] = [np.nan, np.inf, -np.inf][int(rng.integers(0, 3))]
    return n_c, n_p, ALL.copy(), q


def _non_unit(params, rng) -> Input:
    me, _ = _nominal(params, rng)
    n_c = me.n_c * rng.uniform(1.01, 1e6)
    return n_c, me.n_p * rng.uniform(1.01, 1e6), ALL.copy(), me.q


def _spaces_disagree(params, rng) -> Input:
    """Camera normals of one pose, pixel normals of another."""
    me, _ = _nominal(params, rng)
    other, _ = _nominal(params, rng)
    return me.n_c, other.n_p, ALL.copy(), me.q


def _huge_joints(params, rng) -> Input:
    me, _ = _nominal(params, rng)
    return me.n_c, me.n_p, ALL.copy(), rng.uniform(-1e300, 1e300, 4)


def _too_few_edges(params, rng) -> Input:
    """Valid edges on legs 2 and 3 only: leg 1 or 4 missing (x_e unmeasurable)."""
    me, _ = _nominal(params, rng)
    valid = np.zeros((4, 2), dtype=bool)
    valid[1:3] = True
    return me.n_c, me.n_p, valid, me.q


def _wrong_shapes(params, rng) -> Input:
    me, _ = _nominal(params, rng)
    k = int(rng.integers(0, 3))
    if k == 0:
        return me.n_c[:3], me.n_p[:3], ALL[:3].copy(), me.q
    if k == 1:
        return me.n_c.reshape(8, 3), me.n_p, ALL.copy(), me.q
    return me.n_c, me.n_p, ALL.copy(), me.q[:3]


def _one_leg_flipped(params, rng) -> Input:
    """One edge (or both) of one leg negated: those edges must not be used."""
    me, _ = _nominal(params, rng)
    n_c, n_p = me.n_c.copy(), me.n_p.copy()
    i = int(rng.integers(0, 4))
    js = [int(rng.integers(0, 2))] if rng.random() < 0.5 else [0, 1]
    for j in js:
        n_c[i, j], n_p[i, j] = -n_c[i, j], -n_p[i, j]
    return n_c, n_p, ALL.copy(), me.q


# kind -> (maker, must the whole command be zero); one_leg_flipped: the flipped leg unused instead
KINDS: dict[str, tuple[Callable[[Par4Params, np.random.Generator], Input], bool]] = {
    "all_flipped": (_all_flipped, True),
    "random_unit_consistent": (_random_unit_consistent, True),
    "joints_of_another_pose": (_joints_of_another_pose, True),
    "legs_swapped": (_legs_swapped, True),
    "edges_swapped": (_edges_swapped, True),
    "non_finite": (_non_finite, True),
    "non_unit": (_non_unit, True),
    "spaces_disagree": (_spaces_disagree, True),
    "huge_joints": (_huge_joints, True),
    "too_few_edges": (_too_few_edges, True),
    "wrong_shapes": (_wrong_shapes, True),
    "one_leg_flipped": (_one_leg_flipped, False),
}


def bad_input(params: Par4Params, kind: str, rng: np.random.Generator) -> Input:
    """One bad input of ``kind`` (a key of :data:`KINDS`)."""
    return KINDS[kind][0](params, rng)
