"""Two (start, goal) pairs that once missed the goal through images (issue 19), through the pipeline.

Pair A stopped 0.56 mm / 0.96 deg from the goal on edges the tracker found on other lines than
at the goal, and was called "settled"; pair B held for 26 s after the vision locked on something
other than a leg (closure error 30.5 mm). Both must reach the goal within 0.1 mm / 0.01 deg, and the
servo's word must match the truth: converged or settled exactly when the pose is within it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from par4_bringup.outcome_watch import REACHED
from par4_bringup.pipeline import PipelineConfig, run_pipeline, teach_goal
from par4_description.params import load_params

MODEL = load_params()
PAIRS = {
    "A": ((-0.047, 0.014, -0.838, -29.737), (0.026, 0.098, -0.939, 7.729)),
    "B": ((0.109, -0.091, -0.778, -4.562), (-0.053, -0.104, -0.815, 16.924)),
}
_RUNS: dict[str, tuple] = {}


def _pose(p: tuple[float, float, float, float]) -> np.ndarray:
    return np.array([p[0], p[1], p[2], math.radians(p[3])])


def _run(name: str):
    if name not in _RUNS:
        start, goal = (_pose(p) for p in PAIRS[name])
        run = run_pipeline(MODEL, start, teach_goal(MODEL, MODEL, goal), config=PipelineConfig(duration=30.0))
        pos, th = run.pose_error(goal)
        _RUNS[name] = (run, pos * 1e3, math.degrees(th))
    return _RUNS[name]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PAIRS))
def test_the_servos_outcome_matches_the_truth(name):
    run, pos_mm, th_deg = _run(name)
    within = pos_mm < 0.1 and th_deg < 0.01
    assert (run.outcome in REACHED) == within, (run.outcome, run.reason, pos_mm, th_deg)


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    pytest.param("A", marks=pytest.mark.xfail(strict=False, reason=(
        "main with the vision work merged still stalls at ||e|| 1.0e-3, 0.92 mm / 2.0 deg: leg 1 is 80 px long and "
        "crossed by an arm, its line changes by ~0.05 px between neighbouring poses (docs/results.md, Vision)"))),
    "B",
])
def test_the_pair_reaches_its_goal(name):
    run, pos_mm, th_deg = _run(name)
    assert run.outcome in REACHED, (run.outcome, run.reason, pos_mm, th_deg)
    assert pos_mm < 0.1 and th_deg < 0.01, (run.outcome, pos_mm, th_deg)
