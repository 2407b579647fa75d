"""`par4 demo`'s arguments checked before anything is started or written, and its run folder.

A demo with a bad argument is one line and exit code 2 with no run folder left behind and no node
started: :func:`check_demo_config` refuses what the nodes would refuse later (the sim's camera-rate
range, goals outside the workspace or the joint limits). :func:`make_run_dir` gives two demos
started in the same second two folders.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from par4_description.params import Par4Params

__all__ = ["check_demo_config", "make_run_dir"]


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_demo_config(config: Any, params: Par4Params, start: np.ndarray, goal: np.ndarray) -> None:
    """Raise ValueError (one line, naming the option) for a DemoConfig the run would fail on."""
    from par4_servo.checks import goal_pose_problem
    from par4_sim import node_params as sim_params

    if config.mode not in sim_params.MODES:
        raise ValueError(f"--mode must be one of {', '.join(sim_params.MODES)}, got '{config.mode}'")
    why = sim_params.check_value("camera_rate", config.camera_rate)
    if why is not None:
        raise ValueError(f"--camera-rate: {why.partition(': ')[2]}")
    if not (_finite(config.noise) and config.noise >= 0.0):
        raise ValueError(f"--noise must be a finite number >= 0, got {config.noise!r}")
    if not (_finite(config.timeout) and config.timeout > 0.0):
        raise ValueError(f"--timeout must be a finite number > 0 [s], got {config.timeout!r}")
    if config.feature_space not in ("camera", "pixel"):
        raise ValueError(f"--feature-space must be camera or pixel, got '{config.feature_space}'")
    if config.goal_source not in ("model", "image"):
        raise ValueError(f"goal source must be 'model' or 'image', got '{config.goal_source}'")
    if not 0 <= config.rt_priority <= 99:
        raise ValueError(f"rt priority must be in [0, 99], got {config.rt_priority}")
    for option, value, high in (("--view-image-every", config.view_image_every, 1000),
                                ("--view-image-scale", config.view_image_scale, 16)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high):
            raise ValueError(f"{option} must be an integer in [1, {high}], got {value!r}")
    for what, X in (("goal", goal), ("start", start)):
        why = goal_pose_problem(params, X)
        if why is not None:
            deg = [float(X[0]), float(X[1]), float(X[2]), math.degrees(float(X[3]))] if np.size(X) == 4 else X
            raise ValueError(f"--{what} {np.round(deg, 4).tolist()}: {why}")


def make_run_dir(output: str | Path, name: str, mode: str) -> Path:
    """A new run folder ``<output>/<date-time>-<name>-<mode>`` (``-2``, ``-3``... when taken)."""
    base = Path(output) / f"{time.strftime('%Y%m%d-%H%M%S')}-{name}-{mode}"
    base.parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        path = base if k == 1 else base.with_name(f"{base.name}-{k}")
        try:
            path.mkdir()  # atomic: the first demo to create it owns it
            return path
        except FileExistsError:
            continue
    raise ValueError(f"run folder: {base}-* all taken")
