"""The closed-loop demo: sim, vision, servo and recorder as separate processes on their own domain.

`par4 demo` calls :func:`run_demo`. It starts the four nodes with the environment of
:func:`par4_bringup.ros_env.ros_env`, watches ``servo/status`` and ``ground_truth/pose``, prints
progress, stops when the servo reports converged (or at the timeout, or on Ctrl-C), shuts the
processes down servo first (the simulator then holds the robot), the recorder last, and leaves a
run folder::

    runs/<time>-<scenario>/
        bag/            rosbag2-style MCAP bag of every topic
        logs/           one log per process
        report/         figures and summary (par4 report)
        run.json        scenario, goal, mode, node parameters, outcome
        par4.yaml       the robot and camera parameter file used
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
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from par4_bag.recorder_params import par4_topics
from par4_bringup.demo_args import check_demo_config, make_run_dir
from par4_bringup.node_logs import loop_lost, node_log_counts
from par4_bringup.processes import NodeProcess, ProcessGroup, find_executable, ros_args
from par4_bringup.ros_env import free_domain_id, ros_env
from par4_description import names
from par4_description.params import Par4Params, load_params
from par4_description.ros_main import REALTIME_PRIORITY
from par4_description.ros_spin import DirectSpinner

LOOP_RT_PRIORITY = 10  # SCHED_FIFO priority of the loop nodes in realtime (ros2_control uses 50 for its loop)
STATE_NAMES = {0: "idle", 1: "servoing", 2: "converged", 3: "holding", 4: "fault"}


@dataclass
class DemoConfig:
    """What `par4 demo` runs (command-line options)."""

    scenario: str = "general"  # a key of the parameter file's `scenarios`, or "custom" with `goal`
    goal: tuple[float, float, float, float] | None = None  # x, y, z [m], theta [deg]
    start: tuple[float, float, float, float] | None = None  # None: the file's start_pose
    mode: str = "lockstep"  # lockstep | realtime
    camera_rate: float = 250.0  # Hz
    noise: float = 0.0  # image noise sigma [grey levels]
    feature_space: str = "camera"
    goal_source: str = "image"  # image: s* detected in the goal image (teach by showing); model: the model's edges
    timeout: float = 120.0  # wall-clock limit [s]
    settle: float = 0.5  # keep running this long after `converged` [s of status time]
    plateau: float = 1.0  # "settled": the median ||e|| of the last `plateau` seconds (status time) is
    # within 5 % of the median of the `plateau` seconds before, and below 5 % of the initial ||e||
    params_file: str = ""
    output: str = "runs"
    report: bool = True
    record: bool = True
    quiet: bool = False
    domain_id: int | None = None
    # Realtime with normal scheduling (rt_priority 0): the recorder (nice 10) yields the CPU to sim,
    # vision and servo on a small machine. Not with SCHED_FIFO, which puts the loop first anyway (at
    # nice 10 the recorder then also yielded to the monitor and missed 60-90 messages of each loop
    # topic at the start in 2 of 3 runs at 250 Hz), nor in lockstep, where the loop waits for itself.
    recorder_niceness: int | None = None  # None: 10 in realtime with rt_priority 0, else 0
    # Realtime: sim, vision and servo put their processes at SCHED_FIFO with this priority once
    # started (0: normal scheduling). On 2 cores the loop's latency was mostly waiting for a core
    # behind the recorder and the monitor.
    rt_priority: int = LOOP_RT_PRIORITY
    extra: dict[str, dict[str, object]] = field(default_factory=dict)  # node -> extra ROS parameters


@dataclass
class DemoResult:
    run_dir: str
    outcome: str  # converged | settled | timeout | interrupted | failed
    reason: str
    sim_time: float  # status time from the first to the last status [s]
    wall_time: float
    final_error_norm: float | None
    final_state: str
    convergence_time: float | None  # status time at which `converged` was first reported [s]
    settled_time: float | None  # status time at which `settled` was detected (plateau window end) [s]
    position_error_mm: float | None  # |C4 - C4*| at the end (ground truth)
    theta_error_deg: float | None
    statuses: int
    dead_processes: list[str]  # 'name (exit code)' of the processes that did not stop cleanly
    # frames the loop lost by its nodes' own counts (sim skipped + images lost before the vision +
    # edges lost before the servo), None if a count is missing; and the counts (par4_bringup.node_logs)
    frames_lost_in_loop: int | None = None
    node_counts: dict = field(default_factory=dict)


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
    import yaml

    from par4_description.camera import CameraModel
    from par4_description.geometry import igm
    from par4_sim.render import Renderer, RenderOptions
    from par4_vision.prediction import predict_from_pose
    from par4_vision.tracker import Tracker

    q = igm(params.robot, goal)
    prediction = predict_from_pose(params, goal)
    n_c = np.zeros((4, 2, 3))
    frames = 1 if noise == 0.0 else 16  # with image noise, average the normals of several goal images
    for k in range(frames):
        image = Renderer(params, RenderOptions(noise_sigma=noise, seed=12345 + k)).render(q, goal).image
        tracker = Tracker(params.camera.K, params.camera.width, params.camera.height)
        for _ in range(3):  # initialise, then track the same image to the tracker's fixed point
            edges = tracker.track(image, prediction)
        if not edges.valid.all():
            raise ValueError(f"teach by showing: only {int(edges.valid.sum())} of 8 edges found in the goal image")
        n_c += edges.normal_camera
    n_c /= np.linalg.norm(n_c, axis=-1, keepdims=True)
    n_p = CameraModel(params.camera).pixel_line_from_camera(n_c)  # the same lines, exactly
    doc = {
        "joint_positions": [float(v) for v in q],
        "edges": [
            {"leg": i + 1, "edge": j + 1, "valid": True,
             "normal_pixel": [float(v) for v in n_p[i, j]],
             "normal_camera": [float(v) for v in n_c[i, j]]}
            for i in range(4) for j in range(2)
        ],
    }  # fmt: skip
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def node_parameters(config: DemoConfig, params: Par4Params, start: np.ndarray, goal: np.ndarray, bag: Path,
                    goal_file: Path | None = None):
    """The ROS parameters of each node for this run (written to run.json as they were used)."""
    common: dict[str, object] = {"params_file": config.params_file} if config.params_file else {}
    nodes: dict[str, dict[str, object]] = {
        "sim": {
            **common,
            "mode": config.mode,
            "camera_rate": config.camera_rate,
            "initial_pose": _pose_deg(start),
            "noise_sigma": config.noise,
            # Lockstep: frame 0 waits for the recorder too, so the bag holds the whole run.
            # (servo/status: this node, the recorder and the demo's monitor)
            **({"min_image_subscribers": 2, "min_status_subscribers": 3, "lockstep_start_delay": 2.0}
               if config.record and config.mode == "lockstep" else {}),
        },
        "vision": {**common},
        "servo": {
            **common,
            **({"goal_edges_file": str(goal_file)} if goal_file is not None else {"goal_pose": _pose_deg(goal)}),
            "feature_space": config.feature_space,
            # Lockstep: the simulator waits for each answer, so edges may come > 50 ms apart in wall
            # time while the robot is still; the watchdog then only needs to catch a dead vision.
            **({"watchdog_timeout": 0.5} if config.mode == "lockstep" else {}),
            # lockstep stamps are the sim's clock (start + simulated time), behind the wall clock
            **({"edge_clock": "joints"} if config.mode == "lockstep" else {}),
        },
        "recorder": {
            **common,
            "output_dir": str(bag),
            # Subscribe before the other nodes start, so the bag holds the run from its first frame.
            "topics": par4_topics(),
            "custom_data": "goal=" + " ".join(f"{v:.9g}" for v in _pose_deg(goal)),
        },
    }
    if config.mode == "realtime" and config.rt_priority:
        for name in ("sim", "vision", "servo"):
            nodes[name][REALTIME_PRIORITY] = config.rt_priority
    for name, extra in config.extra.items():
        nodes.setdefault(name, {}).update(extra)
    return nodes


EXECUTABLES = {"recorder": "recorder_node", "servo": "servo_node", "vision": "vision_node", "sim": "sim_node"}


class _Monitor:
    """Subscribes to servo/status and ground_truth/pose in this process."""

    def __init__(self) -> None:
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
        self.converged_at: float | None = None
        self.initial_error: float | None = None
        self.history: deque[tuple[float, float]] = deque()  # (status time, ||e||) while servoing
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
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self.lock:
            if self.first_stamp is None:
                self.first_stamp = t
            self.status_time = t - self.first_stamp
            self.last_status = msg
            self.count += 1
            if msg.state == msg.STATE_SERVOING:
                if self.initial_error is None:
                    self.initial_error = msg.error_norm
                self.history.append((self.status_time, msg.error_norm))
            if msg.state == msg.STATE_CONVERGED and self.converged_at is None:
                self.converged_at = self.status_time
            elif msg.state == msg.STATE_SERVOING:
                self.converged_at = None

    def plateau(self, window: float) -> float | None:
        """Median ||e|| of the last window if it settled (see DemoConfig.plateau), else None."""
        with self.lock:
            if self.initial_error is None or not self.history:
                return None
            t_end = self.history[-1][0]
            while self.history and self.history[0][0] < t_end - 2.0 * window:
                self.history.popleft()
            if t_end - self.history[0][0] < 1.9 * window:
                return None
            recent = [e for t, e in self.history if t >= t_end - window]
            before = [e for t, e in self.history if t < t_end - window]
            e0 = self.initial_error
        now, prev = float(np.median(recent)), float(np.median(before))
        return now if now < 0.05 * e0 and now > 0.95 * prev else None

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
    check_demo_config(config, params, start, goal)  # before any folder or process
    run_dir = make_run_dir(config.output, name, config.mode)
    logs, bag = run_dir / "logs", run_dir / "bag"
    shutil.copyfile(params.source, run_dir / "par4.yaml")
    domain = config.domain_id if config.domain_id is not None else free_domain_id()
    env = ros_env(domain_id=domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")})
    goal_file = None
    if config.goal_source == "image":
        try:
            goal_file = teach_goal(params, goal, config.noise, run_dir / "goal_edges.yaml")
        except ValueError:
            shutil.rmtree(run_dir, ignore_errors=True)  # nothing started: leave nothing behind
            raise
    nodes = node_parameters(config, params, start, goal, bag, goal_file)
    run_info = {
        "scenario": name,
        "start_pose": _pose_deg(start),
        "goal_pose": _pose_deg(goal),
        "config": asdict(config),
        "domain_id": domain,
        "nodes": nodes,
    }
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))

    say = (lambda *a: None) if config.quiet else (lambda *a: print(*a, flush=True))
    say(f"par4 demo: {name} ({config.mode}, camera {config.camera_rate:g} Hz, noise {config.noise:g}), "
        f"goal {np.round(_pose_deg(goal), 4).tolist()}, domain {domain}")
    say(f"run folder: {run_dir}")

    interrupted = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    monitor = _Monitor()
    group = ProcessGroup()
    t0 = time.monotonic()
    outcome, reason = "timeout", f"no convergence within {config.timeout:g} s"
    settled_at: float | None = None
    try:
        order = ["recorder", "servo", "vision", "sim"] if config.record else ["servo", "vision", "sim"]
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
                status, t_status, conv = monitor.last_status, monitor.status_time, monitor.converged_at
            if conv is not None and t_status - conv >= config.settle:
                outcome, reason = "converged", status.reason if status is not None else ""
                break
            floor = monitor.plateau(config.plateau)
            if floor is not None:
                # Through images ||e|| stops at the vision's error floor, above the servo's threshold.
                outcome, settled_at = "settled", t_status
                reason = f"||e|| at its floor ({floor:.3e}): < 5 % decrease over {config.plateau:g} s"
                break
            if now > config.timeout:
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
                                                   monitor.converged_at, monitor.count, monitor.pose)
        monitor.close()
    wall = time.monotonic() - t0
    pos_mm = th_deg = None
    if pose is not None:
        pos_mm = float(np.linalg.norm(pose[:3] - goal[:3]) * 1e3)
        th_deg = float(abs(math.degrees(pose[3] - goal[3])))
    counts = node_log_counts(logs)  # the nodes' exit lines (they have all stopped)
    result = DemoResult(
        run_dir=str(run_dir), outcome=outcome, reason=reason, sim_time=t_status, wall_time=wall,
        final_error_norm=None if status is None else float(status.error_norm),
        final_state="none" if status is None else STATE_NAMES.get(status.state, str(status.state)),
        convergence_time=conv, settled_time=settled_at, position_error_mm=pos_mm, theta_error_deg=th_deg,
        statuses=count,
        dead_processes=[f"{n} (exit {c})" for n, c in codes.items() if c not in (0, None, -signal.SIGINT, 130)],
        frames_lost_in_loop=loop_lost(counts), node_counts=counts,
    )  # fmt: skip
    run_info["exit_codes"] = codes  # negative: killed by that signal (-2 SIGINT is a normal stop)
    run_info["result"] = asdict(result)
    (run_dir / "run.json").write_text(json.dumps(run_info, indent=2))
    if config.report and config.record and (bag.exists()):
        report_dir = run_dir / "report"
        cmd = [find_executable("par4"), "report", str(bag), "--output", str(report_dir),
               "--goal", *[f"{v:.9g}" for v in _pose_deg(goal)]]  # fmt: skip
        say("writing the report...")
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if done.returncode != 0:
            say(f"report failed: {(done.stderr or done.stdout).strip().splitlines()[-1:]}")
    say(format_result(result))
    return result


def format_result(r: DemoResult) -> str:
    def f(v: float | None, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    return "\n".join([
        f"outcome: {r.outcome} ({r.reason})" if r.reason else f"outcome: {r.outcome}",
        f"final ||e||: {f(r.final_error_norm, '.3e')}   state: {r.final_state}   statuses: {r.statuses}",
        (f"converged at {f(r.convergence_time, '.3f')} s" if r.settled_time is None
         else f"settled (detected) at {r.settled_time:.3f} s")
        + f"   run time: {r.sim_time:.3f} s (status stamps), {r.wall_time:.1f} s wall",
        f"final pose error (ground truth): {f(r.position_error_mm, '.4f')} mm, {f(r.theta_error_deg, '.5f')} deg",
        f"frames lost in the loop (the nodes' counts): {f(r.frames_lost_in_loop, 'd')}"
        + (f"  (sim skipped {n['sim'].get('frames_skipped', 0):.0f}, lost before the vision "
           f"{n['vision'].get('images_lost', 0):.0f}, before the servo {n['servo'].get('edges_lost', 0):.0f})"
           if (n := r.node_counts) and r.frames_lost_in_loop is not None else ""),
        f"run folder: {r.run_dir}  (bag/, report/, logs/, run.json)",
    ])  # fmt: skip


def main_exit_code(result: DemoResult) -> int:
    return 0 if result.outcome in ("converged", "settled") else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_exit_code(run_demo(DemoConfig())))
