"""The closed-loop demo: sim, vision, servo and recorder as separate processes on their own domain.

`par4 demo` calls :func:`run_demo`. It starts the four nodes with the environment of
:func:`par4_runtime.ros_env.ros_env`, watches ``servo/status`` and ``ground_truth/pose``, prints
progress, stops on the servo's outcome (:class:`par4_bringup.outcome_watch.OutcomeWatch`: converged or settled, the goal
reached; stalled, or holding longer than ``hold_limit``, a failure with the servo's reason), at
the timeout, or on Ctrl-C, shuts the processes down servo first (the simulator then holds the
robot), the recorder last, and leaves a run folder::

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
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from par4_bag.recorder_params import par4_topics
from par4_bringup.demo_args import check_demo_config, make_run_dir
from par4_bringup.node_config import load_node_parameters
from par4_bringup.node_logs import loop_lost, loop_skipped, node_log_counts
from par4_bringup.outcome_watch import REACHED, OutcomeWatch
from par4_description import names
from par4_description.params import Par4Params, load_params
from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, ros_args
from par4_runtime.ros_env import free_domain_id, ros_env
from par4_runtime.ros_main import REALTIME_PRIORITY
from par4_runtime.ros_spin import DirectSpinner
from par4_runtime.stamps import stamp_ns

LOOP_RT_PRIORITY = 10  # SCHED_FIFO priority of the loop nodes in realtime (ros2_control uses 50 for its loop)
# A world unlike the model: the model is not calibrated to it, so the checks of the edges against
# the joints must allow its errors (at `par4 world`'s default magnitudes the true edges were up to
# 62 mm from the predicted arm end and the leg directions up to 45 mm from closing; the defaults are
# for a calibrated model, par4_vision.config.TrackerConfig).
WORLD_CHECKS: dict[str, dict[str, object]] = {
    "vision": {"tracker.max_arm_error": 0.075, "tracker.max_closure_error": 0.07},
    "servo": {"max_closure_error": 0.07},
}
STATE_NAMES = {0: "idle", 1: "servoing", 2: "converged", 3: "holding", 4: "fault", 5: "settled", 6: "stalled"}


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
    # The world (robot and camera simulated, the sim's world_file): a parameter file, or a draw of
    # `par4 world` with this seed written into the run folder; neither: the world is the model.
    world_file: str = ""
    world_seed: int | None = None
    # Teach by showing through the nodes in the world (par4_bringup.world_teach): "pose" (the world
    # robot at the goal pose) or "joint" (at the model's IGM of the goal). None: "pose" with a world,
    # else the goal image rendered in-process from the model (teach_goal).
    teach: str | None = None


@dataclass
class DemoResult:
    run_dir: str
    outcome: str  # converged | settled (goal reached) | stalled | held | timeout | interrupted | failed
    reason: str
    sim_time: float  # status time from the first to the last status [s]
    wall_time: float
    final_error_norm: float | None
    final_state: str
    convergence_time: float | None  # status time at which `converged` was first reported [s]
    settled_time: float | None  # status time at which the servo first reported settled [s]
    position_error_mm: float | None  # |C4 - C4*| at the end (ground truth)
    theta_error_deg: float | None
    statuses: int
    dead_processes: list[str]  # 'name (exit code)' of the processes that did not stop cleanly
    # frames the loop lost by its nodes' own counts (sim skipped + images lost before the vision +
    # edges lost before the servo), None if a count is missing; and the counts (par4_bringup.node_logs)
    frames_lost_in_loop: int | None = None
    node_counts: dict = field(default_factory=dict)
    goal_reached: bool = False  # outcome converged or settled (the servo's word)


def _pose_deg(p: np.ndarray) -> list[float]:
    return [float(p[0]), float(p[1]), float(p[2]), math.degrees(float(p[3]))]


def resolve_goal(params: Par4Params, config: DemoConfig) -> np.ndarray:
    """Goal pose (x, y, z, theta [rad]) from --goal or the scenario name."""
    if config.goal is not None:
        g = config.goal
        return np.array([g[0], g[1], g[2], math.radians(g[3])])
    if config.scenario not in params.scenarios:
        known = ", ".join(sorted(params.scenarios))
        raise ValueError(f"unknown scenario '{config.scenario}' (known: {known}; or give --goal x y z theta_deg)")
    return np.asarray(params.scenarios[config.scenario], dtype=float)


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
    rate that fits (10 Hz steps, 10 Hz at least, at most the rate it was)."""
    from par4_bringup.doctor import assess, measure_stage_costs, report

    costs = measure_stage_costs(params, noise=config.noise, frames=100)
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


