"""benchmarks/goal_noise.py: how well the image sees a goal's rotation under noise."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_PATH = Path(__file__).parents[1] / "benchmarks" / "goal_noise.py"
sys.path.insert(0, str(_PATH.parent))
_SPEC = importlib.util.spec_from_file_location("goal_noise", _PATH)
goal_noise = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(goal_noise)


def _task(index: int) -> dict:
    return {"index": index, "pairs": 200, "seed": 1, "noise": 8.0, "frames": 60}


def test_a_goal_on_the_far_side_sees_the_rotation_far_more_weakly():
    """Pair 20 (reached at sigma 8) against pair 22 (settled 0.92 deg off): measured 0.076 against
    2.1-2.3 deg per frame over 500-2500 frames."""
    well, weak = goal_noise.measure_goal(_task(20)), goal_noise.measure_goal(_task(22))
    assert well["frames"] == weak["frames"] == 60
    assert weak["rot_sensitivity"] > 2 * well["rot_sensitivity"]
    assert weak["rot_noise_deg"] > 5 * well["rot_noise_deg"] and well["rot_noise_deg"] < 0.25
    assert abs(well["rot_bias_deg"]) < 0.1


def test_the_table_groups_goals_by_their_rotation_noise():
    rows = [{"index": 0, "rot_noise_deg": 0.1, "rot_sensitivity": 200.0, "rot_bias_deg": 0.01},
            {"index": 1, "rot_noise_deg": 1.5, "rot_sensitivity": 600.0, "rot_bias_deg": -0.2},
            {"index": 2, "error": "leg 1 not found"}]
    text = goal_noise.table(rows, {0: True, 1: False})
    assert "| 0-0.25 | 1 | 1 of 1 | 200 | 0.010 |" in text and "| 1-inf | 1 | 0 of 1 | 600 | 0.200 |" in text
    assert "0.25-0.5" not in text
