"""The calibration's collection leaves out the edge sites next to other parts (PART_CLEARANCE)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from par4_bringup.calibration_collect import PART_CLEARANCE, ObservationRecorder
from par4_bringup.commands import calibrate as cmd
from par4_description.geometry import igm
from par4_description.params import load_params
from par4_servo.ideal_loop import random_pairs
from par4_sim.render import Renderer, RenderOptions
from par4_vision.occluders import projected_parts
from par4_vision.prediction import PosePredictor


def _outline_distance(uv: np.ndarray, ends: np.ndarray, half: np.ndarray, usable: np.ndarray, skip: int) -> np.ndarray:
    """(n,) distance [px] of each point to the nearest outline of the occluders but ``skip`` (brute force)."""
    best = np.full(len(uv), np.inf)
    for k in range(len(ends)):
        if k == skip or not usable[k]:
            continue
        a, d = ends[k, 0], ends[k, 1] - ends[k, 0]
        t = np.clip(((uv - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(uv - (a + t[:, None] * d), axis=1) - (half[k, 0] + t * (half[k, 1] - half[k, 0]))
        best = np.minimum(best, dist)
    return best


def test_sites_near_other_parts_are_left_out_and_the_rest_kept():
    """Pair 22's goal (leg 1 seen 46 px long across its own arm): with the clearance no recorded site
    of a leg lies within it of another part, and the sites farther away are the ones recorded
    without it."""
    params = load_params()
    X = np.asarray(random_pairs(params, 200, 1)[22][1], dtype=float)
    q = igm(params.robot, X)
    image = Renderer(params, RenderOptions()).render(q, X).image
    enc = params.encoders_from_joints(q)
    every, clear = ObservationRecorder(params), ObservationRecorder(params, part_clearance=PART_CLEARANCE)
    every.add(image, enc)
    clear.add(image, enc)
    a, b = every.observations({}), clear.observations({})
    assert 0 < len(b.points) < len(a.points)
    pred = PosePredictor(params).predict(q)
    parts = pred.parts
    ends, half, usable = projected_parts(params.camera.K, pred.axis_ends, pred.radius, parts[0], parts[1], 0.015)
    for leg in range(4):
        near_a = _outline_distance(a.points[a.leg == leg], ends, half, usable, leg)
        near_b = _outline_distance(b.points[b.leg == leg], ends, half, usable, leg)
        assert (near_b > PART_CLEARANCE - 1e-6).all()
        beyond, at_least = (near_a > PART_CLEARANCE + 1e-6).sum(), (near_a >= PART_CLEARANCE - 1e-6).sum()
        assert beyond <= len(near_b) <= at_least
    assert (a.leg == 0).sum() - (b.leg == 0).sum() >= 10  # leg 1 crosses its arm there


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_a_bad_clearance_is_refused(bad, tmp_path, capsys):
    with pytest.raises(ValueError, match="part clearance"):
        ObservationRecorder(load_params(), part_clearance=bad)
    parser = argparse.ArgumentParser(prog="par4")
    cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["calibrate", "collect", "--world", "w.yaml", "--part-clearance", str(bad),
                              "-o", str(tmp_path / "o.npz")])
    assert args.func(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--part-clearance" in err[0] and not (tmp_path / "o.npz").exists()
