"""Calibration from leg edges (par4_description.calibration) on ideal edge points (no images)."""

from __future__ import annotations

import numpy as np
import pytest

from par4_description import calibration as cal
from par4_description.geometry import igm, random_poses
from par4_description.params import load_params
from par4_description.world import draw_world


@pytest.fixture(scope="module")
def model():
    return load_params()


@pytest.fixture(scope="module")
def world(model):
    return draw_world(model, 5)


def configs(model, n, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([igm(model.robot, X) for X in random_poses(model, n, rng, min_axis_distance=0.1)])


@pytest.fixture(scope="module")
def solved(model, world):
    obs = cal.ideal_observations(world, model, configs(model, 16), points_per_edge=6)
    return obs, cal.solve(obs, model, estimate_k1=True)


def test_jacobian_matches_central_differences(model, world):
    obs = cal.ideal_observations(world, model, configs(model, 4, seed=3), points_per_edge=3)
    prob = cal.Problem(obs, model, estimate_k1=True)
    v = prob.v0 + np.random.default_rng(1).normal(0.0, 1e-3, cal.NP) * (cal.SCALE / 1e-3)  # away from the model
    J = prob.jacobian(v)
    for k in range(cal.NP):
        h = 1e-6
        vp, vm = v.copy(), v.copy()
        vp[k] += h
        vm[k] -= h
        fd = (prob.residual(vp, update=False) - prob.residual(vm, update=False)) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(fd))))
        assert np.max(np.abs(J[:, k] - fd)) < 1e-5 * scale, cal.NAMES[k]


def test_recovers_a_perturbed_world_from_noise_free_edges(model, world, solved):
    obs, sol = solved
    assert sol.rms_before > 1.0
    assert sol.rms_after < 1e-4
    err = cal.error_summary(cal.effective_errors(sol.v, cal.vector_from_params(world), cal.vector_from_params(model)))
    assert err["lengths_points_mm"] < 0.1
    assert err["camera_position_mm"] < 0.1
    assert err["camera_angle_deg"] < 0.01
    assert err["joint_offset_deg"] < 0.005
    assert err["axis_angle_deg"] < 0.005
    assert err["k1"] < 1e-4


def test_unobservable_widths_are_reported_and_held(model, solved):
    _, sol = solved
    held = {u["fixed"] for u in sol.ident.unobservable}
    assert held == {"H1", "H2", "H3", "H4"}
    for i in range(4):
        assert sol.params.robot.parallelogram_widths[i] == model.robot.parallelogram_widths[i]
        assert f"H{i + 1}" not in sol.std
        assert f"H{i + 1}" in sol.report()["held"]
    assert sol.ident.condition > 1.0 and np.isfinite(sol.ident.condition)
    assert all(s >= 0.0 for s in sol.std.values())


def test_gauge_change_is_invisible(model, world):
    obs = cal.ideal_observations(world, model, configs(model, 5, seed=2), points_per_edge=4)
    g = cal.gauge_params(world, model)
    assert not np.allclose(cal.vector_from_params(g), cal.vector_from_params(world))
    prob = cal.Problem(obs, g)
    assert np.max(np.abs(prob.residual(prob.v0))) < 1e-7


def test_calibrated_file_loads(tmp_path, model, solved):
    _, sol = solved
    path = cal.write_calibrated(tmp_path / "cal.yaml", sol, cal.calibration_header(sol, "obs.npz", "par4.yaml"))
    text = path.read_text()
    assert text.startswith("# Par4 model calibrated")
    p = load_params(path)
    assert np.allclose(cal.vector_from_params(p), sol.v, atol=1e-9)


def test_too_few_configurations(model, world):
    obs = cal.ideal_observations(world, model, configs(model, 4), points_per_edge=4)
    with pytest.raises(cal.CalibrationError, match="too few configurations: 4"):
        cal.solve(obs, model)


def test_all_at_one_pose(model, world):
    q = np.repeat(configs(model, 1), 12, axis=0)
    obs = cal.ideal_observations(world, model, q, points_per_edge=4)
    with pytest.raises(cal.CalibrationError, match="all 12 are at one pose"):
        cal.solve(obs, model)


def test_leg_never_seen(model, world):
    obs = cal.ideal_observations(world, model, configs(model, 10), points_per_edge=4)
    keep = obs.leg != 2
    obs = cal.Observations(obs.q_read, obs.points[keep], obs.config[keep], obs.leg[keep], obs.edge[keep])
    with pytest.raises(cal.CalibrationError, match="leg 3 is never seen"):
        cal.solve(obs, model)


def test_corrupt_and_empty_files(tmp_path, model, world):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file at all")
    with pytest.raises(cal.CalibrationError, match="corrupt"):
        cal.Observations.load(bad)
    with pytest.raises(cal.CalibrationError, match="no such file"):
        cal.Observations.load(tmp_path / "missing.npz")
    empty = cal.Observations(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, int), np.zeros(0, int))
    with pytest.raises(cal.CalibrationError, match="empty"):
        empty.save(tmp_path / "empty.npz") and cal.Observations.load(tmp_path / "empty.npz")
        cal.Observations.load(tmp_path / "empty.npz")
    obs = cal.ideal_observations(world, model, configs(model, 2), points_per_edge=3)
    obs.save(tmp_path / "ok.npz")
    back = cal.Observations.load(tmp_path / "ok.npz")
    assert np.array_equal(back.points, obs.points) and np.array_equal(back.X_true, obs.X_true)
    (tmp_path / "trunc.npz").write_bytes((tmp_path / "ok.npz").read_bytes()[:200])
    with pytest.raises(cal.CalibrationError, match="corrupt"):
        cal.Observations.load(tmp_path / "trunc.npz")


def test_unknown_fixed_parameter(model, world):
    obs = cal.ideal_observations(world, model, configs(model, 2), points_per_edge=3)
    with pytest.raises(cal.CalibrationError, match="unknown parameter 'bogus'"):
        cal.Problem(obs, model, fixed=("bogus",))
