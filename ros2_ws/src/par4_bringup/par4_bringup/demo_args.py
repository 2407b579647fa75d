"""`par4 demo`'s arguments: what a run is (:class:`DemoConfig`), checked before anything is started
or written, the poses it names, and its run folder.

A demo with a bad argument is one line and exit code 2 with no run folder left behind and no node
started: :func:`check_demo_config` refuses what the nodes would refuse later (the sim's camera-rate
range, goals outside the workspace or the joint limits). :func:`make_run_dir` gives two demos
started in the same second two folders.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from par4_description.params import Par4Params, load_params

__all__ = ["DemoConfig", "LOOP_RT_PRIORITY", "SERVO_RT_ABOVE_LOOP", "TEACH_MODES", "check_demo_config",
           "make_run_dir", "pose_deg", "resolve_goal", "servo_rt_priority", "start_pose", "teach_mode"]

LOOP_RT_PRIORITY = 10  # SCHED_FIFO priority of the loop nodes in realtime (ros2_control uses 50 for its loop)
SERVO_RT_ABOVE_LOOP = 10  # the servo's SCHED_FIFO priority above the sim's and the vision's


VIEW_RT_PRIORITY = 1  # the live view's SCHED_FIFO priority beside a SCHED_FIFO loop (DemoConfig.view_rt_priority)


def view_rt_priority(config: DemoConfig) -> int:
    """The view node's SCHED_FIFO priority (:attr:`DemoConfig.view_rt_priority`; 0: normal scheduling),
    below the loop's."""
    if config.view_rt_priority is not None:
        return config.view_rt_priority
    return min(VIEW_RT_PRIORITY, config.rt_priority) if config.mode == "realtime" and config.rt_priority > 0 else 0


def servo_rt_priority(loop: int) -> int:
    """The servo's SCHED_FIFO priority when the sim and the vision run at ``loop`` (0: normal
    scheduling for all): above them, so that its watchdog timer, the safety path, runs when they
    keep both cores busy (a SCHED_FIFO task is not preempted by one of its own priority). At most 99."""
    return 0 if loop <= 0 else min(99, loop + SERVO_RT_ABOVE_LOOP)


@dataclass
class DemoConfig:
    """What `par4 demo` runs (command-line options)."""

    scenario: str = "general"  # a key of the parameter file's `scenarios`, or "custom" with `goal`
    goal: tuple[float, float, float, float] | None = None  # x, y, z [m], theta [deg]
    start: tuple[float, float, float, float] | None = None  # None: the file's start_pose
    mode: str = "lockstep"  # lockstep | realtime
    camera_rate: float = 250.0  # Hz
    # realtime: camera_rate is replaced by the highest rate the rate check says this machine holds
    # (in steps of 10 Hz, at most camera_rate): the command's default when no rate is given
    auto_rate: bool = False
    noise: float = 0.0  # image noise sigma [grey levels]
    feature_space: str = "camera"
    goal_source: str = "image"  # image: s* detected in the goal image (teach by showing); model: the model's edges
    timeout: float = 120.0  # wall-clock limit [s]
    settle: float = 0.5  # the servo's converged / settled / stalled must hold this long [s of status time]
    hold_limit: float = 2.0  # holding (or fault) longer than this is a failure [s of status time]
    stop_at_goal: bool = True  # False: run to the timeout (outcome: the servo's state at the end)
    params_file: str = ""
    output: str = "runs"
    report: bool = True
    record: bool = True
    quiet: bool = False
    domain_id: int | None = None
    # Realtime with normal scheduling (rt_priority 0): the recorder (nice 10) yields the CPU to sim,
    # vision and servo on a small machine. Not with SCHED_FIFO, which puts the loop first anyway; a
    # niced recorder would then also yield to the monitor and lose messages at the start. Not in
    # lockstep either, where the loop waits for itself.
    recorder_niceness: int | None = None  # None: 10 in realtime with rt_priority 0, else 0
    record_image_every: int = 1  # the bag holds one camera image in this many (the recorder's image_every)
    # Realtime: sim, vision and servo put their processes at SCHED_FIFO with this priority once
    # started (0: normal scheduling), so that on 2 cores they do not wait for a core behind the
    # recorder and the monitor.
    rt_priority: int = LOOP_RT_PRIORITY
    extra: dict[str, dict[str, object]] = field(default_factory=dict)  # node -> extra ROS parameters
    view_port: int | None = None  # serve the loop to Foxglove on this port (view_node); None: no view
    # the view's images: one in view_image_every (None: 1 in lockstep, which runs at the pace it can;
    # realtime: 1 up to 100 Hz, ceil(rate / 100) above, as full images at 250 Hz do not fit beside
    # the loop on 2 cores), each side / view_image_scale
    view_image_every: int | None = None
    view_image_scale: int = 1
    # The view's nice value. None: 0 in realtime with SCHED_FIFO, where the loop preempts the view
    # whatever its nice and a niced view loses images to the recorder; else VIEW_NICENESS (10), so
    # that with normal scheduling the view yields the CPU to the loop.
    view_niceness: int | None = None
    # The view's SCHED_FIFO priority. None: VIEW_RT_PRIORITY (1) in realtime with a SCHED_FIFO loop,
    # below the loop, above the recorder and the rest: at nice 0 its 3-image queue overflowed while it
    # waited for a core behind them (92-100 % of the images at 50 Hz on a 2-core Intel Xeon, 100 % at
    # FIFO 1: docs/results.md, "The live view in the budget"); else 0 (normal scheduling).
    view_rt_priority: int | None = None
    # The world (robot and camera simulated, the sim's world_file): a parameter file, or a draw of
    # `par4 world` with this seed written into the run folder; neither: the world is the model.
    world_file: str = ""
    world_seed: int | None = None
    # Teach by showing through the nodes in the world (par4_bringup.world_teach): "pose" (the world
    # robot at the goal pose) or "joint" (at the model's IGM of the goal). None: "pose" with a world,
    # else the goal image rendered in-process from the model (teach_goal).
    teach: str | None = None