def node_parameters(config: DemoConfig, params: Par4Params, start: np.ndarray, goal: np.ndarray, bag: Path,
                    goal_file: Path | None = None):
    """The ROS parameters of each node for this run (written to run.json as they were used): the files
    the launch file uses (:func:`par4_bringup.node_config.load_node_parameters`), then this run's
    options as explicit overrides."""
    nodes = load_node_parameters(config.mode)
    common: dict[str, object] = {"params_file": config.params_file} if config.params_file else {}
    for values in nodes.values():
        values.update(common)
    nodes["sim"].update(camera_rate=config.camera_rate, initial_pose=_pose_deg(start), noise_sigma=config.noise)
    if config.mode == "lockstep":
        if config.record:  # servo/status: the files' subscribers and this process's monitor
            nodes["sim"]["min_status_subscribers"] = int(nodes["sim"].get("min_status_subscribers", 1)) + 1
        else:  # no recorder to wait for
            nodes["sim"].update(min_image_subscribers=1, min_status_subscribers=1, lockstep_start_delay=0.0)
    servo = nodes["servo"]
    if goal_file is not None:
        servo.pop("goal_pose", None)  # a goal pose would win over the file
        servo["goal_edges_file"] = str(goal_file)
    else:
        servo["goal_pose"] = _pose_deg(goal)
    servo["feature_space"] = config.feature_space
    nodes["recorder"].update(
        output_dir=str(bag),
        topics=par4_topics(),  # subscribe before the other nodes start: the bag holds the run from frame 0
        custom_data="goal=" + " ".join(f"{v:.9g}" for v in _pose_deg(goal)),
    )
    if config.view_port is not None:
        nodes["view"] = {"port": config.view_port, "image_every": view_image_every(config),
                         "image_scale": config.view_image_scale}
        if config.mode == "lockstep":  # the simulator's /clock, as the files give the other nodes
            nodes["view"]["use_sim_time"] = True
    if config.mode == "realtime" and config.rt_priority:
        for name in ("sim", "vision", "servo"):
            nodes[name][REALTIME_PRIORITY] = config.rt_priority
    for name, extra in config.extra.items():
        nodes.setdefault(name, {}).update(extra)
    return nodes


def view_image_every(config: DemoConfig) -> int:
    """One image in how many the view sends (:attr:`DemoConfig.view_image_every`)."""
    if config.view_image_every is not None:
        return config.view_image_every
    if config.mode != "realtime":
        return 1
    return max(1, math.ceil(config.camera_rate / VIEW_FULL_RATE - 1e-9))


VIEW_FULL_RATE = 100.0  # Hz: realtime camera rates up to this send every image to the view by default

EXECUTABLES = {"recorder": "recorder_node", "servo": "servo_node", "vision": "vision_node", "sim": "sim_node",
               "view": "view_node"}


