"""benchmarks/convergence.py names each failed run by what its record shows."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from par4_description.params import load_params
from par4_sim.simulation import SimStatus

_PATH = Path(__file__).parents[1] / "benchmarks" / "convergence.py"
_SPEC = importlib.util.spec_from_file_location("convergence", _PATH)
conv = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(conv)
PARAMS = load_params()


def _run(outcome: str, reason: str = "", n: int = 500, X=None, valid: int = 8, sim=SimStatus.MOVING):
    X = np.tile(PARAMS.start_pose, (n, 1)) if X is None else X
    v = np.zeros((n, 8), dtype=bool)
    v[:, :valid] = True
    return SimpleNamespace(outcome=outcome, reason=reason, reasons=[reason], X=X, t=np.arange(n) * 0.004, valid=v,
                           sim_status=np.full(n, int(sim)))


def test_classes():
    assert conv.classify(_run("settled"), PARAMS, True, None) == ("reached", [])
    assert conv.classify(_run("settled"), PARAMS, False, None)[0] == "off target"
    held = _run("held", "servo holding: leg directions from the edges are inconsistent with the joints (closure)")
    assert conv.classify(held, PARAMS, False, None)[0] == "wrong lock"
    assert conv.classify(_run("stalled"), PARAMS, False, np.full((4, 2), 2.5))[0] == "wrong lock"
    assert conv.classify(_run("stalled"), PARAMS, False, np.full((4, 2), 0.05))[0] == "stall"
    assert conv.classify(_run("held", "too few valid edges: N has rank < 4", valid=2), PARAMS, False, None)[0] == \
        "lost legs"
    assert conv.classify(_run("stalled", valid=6), PARAMS, False, None)[0] == "lost legs"
    assert conv.classify(_run("stalled", valid=6), PARAMS, False, None, goal_edges=6)[0] == "stall"  # taught with 6
    assert conv.classify(_run("timeout", sim=SimStatus.JOINT_LIMIT), PARAMS, False, None)[0] == "joint limit"
    out = np.tile(PARAMS.start_pose, (500, 1))
    out[100:, 0] = 0.5  # far outside the box
    cls, flags = conv.classify(_run("timeout", X=out), PARAMS, False, None)
    assert cls == "left the workspace" and "timeout" in flags
    assert conv.classify(_run("stalled", X=out), PARAMS, False, None)[0] == "stall"
    assert conv.classify(_run("timeout"), PARAMS, False, None)[0] == "timeout"
