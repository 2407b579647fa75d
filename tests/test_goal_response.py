"""benchmarks/goal_response.py: how faithfully the tracked edges follow the pose at a goal."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np

_PATH = Path(__file__).parents[1] / "benchmarks" / "goal_response.py"
sys.path.insert(0, str(_PATH.parent))
_SPEC = importlib.util.spec_from_file_location("goal_response", _PATH)
goal_response = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(goal_response)


def _task(index: int) -> dict:
    return {"index": index, "pairs": 200, "seed": 1, "scales": [1.0], "tracker": {}, "servo": {}}


def test_a_goal_where_the_image_hardly_moves_with_the_rotation_is_seen_the_wrong_way():
    """Pair 20 (reached noise-free) against pair 22 (settled off target): measured worst rotation
    responses 0.60 and -13.1, positions 0.95-1.03 and 0.40-1.03; 0.0071 against 0.0016 px of edge
    motion for 0.01 deg."""
    well, weak = goal_response.measure_goal(_task(20)), goal_response.measure_goal(_task(22))
    for row in (well, weak):
        assert {o["coord"] for o in row["offsets"]} == set(goal_response.COORDS) and len(row["offsets"]) == 8
        for o in row["offsets"]:
            if o["coord"] in ("x", "y"):  # the position is seen as it is at both goals
                assert 0.8 < o["response"] < 1.2
    assert 0.4 <= well["theta_response_worst"] <= 2.0
    assert weak["theta_response_worst"] < 0.0  # the law would turn away from the goal
    assert weak["image_motion_px"]["theta"] < 0.5 * well["image_motion_px"]["theta"]


def test_the_image_motion_is_the_edges_own_displacement():
    """A pure x offset moves every edge end by at most what the offset's own image motion says,
    and twice the offset about twice as far (first order)."""
    from par4_description.params import load_params
    from par4_servo.ideal_loop import random_pairs

    params = load_params()
    X = np.asarray(random_pairs(params, 200, 1)[20][1], dtype=float)
    one = goal_response.edge_end_motion_px(params, X, np.array([1e-4, 0.0, 0.0, 0.0]))
    two = goal_response.edge_end_motion_px(params, X, np.array([2e-4, 0.0, 0.0, 0.0]))
    assert one > 0.01 and math.isclose(two, 2.0 * one, rel_tol=0.02)
    assert goal_response.edge_end_motion_px(params, X, np.zeros(4)) < 1e-9


def test_the_tables_group_goals_by_response_and_name_the_runs():
    rows = [{"index": 0, "theta_response_worst": 1.1, "image_motion_px": {"theta": 0.008}},
            {"index": 1, "theta_response_worst": -3.0, "image_motion_px": {"theta": 0.002}},
            {"index": 2, "error": "leg 1 not found"}]
    classes = {0: "reached", 1: "off target"}
    text = goal_response.table(rows, classes, lambda r: r.get("theta_response_worst"), "response")
    assert "| 0.7-1.3 | 1 | 1 of 1 | 0 | 0 | 0 |" in text
    assert "| outside 0.4-2 or negative | 1 | 0 of 1 | 1 | 0 | 0 |" in text and "0.4-2, not above" not in text
    text = goal_response.table(rows, classes, lambda r: r.get("image_motion_px", {}).get("theta"), "motion",
                               goal_response.MOTION_BANDS)
    assert "| below 0.003 | 1 | 0 of 1 | 1 | 0 | 0 |" in text and "| 0.006 and more | 1 | 1 of 1 |" in text


def test_a_goal_is_taught_and_offset_in_a_drawn_world():
    """World 17's random goal of benchmarks/robustness.py (missed there by 0.26 mm / 0.10 deg) against
    its general goal (reached): measured worst rotation responses -2.8 / 3.3 and 0.99 / 1.2 with k1
    0.05, 0.0020 against 0.0088 px of edge motion for 0.01 deg."""
    base = {**_task(0), "world_seed": 17, "k1": 0.05}
    general = goal_response.measure_goal({**base, "goal": [0.1, -0.1, -0.85, 20.0]})
    weak = goal_response.measure_goal({**base, "index": 1, "goal": [0.125506, 0.0964, -0.755484, 5.9773]})
    assert general["goal"][3] == 20.0 and abs(weak["goal"][1] - 0.0964) < 1e-12
    assert 0.4 <= general["theta_response_worst"] <= 2.0
    assert not 0.4 <= weak["theta_response_worst"] <= 2.0
    assert weak["image_motion_px"]["theta"] < 0.5 * general["image_motion_px"]["theta"]
    nominal = goal_response.measure_goal({**_task(0), "goal": [0.1, -0.1, -0.85, 20.0]})
    assert nominal["image_motion_px"]["x"] != general["image_motion_px"]["x"]  # the world's geometry, not the model's