class _Monitor:
    """Subscribes to servo/status and ground_truth/pose in this process."""

    def __init__(self, watch: OutcomeWatch) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from par4_interfaces.msg import ServoStatus

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("par4_demo_monitor", context=self.context)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.last_status = None
        self.first_stamp: float | None = None
        self.status_time = 0.0
        self.count = 0
        self.watch = watch
        self.pose: np.ndarray | None = None
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, self._on_status, qos)
        self.node.create_subscription(PoseStamped, names.GROUND_TRUTH_POSE, self._on_pose, qos)
        self.spinner = DirectSpinner(self.node)  # a status and a pose per frame: the cheap path
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self._rclpy.ok(context=self.context):
            try:
                self.spinner.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down while spinning
                return

    def _on_status(self, msg) -> None:
        t = stamp_ns(msg.header.stamp) * 1e-9
        with self.lock:
            if self.first_stamp is None:
                self.first_stamp = t
            self.status_time = t - self.first_stamp
            self.last_status = msg
            self.count += 1
            self.watch.update(self.status_time, int(msg.state), msg.reason)

    def _on_pose(self, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        theta = 2.0 * math.atan2(o.z, o.w)
        with self.lock:
            self.pose = np.array([p.x, p.y, p.z, theta])

    def close(self) -> None:
        self._rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)
        if not self.thread.is_alive():
            self.spinner.destroy()


def _say(config: DemoConfig):
    return (lambda *a: None) if config.quiet else (lambda *a: print(*a, flush=True))