def pose_deg(p: np.ndarray) -> list[float]:
    """(x, y, z [m], theta [rad]) -> [x, y, z, theta [deg]], as options and parameters give poses."""
    return [float(p[0]), float(p[1]), float(p[2]), math.degrees(float(p[3]))]


def start_pose(params: Par4Params, config: DemoConfig) -> np.ndarray:
    """Start pose (x, y, z, theta [rad]) from --start or the file's start_pose."""
    if config.start is None:
        return np.asarray(params.start_pose, dtype=float)
    return np.array([*config.start[:3], math.radians(config.start[3])])


def resolve_goal(params: Par4Params, config: DemoConfig) -> np.ndarray:
    """Goal pose (x, y, z, theta [rad]) from --goal or the scenario name."""
    if config.goal is not None:
        g = config.goal
        return np.array([g[0], g[1], g[2], math.radians(g[3])])
    if config.scenario not in params.scenarios:
        known = ", ".join(sorted(params.scenarios))
        raise ValueError(f"unknown scenario '{config.scenario}' (known: {known}; or give --goal x y z theta_deg)")
    return np.asarray(params.scenarios[config.scenario], dtype=float)


TEACH_MODES = ("pose", "joint")


def teach_mode(config: DemoConfig) -> str | None:
    """The teach mode in use (None: the in-process teach_goal); ValueError on conflicting options."""
    if config.world_file and config.world_seed is not None:
        raise ValueError("give --world FILE or --world-seed N, not both")
    if config.teach is not None and config.teach not in TEACH_MODES:
        raise ValueError(f"teach must be one of {', '.join(TEACH_MODES)}, got '{config.teach}'")
    if config.world_file:
        load_params(config.world_file)  # refuse a bad world file now, naming the key
    has_world = bool(config.world_file) or config.world_seed is not None
    return config.teach if config.teach is not None else ("pose" if has_world else None)




def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_demo_config(config: DemoConfig, params: Par4Params, start: np.ndarray, goal: np.ndarray) -> None:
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
    for option, value, low, high in (("--record-image-every", config.record_image_every, 1, 1000),
                                     ("--view-image-every", config.view_image_every, 1, 1000),
                                     ("--view-image-scale", config.view_image_scale, 1, 16),
                                     ("--view-niceness", config.view_niceness, -20, 19),
                                     ("--view-rt-priority", config.view_rt_priority, 0, 99)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high):
            raise ValueError(f"{option} must be an integer in [{low}, {high}], got {value!r}")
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
