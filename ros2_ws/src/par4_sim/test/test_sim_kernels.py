"""The simulator's compiled Newton steps (par4_sim.sim_kernels) against the numpy steps they replace."""

import math

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.geometry import random_poses
from par4_sim.sim_kernels import closure_newton
from par4_sim.simulation import Simulation

PARAMS = load_params()


def numpy_newton(s: Simulation, X0: np.ndarray, A: np.ndarray, steps: int) -> tuple[np.ndarray, bool]:
    """The oracle: the same steps in numpy (einsum residual, np.linalg.solve)."""
    X = X0.copy()
    for _ in range(steps):
        c, s_ = math.cos(X[3]), math.sin(X[3])
        d = X[:3] + s._b - A
        d[:, 0] -= s._eps_h * s_
        d[:, 1] += s._eps_h * c
        f = (np.einsum("ij,ij->i", d, d) - s._L2) * s._inv_2L
        if float(np.max(np.abs(f))) < 1e-12:
            return X, True
        J = np.empty((4, 4))
        J[:, :3] = d
        J[:, 3] = -s._eps_h * (d[:, 0] * c + d[:, 1] * s_)
        X -= np.linalg.solve(J, f * s._L)
        if not np.all(np.isfinite(X)):
            return X, False
    return X, False


def _kernel(s: Simulation, X0: np.ndarray, A: np.ndarray, steps: int):
    return closure_newton(X0, A, s._b, s._eps_h, s._L, s._L2, s._inv_2L, steps)


@pytest.mark.parametrize("spread", [1e-5, 1e-3, 3e-2])
def test_the_kernel_takes_the_numpy_steps(spread):
    s = Simulation(PARAMS, PARAMS.start_pose)
    rng = np.random.default_rng(1)
    converged = 0
    for X in random_poses(PARAMS, 60, rng):
        q = igm(PARAMS.robot, X)
        A = s._arm_ends(q)
        X0 = X + rng.normal(0.0, spread, 4)
        for steps in (1, 2, 6):
            got, ok = _kernel(s, X0, A, steps)
            want, ok_ref = numpy_newton(s, X0, A, steps)
            assert ok == ok_ref
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-13)  # the same steps, to rounding
            converged += ok
    assert converged >= 50  # most converge within 6 steps of a warm start: the success path is tested


def test_the_kernel_stops_on_non_finite_and_singular_input():
    s = Simulation(PARAMS, PARAMS.start_pose)
    A = s._arm_ends(s.q)
    _, ok = _kernel(s, np.array([np.nan, 0.0, -0.9, 0.0]), A, 6)
    assert not ok
    with pytest.raises(np.linalg.LinAlgError):  # all the chains' directions in one plane: J singular
        _kernel(s, np.zeros(4), np.zeros((4, 3)) + s._b, 6)


def test_simulation_fgm_unchanged_on_a_path():
    s = Simulation(PARAMS, PARAMS.start_pose)
    for k in range(50):
        s.command([0.3, -0.2, 0.25, -0.1], k * 0.002)
        s.advance_to((k + 1) * 0.002)
        np.testing.assert_allclose(igm(PARAMS.robot, s.X), s.q, atol=1e-9)


def test_arm_ends_kernel_equals_the_numpy_form():
    s = Simulation(PARAMS, PARAMS.start_pose)
    rng = np.random.default_rng(2)
    for _ in range(50):
        q = rng.uniform(-1.5, 1.5, 4)
        cq, sq = np.cos(q), np.sin(q)
        want = s._P + PARAMS.robot.arm_lengths[:, None] * np.stack((cq * s._ca, cq * s._sa, -sq), axis=1)
        assert np.array_equal(s._arm_ends(q), want)