def run_demo(config: DemoConfig) -> DemoResult:
    """Run one closed-loop demo and return what happened (see the module docstring)."""
    params = load_params(config.params_file or None)
    start = (
        np.asarray(params.start_pose, dtype=float)
        if config.start is None
        else np.array([*config.start[:3], math.radians(config.start[3])])
    )
    goal = resolve_goal(params, config)
    name = config.scenario if config.goal is None else "custom"
    teach = _check_world_options(config)
    check_demo_config(config, params, start, goal)  # before any folder or process
    say = _say(config)
    rate_check = check_rate(config, params, say) if config.mode == "realtime" else None
    run_dir = make_run_dir(config.output, name, config.mode)
    logs, bag = run_dir / "logs", run_dir / "bag"
    shutil.copyfile(params.source, run_dir / "par4.yaml")
    world_path = _world_into(config, params, run_dir)
    domain = config.domain_id if config.domain_id is not None else free_domain_id()
    env = ros_env(domain_id=domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")})
    goal_file = None
    world_goal = goal  # where the robot stood when taught, in the world: what the final error is against
    if config.goal_source == "image":
        try:
            if teach is None:
                goal_file = teach_goal(params, goal, config.noise, run_dir / "goal_edges.yaml")
            else:
                say(f"teaching in the world ({teach}): the world robot at the goal, the servo's capture_goal...")
                taught = teach_through_nodes(config, params, world_path, goal, teach, run_dir, env, say)
                goal_file, world_goal = taught.goal_file, taught.pose
        except ValueError:
            shutil.rmtree(run_dir, ignore_errors=True)  # the run did not start: leave nothing behind
            raise
    nodes = node_parameters(config, params, start, goal, bag, goal_file)
    if world_path is not None:
        nodes["sim"]["world_file"] = str(world_path)
        for node_name, values in WORLD_CHECKS.items():
            nodes[node_name] = {**values, **nodes[node_name]}  # explicit extra parameters still win
    run_info = {
        "scenario": name,
        "start_pose": _pose_deg(start),
        "goal_pose": _pose_deg(goal),
        "config": asdict(config),
        "domain_id": domain,
        "nodes": nodes,
        "world": {"world_file": None if world_path is None else str(world_path),
                  "world_drawn_from_seed": config.world_seed, "world_given": config.world_file or None,
                  "model_file": str(params.source), "teach": teach if config.goal_source == "image" else None,
                  "world_goal_pose": _pose_deg(world_goal)},
    }
    if rate_check is not None:
        run_info["rate_check"] = rate_check
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))

    say(f"par4 demo: {name} ({config.mode}, camera {config.camera_rate:g} Hz, noise {config.noise:g}), "
        f"goal {np.round(_pose_deg(goal), 4).tolist()}, domain {domain}")
    say(f"run folder: {run_dir}")

    interrupted = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    watch = OutcomeWatch(config.settle, config.hold_limit, config.stop_at_goal)
    monitor = _Monitor(watch)
    group = ProcessGroup()
    t0 = time.monotonic()
    outcome, reason = "timeout", f"goal not reached within {config.timeout:g} s"
    try:
        order = ["recorder", "servo", "vision", "sim"] if config.record else ["servo", "vision", "sim"]
        order = (["view"] if "view" in nodes else []) + order
        for node_name in order:
            argv = [find_executable(EXECUTABLES[node_name]), *ros_args(nodes[node_name])]
            nice = 0
            if node_name == "recorder":
                nice = config.recorder_niceness if config.recorder_niceness is not None else (
                    10 if config.mode == "realtime" and config.rt_priority == 0 else 0)
            group.add(NodeProcess(node_name, argv, env, logs, niceness=nice))
            if node_name == "recorder":
                time.sleep(1.0)  # let it subscribe before the data starts
        last_print = 0.0
        while True:
            now = time.monotonic() - t0
            dead = group.dead()
            if dead:
                outcome, reason = "failed", "process exited: " + ", ".join(
                    f"{n.name} ({n.returncode()}, see {n.log_path})" for n in dead)
                break
            if interrupted.is_set():
                outcome, reason = "interrupted", "Ctrl-C or SIGTERM: robot stopped, bag kept"
                break
            with monitor.lock:
                status, t_status, decided = monitor.last_status, monitor.status_time, watch.result
            if decided is not None:
                outcome, reason = decided
                break
            if now > config.timeout:
                with monitor.lock:
                    end = watch.at_end()
                if end is not None:
                    outcome, reason = end
                break
            if now - last_print >= 0.5:
                last_print = now
                if status is None:
                    say(f"  wall {now:6.1f} s  waiting for the servo...")
                else:
                    say(f"  t {t_status:7.3f} s  ||e|| {status.error_norm:.3e}  "
                        f"state {STATE_NAMES.get(status.state, status.state):9s} {status.reason}".rstrip())
            time.sleep(0.02)
    finally:
        stop_order = [n for name_ in ("servo", "vision", "sim", "recorder") for n in group.nodes if n.name == name_]
        codes = group.stop(timeout=8.0, order=stop_order)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        with monitor.lock:
            status, t_status, conv, count, pose = (monitor.last_status, monitor.status_time,
                                                   watch.converged_at, monitor.count, monitor.pose)
            settled_at = watch.settled_at
        monitor.close()
    wall = time.monotonic() - t0
    pos_mm = th_deg = None
    if pose is not None:  # in the world, against the world goal (the goal pose unless taught at joints)
        pos_mm = float(np.linalg.norm(pose[:3] - world_goal[:3]) * 1e3)
        th_deg = float(abs(math.degrees(pose[3] - world_goal[3])))
    counts = node_log_counts(logs)  # the nodes' exit lines (they have all stopped)
    result = DemoResult(
        run_dir=str(run_dir), outcome=outcome, reason=reason, sim_time=t_status, wall_time=wall,
        final_error_norm=None if status is None else float(status.error_norm),
        final_state="none" if status is None else STATE_NAMES.get(status.state, str(status.state)),
        convergence_time=conv, settled_time=settled_at, position_error_mm=pos_mm, theta_error_deg=th_deg,
        statuses=count,
        dead_processes=[f"{n} (exit {c})" for n, c in codes.items() if c not in (0, None, -signal.SIGINT, 130)],
        frames_lost_in_loop=loop_lost(counts), node_counts=counts, goal_reached=outcome in REACHED,
    )  # fmt: skip
    run_info["exit_codes"] = codes  # negative: killed by that signal (-2 SIGINT is a normal stop)
    run_info["result"] = asdict(result)
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))
    if config.report and config.record and (bag.exists()):
        report_dir = run_dir / "report"
        cmd = [find_executable("par4"), "report", str(bag), "--output", str(report_dir),
               "--goal", *[f"{v:.9g}" for v in _pose_deg(world_goal)]]  # fmt: skip
        say("writing the report...")
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if done.returncode != 0:
            say(f"report failed: {(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    if world_path is not None or teach is not None:
        say(f"world: {world_path or params.source}   model: {params.source}   world goal "
            f"{np.round(_pose_deg(world_goal), 6).tolist()} (the pose error below is against it)")
    say(format_result(result))
    return result


TEACH_MODES = ("pose", "joint")


def _check_world_options(config: DemoConfig) -> str | None:
    """The teach mode in use (None: the in-process teach_goal); ValueError on conflicting options."""
    if config.world_file and config.world_seed is not None:
        raise ValueError("give --world FILE or --world-seed N, not both")
    if config.teach is not None and config.teach not in TEACH_MODES:
        raise ValueError(f"teach must be one of {', '.join(TEACH_MODES)}, got '{config.teach}'")
    if config.world_file:
        load_params(config.world_file)  # refuse a bad world file now, naming the key
    has_world = bool(config.world_file) or config.world_seed is not None
    return config.teach if config.teach is not None else ("pose" if has_world else None)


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
                        teach: str, run_dir: Path, env: dict[str, str], say):
    """Teach by showing in the world with the sim, vision and servo nodes (par4_bringup.world_teach)."""
    from par4_bringup.world_teach import TeachError, teach_in_world
    from par4_description.geometry import fgm, igm

    common: dict[str, object] = {"params_file": config.params_file} if config.params_file else {}
    where: dict[str, object]
    if teach == "pose":
        where, expected = {"initial_pose": _pose_deg(goal)}, goal
    else:  # the encoder readings joint-space control would command: the model's IGM of the goal
        q_read = model.encoders_from_joints(igm(model.robot, goal))
        where = {"initial_joints": [math.degrees(float(v)) for v in q_read]}
        world = model if world_path is None else load_params(world_path)
        expected = fgm(world.robot, world.joints_from_encoders(q_read), world.start_pose)  # as the sim does
    sim = {**common, **({"world_file": str(world_path)} if world_path is not None else {}), "mode": "realtime",
           "camera_rate": 50.0, "noise_sigma": config.noise, "publish_markers": False, **where}
    nodes = {"sim": sim, "vision": {**common, **WORLD_CHECKS["vision"]}, "servo": {**common, **WORLD_CHECKS["servo"]}}
    try:
        return teach_in_world(model, nodes, env, run_dir / "logs", run_dir / "goal_edges.yaml", config.noise, say,
                              expected_pose=expected)
    except TeachError as exc:
        raise ValueError(f"teach by showing in the world: {exc}") from None


