"""The closed-loop demo: sim, vision, servo and recorder as separate processes on their own domain.

`par4 demo` calls :func:`run_demo`. It checks the options (:mod:`par4_bringup.demo_args`), makes
the run folder, teaches the goal, starts the four nodes with the environment of
:func:`par4_runtime.ros_env.ros_env`, watches ``servo/status`` and ``ground_truth/pose``, prints
progress, stops on the servo's outcome (:class:`par4_bringup.outcome_watch.OutcomeWatch`: converged
or settled, the goal reached; stalled, or holding longer than ``hold_limit``, a failure with the
servo's reason), at the timeout, or on Ctrl-C, shuts the processes down servo first (the simulator
then holds the robot), the recorder last (:mod:`par4_bringup.demo_nodes`), writes the report and
prints the result (:mod:`par4_bringup.demo_summary`), and leaves a run folder::

    runs/<time>-<scenario>/
        bag/            rosbag2-style MCAP bag of every topic
        logs/           one log per process
        report/         figures and summary (par4 report)
        run.json        scenario, goal, mode, node parameters, outcome, world and model files
        par4.yaml       the robot and camera parameter file used (the model)
        world.yaml      the world simulated, with --world or --world-seed
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from par4_bringup.demo_args import (
    LOOP_RT_PRIORITY,
    SERVO_RT_ABOVE_LOOP,
    DemoConfig,
    check_demo_config,
    make_run_dir,
    pose_deg,
    resolve_goal,
    start_pose,
    teach_mode,
)
from par4_bringup.demo_nodes import WORLD_CHECKS, DemoMonitor, node_parameters, start_nodes, stop_nodes, watch_run
from par4_bringup.demo_summary import (
    STATE_NAMES,
    DemoResult,
    dead_processes,
    format_result,
    main_exit_code,
    pose_error,
    write_report,
)
from par4_bringup.node_logs import loop_lost, node_log_counts
from par4_bringup.outcome_watch import REACHED, OutcomeWatch
from par4_bringup.teach_checks import TaughtClosure, taught_closure_limit
from par4_description.params import Par4Params, load_params
from par4_runtime.processes import ProcessGroup
from par4_runtime.ros_env import free_domain_id, ros_env
from par4_servo.node_params import GOAL_MAX_CLOSURE_ERROR

__all__ = ["LOOP_RT_PRIORITY", "SERVO_RT_ABOVE_LOOP", "DemoConfig", "DemoResult", "check_rate", "main_exit_code",
           "node_parameters", "resolve_goal", "run_demo", "teach_goal"]

GOAL_CLOSURE_PARAMETER = GOAL_MAX_CLOSURE_ERROR  # the servo's allowance for a goal's closure
_ENV_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_DEFAULT_PROFILES_FILE",
             "FASTRTPS_DEFAULT_PROFILES_FILE")


def run_demo(config: DemoConfig) -> DemoResult:
    """Run one closed-loop demo and return what happened (see the module docstring)."""
    params = load_params(config.params_file or None)
    start, goal = start_pose(params, config), resolve_goal(params, config)
    name = config.scenario if config.goal is None else "custom"
    teach = teach_mode(config)
    check_demo_config(config, params, start, goal)  # before any folder or process
    say = (lambda *a: None) if config.quiet else (lambda *a: print(*a, flush=True))
    # realtime: the rate is decided (auto_rate) before anything uses it
    rate_check = check_rate(config, params, say) if config.mode == "realtime" else None
    run_dir = make_run_dir(config.output, name, config.mode)
    shutil.copyfile(params.source, run_dir / "par4.yaml")
    world_path = _world_into(config, params, run_dir)
    domain = config.domain_id if config.domain_id is not None else free_domain_id()
    env = ros_env(domain_id=domain)
    os.environ.update({k: env[k] for k in _ENV_KEYS})
    goal_file, world_goal, goal_check = _goal_file(config, params, goal, teach, world_path, run_dir, env, say)
    nodes = node_parameters(config, params, start, goal, run_dir / "bag", goal_file)
    if world_path is not None:
        nodes["sim"]["world_file"] = str(world_path)
        for node_name, values in WORLD_CHECKS.items():
            nodes[node_name] = {**values, **nodes[node_name]}  # explicit extra parameters still win
    if goal_check is not None:  # the servo reads the taught goal's file under the same allowance
        nodes["servo"] = {GOAL_CLOSURE_PARAMETER: goal_check.limit, **nodes["servo"]}
    run_info = {
        "scenario": name,
        "start_pose": pose_deg(start),
        "goal_pose": pose_deg(goal),
        "config": asdict(config),
        "domain_id": domain,
        "nodes": nodes,
        "world": {"world_file": None if world_path is None else str(world_path),
                  "world_drawn_from_seed": config.world_seed, "world_given": config.world_file or None,
                  "model_file": str(params.source), "teach": teach if config.goal_source == "image" else None,
                  "world_goal_pose": pose_deg(world_goal),
                  "goal_check": None if goal_check is None else goal_check.text()},
    }
    if rate_check is not None:
        run_info["rate_check"] = rate_check
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))
    say(f"par4 demo: {name} ({config.mode}, camera {config.camera_rate:g} Hz, noise {config.noise:g}), "
        f"goal {np.round(pose_deg(goal), 4).tolist()}, domain {domain}")
    say(f"run folder: {run_dir}")

    result, codes = _run_nodes(config, nodes, env, run_dir, world_goal, say)
    run_info["exit_codes"] = codes  # negative: killed by that signal (-2 SIGINT is a normal stop)
    run_info["result"] = asdict(result)
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))
    bag = run_dir / "bag"
    if config.report and config.record and bag.exists():
        write_report(bag, run_dir / "report", pose_deg(world_goal), env, say)
    if world_path is not None or teach is not None:
        say(f"world: {world_path or params.source}   model: {params.source}   world goal "
            f"{np.round(pose_deg(world_goal), 6).tolist()} (the pose error below is against it)")
    say(format_result(result))
    return result


def _run_nodes(config: DemoConfig, nodes: dict, env: dict[str, str], run_dir: Path, world_goal: np.ndarray,
               say) -> tuple[DemoResult, dict[str, int | None]]:  # fmt: skip
    """Start the nodes, watch the run until its outcome, stop them -> (result, exit codes)."""
    logs = run_dir / "logs"
    interrupted = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    watch = OutcomeWatch(config.settle, config.hold_limit, config.stop_at_goal)
    monitor = DemoMonitor(watch)
    group = ProcessGroup()
    t0 = time.monotonic()
    try:
        start_nodes(config, nodes, env, logs, group, loop_ready=monitor.loop_ready)
        outcome, reason = watch_run(config, group, monitor, watch, interrupted, t0, say)
    finally:
        codes = stop_nodes(group)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        with monitor.lock:
            status, t_status, conv, count, pose = (monitor.last_status, monitor.status_time,
                                                   watch.converged_at, monitor.count, monitor.pose)
            settled_at = watch.settled_at
        monitor.close()
    wall = time.monotonic() - t0
    pos_mm, th_deg = pose_error(pose, world_goal)  # in the world, against the world goal
    counts = node_log_counts(logs)  # the nodes' exit lines (they have all stopped)
    result = DemoResult(
        run_dir=str(run_dir), outcome=outcome, reason=reason, sim_time=t_status, wall_time=wall,
        final_error_norm=None if status is None else float(status.error_norm),
        final_state="none" if status is None else STATE_NAMES.get(status.state, str(status.state)),
        convergence_time=conv, settled_time=settled_at, position_error_mm=pos_mm, theta_error_deg=th_deg,
        statuses=count, dead_processes=dead_processes(codes),
        frames_lost_in_loop=loop_lost(counts), node_counts=counts, goal_reached=outcome in REACHED,
    )  # fmt: skip
    return result, codes


def _goal_file(config: DemoConfig, params: Par4Params, goal: np.ndarray, teach: str | None, world_path: Path | None,
               run_dir: Path, env: dict[str, str],
               say) -> tuple[Path | None, np.ndarray, TaughtClosure | None]:  # fmt: skip
    """The servo's goal edges file (None: the goal pose, --goal-source model), the pose the final
    error is against (where the robot stood when taught, in the world) and, taught in the world, the
    closure the goal may show (the servo's goal_max_closure_error when teaching and in the run)."""
    if config.goal_source != "image":
        return None, goal, None
    try:
        if teach is None:
            return teach_goal(params, goal, config.noise, run_dir / "goal_edges.yaml"), goal, None
        # the model is not calibrated to the world: the goal check allows its error at the goal, as
        # benchmarks/robustness.py's does (with --teach joint the world robot stands where the model's
        # IGM of the goal puts it, which the model reads as the goal)
        check = taught_closure_limit(params, goal)
        say(f"teaching in the world ({teach}): the world robot at the goal, the servo's capture_goal, "
            f"{check.text()}...")
        taught = teach_through_nodes(config, params, world_path, goal, teach, run_dir, env, say, check.limit)
        return taught.goal_file, taught.pose, check
    except ValueError:
        shutil.rmtree(run_dir, ignore_errors=True)  # the run did not start: leave nothing behind
        raise


def teach_goal(params: Par4Params, goal: np.ndarray, noise: float, path: Path) -> Path:
    """Teach by showing: s* = the edges the tracker finds in the image rendered at the goal pose.

    Written as a LegEdges YAML file (with q* = igm(goal)) for the servo's ``goal_edges_file``. The
    tracker's small systematic sub-pixel bias is then the same in s and s*, and cancels.
    """
    from par4_bringup.pipeline import taught_edges
    from par4_bringup.world_teach import write_goal_file

    n_c, n_p, q, valid = taught_edges(params, params, goal, noise)
    return write_goal_file(path, n_c, n_p, q, valid)


def check_rate(config: DemoConfig, params: Par4Params, say) -> dict:
    """Realtime: time the loop's stages here (``par4 doctor``) and say, before any node starts,
    whether the camera rate fits this machine; a rate that does not is said loudly (frames will be
    skipped) but run as asked. ``config.auto_rate``: ``config.camera_rate`` becomes the highest
    rate that fits (10 Hz steps, 10 Hz at least, at most the rate it was). With the live view
    (``config.view_port``) its process is in the budget too."""
    from par4_bringup.doctor import assess, measure_stage_costs, report

    costs = measure_stage_costs(params, noise=config.noise, frames=100, view=config.view_port is not None)
    if config.auto_rate:
        highest = assess(costs, config.camera_rate).highest_rate
        config.camera_rate = float(min(config.camera_rate, max(10.0, 10 * math.floor(highest / 10))))
        say(f"rate check: camera {config.camera_rate:g} Hz, the highest this machine holds by the budget "
            f"(--camera-rate to choose)")
    a = assess(costs, config.camera_rate)
    work = " + ".join(f"{c.name} {c.mean_ms:.2f}" for c in costs.values())
    say(f"rate check: {a.text()} [ms of CPU per frame: {work}]")
    if not a.fits:
        say(f"WARNING: expect skipped frames at {config.camera_rate:g} Hz; --camera-rate "
            f"{10 * math.floor(a.highest_rate / 10):.0f} fits this machine")
    return report(costs, a)


def _world_into(config: DemoConfig, model: Par4Params, run_dir: Path) -> Path | None:
    """The world file of the run, in the run folder (world.yaml): a copy of --world, or a draw of
    --world-seed (par4 world's default magnitudes); None when the world is the model."""
    from par4_description.world import WorldMagnitudes, draw_world, world_header, write_world

    path = run_dir / "world.yaml"
    if config.world_file:
        shutil.copyfile(config.world_file, path)
        return path
    if config.world_seed is not None:
        mags = WorldMagnitudes()
        world = draw_world(model, config.world_seed, mags)
        return write_world(path, world, world_header(model.source, config.world_seed, mags))
    return None


def teach_through_nodes(config: DemoConfig, model: Par4Params, world_path: Path | None, goal: np.ndarray,
                        teach: str, run_dir: Path, env: dict[str, str], say, goal_closure: float):
    """Teach by showing in the world with the sim, vision and servo nodes (par4_bringup.world_teach);
    goal_closure [m]: the servo's goal_max_closure_error (teach_checks.taught_closure_limit)."""
    from par4_bringup.world_teach import TeachError, teach_in_world
    from par4_description.geometry import fgm, igm

    common: dict[str, object] = {"params_file": config.params_file} if config.params_file else {}
    where: dict[str, object]
    if teach == "pose":
        where, expected = {"initial_pose": pose_deg(goal)}, goal
    else:  # the encoder readings joint-space control would command: the model's IGM of the goal
        q_read = model.encoders_from_joints(igm(model.robot, goal))
        where = {"initial_joints": [math.degrees(float(v)) for v in q_read]}
        world = model if world_path is None else load_params(world_path)
        expected = fgm(world.robot, world.joints_from_encoders(q_read), world.start_pose)  # as the sim does
    sim = {**common, **({"world_file": str(world_path)} if world_path is not None else {}), "mode": "realtime",
           "camera_rate": 50.0, "noise_sigma": config.noise, "publish_markers": False, **where}
    servo = {**common, **WORLD_CHECKS["servo"], GOAL_CLOSURE_PARAMETER: goal_closure}
    nodes = {"sim": sim, "vision": {**common, **WORLD_CHECKS["vision"]}, "servo": servo}
    try:
        return teach_in_world(model, nodes, env, run_dir / "logs", run_dir / "goal_edges.yaml", config.noise, say,
                              expected_pose=expected)
    except TeachError as exc:
        raise ValueError(f"teach by showing in the world: {exc}") from None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_exit_code(run_demo(DemoConfig())))