def format_result(r: DemoResult) -> str:
    def f(v: float | None, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    return "\n".join([
        f"outcome: {r.outcome} ({r.reason})" if r.reason else f"outcome: {r.outcome}",
        f"goal reached: {'yes' if r.goal_reached else 'no'}   final ||e||: {f(r.final_error_norm, '.3e')}   "
        f"state: {r.final_state}   statuses: {r.statuses}",
        (f"converged at {f(r.convergence_time, '.3f')} s" if r.settled_time is None
         else f"settled (the servo) at {r.settled_time:.3f} s")
        + f"   run time: {r.sim_time:.3f} s (status stamps), {r.wall_time:.1f} s wall",
        f"final pose error (ground truth): {f(r.position_error_mm, '.4f')} mm, {f(r.theta_error_deg, '.5f')} deg",
        f"frames lost in the loop (the nodes' counts): {f(r.frames_lost_in_loop, 'd')}"
        + (f"  (sim skipped {n['sim'].get('frames_skipped', 0):.0f}, lost before the vision "
           f"{n['vision'].get('images_lost', 0):.0f}, before the servo {n['servo'].get('edges_lost', 0):.0f})"
           if (n := r.node_counts) and r.frames_lost_in_loop is not None else "")
        + (f"; skipped, a node behind (too old, or a newer one waiting): {loop_skipped(r.node_counts)}"
           if loop_skipped(r.node_counts) else ""),
        f"run folder: {r.run_dir}  (bag/, report/, logs/, run.json)",
    ])  # fmt: skip


def main_exit_code(result: DemoResult) -> int:
    """0: the goal reached (converged or settled); 1: not reached (stalled, held, timeout, failed,
    interrupted). `par4 demo` gives 2 for bad arguments."""
    return 0 if result.outcome in REACHED else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_exit_code(run_demo(DemoConfig())))
