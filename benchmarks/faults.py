"""The safety campaign's numbers: bad inputs tried and commands issued on them, faults injected into
short realtime runs (kill, stop, restart each node and the recorder), with and without a load
generator on both cores. (One file over 400 lines: the campaign is run and read as one.)

    .venv/bin/python benchmarks/faults.py [--fuzz 300] [--skip-runs] [--only NAME]

Part 1 (cores, no ROS): every kind of :mod:`par4_servo.adversarial` input ``--fuzz`` times into the
servo's control core, random commands into the simulator, random values into the servo's
parameter schema, random mutations of the parameter file into its loader; counted: inputs tried,
commands issued (non-zero qdot, or a refused-looking command accepted), exceptions other than the
documented refusal.

Part 2 (processes, realtime, camera ``--camera-rate`` (100 Hz), ``--rt-priority`` (normal scheduling)):
sim, vision, servo (watchdog 50 ms; the servo ``--servo-rt``,
by default ``par4 demo``'s rule: 10 above the sim and the vision) and the recorder on their own
domain; once the robot moves, one fault; then:
- watchdog latency (vision killed), from the run's bag in the nodes' own times
  (``benchmarks/watchdog_bag.py``): the last frame the control law answered (its status's stamp)
  -> the servo's first zero command (its status stamp) and -> the sim's first joint state with
  zero velocity; the recorder (SCHED_FIFO 5 in the watchdog tries, below the loop) records the
  small topics only there;
- stale commands: non-zero commands whose frame was older than watchdog + 50 ms when the servo sent
  them;
- robot stopped: the sim's joint velocities zero after the fault (the sim's own command_timeout);
- survived: every process not hit by the fault still running at the end, none died on input;
- resumed: non-zero commands again after a restart;
- data lost: recorder SIGKILLed, then ``par4 bag recover``: kill time - last recovered message.
"load" runs add two busy-looping processes (one per core) from before the nodes start to the end.
``--restarts N``: the servo and vision kills N times each; resumed = a status of the law again
(SERVOING or its outcomes) from the restarted node, with the time to it and to its first log line.
``--watchdog-tries N``: N vision kills (no restart) at ``--watchdog-rate`` without and with the busy
loops; the bag also gives the stamped commands the sim executes (``servo/commands_stamped``): those
sent already older than the sim's ``max_command_age``, and joint states of the robot moving on a
stale command (target 0), and the sim's log its count of refused stale commands; ``--keep-logs DIR``
keeps every node's log and the bags of those tries there. Full disk: :func:`full_disk_runs`.
Recorder kills under load: :func:`recorder_kill_tries`.

Prints Markdown tables and writes benchmarks/results/faults*.json (``-o``) with the CPU model, the
load and the commit, after each part.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from par4_runtime.stamps import stamp_ns

sys.path.insert(0, str(Path(__file__).resolve().parent))
from watchdog_bag import watchdog_from_bag  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "faults.json"
LISTENER_RT = 0  # SCHED_FIFO priority of this measuring process in part 2 (0: the loop's); --listener-rt
LAW_STATES = (1, 2, 5, 6)  # ServoStatus SERVOING, CONVERGED, SETTLED, STALLED: the control law commands
WATCHDOG = 0.05
GOAL = [0.1, -0.1, -0.85, 20.0]


# --- part 1: cores ---------------------------------------------------------------------------------
def fuzz_cores(n: int, seed: int = 0) -> list[dict[str, Any]]:
    import yaml

    from par4_description.params import ParamError, default_params_path, load_params
    from par4_servo.adversarial import KINDS, _nominal, bad_input
    from par4_servo.config import ServoConfig
    from par4_servo.control import Controller
    from par4_servo.goal import goal_from_pose
    from par4_servo.node_params import SCHEMA, servo_config
    from par4_sim.simulation import validate_command

    params = load_params()
    goal = goal_from_pose(params, params.scenarios["general"])
    rng = np.random.default_rng(seed)
    rows = []
    for kind, (_, must_be_zero) in sorted(KINDS.items()):
        tried = moved = errors = 0
        for _ in range(n):
            seed_k = int(rng.integers(0, 2**63))
            n_c, n_p, valid, q = bad_input(params, kind, np.random.default_rng(seed_k))
            tried += 1
            try:
                out = Controller(params, ServoConfig(), goal).step(n_c, n_p, valid, q)
            except Exception:
                errors += 1
                continue
            if must_be_zero:
                moved += int(out.qdot.any())
            else:  # one leg flipped: a command that used a flipped edge counts
                before, _ = _nominal(params, np.random.default_rng(seed_k))
                moved += int((out.used & ((n_c * before.n_c).sum(-1) < 0)).any() and out.qdot.any())
        rows.append({"input": f"servo core: {kind}", "tried": tried, "commands": moved, "exceptions": errors})
    # simulator: random commands (NaN, inf, huge, wrong sizes, beyond the limit)
    tried = accepted_bad = errors = 0
    limit = 2.0
    for _ in range(n * 4):
        size = int(rng.choice([0, 1, 3, 4, 4, 4, 5, 8]))
        v = rng.choice([np.nan, np.inf, -np.inf, 1e300, 3.0, -5.0, 0.5], size=size) * rng.uniform(0.5, 1.5, size)
        tried += 1
        try:
            ok = validate_command(v, limit)[0] is not None
        except Exception:
            errors += 1
            continue
        bad = size != 4 or not np.isfinite(v).all() or np.abs(v).max() > limit
        accepted_bad += int(ok and bad)
    rows.append({"input": "sim: joint-velocity commands", "tried": tried, "commands": accepted_bad,
                 "exceptions": errors})
    # servo parameters: random values; accepted beyond the hardware limits counts as a failure
    hw = params.hardware_limits
    tried = beyond = errors = 0
    choices = [math.nan, math.inf, -1.0, 0.0, 1e-9, 0.3, 1.0, 10.0, 1e9, 1e308, "x", True, [1.0], None]
    for _ in range(n * 4):
        spec = SCHEMA[int(rng.integers(0, len(SCHEMA)))]
        raw = choices[int(rng.integers(0, len(choices)))]
        values = {s.name: s.default for s in SCHEMA}
        tried += 1
        try:
            value, err = spec.problem(raw)
            if err is not None:
                continue
            values[spec.name] = value
            cfg = servo_config(values, params)
        except ParamError:
            continue
        except Exception:
            errors += 1
            continue
        beyond += int(cfg.max_joint_velocity > hw.max_joint_velocity
                      or values["watchdog_timeout"] > hw.max_command_timeout
                      or cfg.unit_tolerance > hw.max_unit_tolerance or cfg.max_closure_error > hw.max_closure_error)
    rows.append({"input": "servo parameters (values)", "tried": tried, "commands": beyond, "exceptions": errors})
    # parameter files: one leaf replaced by a random value, or a key dropped
    base = yaml.safe_load(default_params_path().read_text())
    leaves = [(sec, k) for sec, v in base.items() if isinstance(v, dict) for k in v] + [(k, None) for k in base]
    tried = errors = 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.yaml"
        for _ in range(n * 2):
            doc = yaml.safe_load(default_params_path().read_text())
            sec, key = leaves[int(rng.integers(0, len(leaves)))]
            value = [math.nan, -1.0, 0, 1e9, "x", [], [1.0, 2.0], None, {"a": 1}][int(rng.integers(0, 9))]
            if key is None:
                doc.pop(sec) if rng.random() < 0.5 else doc.__setitem__(sec, value)
            else:
                doc[sec][key] = value
            path.write_text(yaml.safe_dump(doc))
            tried += 1
            try:
                load_params(path)
            except ParamError:
                pass
            except Exception:
                errors += 1
    rows.append({"input": "parameter files (one key broken)", "tried": tried, "commands": None, "exceptions": errors})
    return rows


# --- part 2: processes -----------------------------------------------------------------------------
class Listener:
    """servo/status, servo/commands, leg_edges and joint_states with their receive times (wall)."""

    def __init__(self, light: bool = False) -> None:
        """``light``: statuses and commands only (what tells that the robot moves)."""
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from par4_description import names
        from par4_interfaces.msg import LegEdges, ServoStatus

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("par4_faults", context=self.context)
        qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.status: list[tuple[float, Any]] = []
        self.commands: list[tuple[float, np.ndarray]] = []
        self.edges: list[float] = []
        self.joints: list[tuple[float, np.ndarray]] = []
        self.node.create_subscription(ServoStatus, names.SERVO_STATUS, lambda m, i: self._add(self.status, m, i), qos)
        self.node.create_subscription(Float64MultiArray, names.SERVO_COMMANDS,
                                      lambda m, i: self._add(self.commands, np.array(m.data), i), qos)
        if not light:
            self.node.create_subscription(LegEdges, names.LEG_EDGES, lambda m, i: self._add(self.edges, None, i),
                                          qos)
            self.node.create_subscription(JointState, names.JOINT_STATES,
                                          lambda m, i: self._add(self.joints, np.array(m.velocity), i), qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _add(self, where: list, item: Any, info: Any) -> None:
        """Times are the publishers' send times (DDS source timestamps, the host's wall clock), not
        this process's: its own delays under load are not measured."""
        t = (info.get("source_timestamp") or time.time_ns()) * 1e-9
        with self.lock:
            where.append(t if item is None else (t, item))

    def _spin(self) -> None:
        while self.rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:
                return

    def moving(self) -> bool:
        with self.lock:
            return sum(np.abs(c).max() > 1e-3 for _, c in self.commands[-20:]) >= 10

    def close(self) -> None:
        self.rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


def _stamp(s: Any) -> float:
    return stamp_ns(s.header.stamp) * 1e-9


def _states(status: list[tuple[float, Any]]) -> dict[str, int]:
    """How many statuses of each state and reason (what the servo said while waiting)."""
    out: dict[str, int] = {}
    for _, st in status:
        key = f"{st.state}: {st.reason[:70]}"
        out[key] = out.get(key, 0) + 1
    return out


def run_fault(name: str, fault: str, target: str, load: bool, tmp: Path, rt: int = 0,
              camera_rate: float = 100.0, restart: bool = True, move_timeout: float = 90.0,
              servo_rt: int = 0, watchdog_only: bool = False) -> dict[str, Any]:
    """One short realtime run with one fault; see the module docstring for what is measured.

    ``watchdog_only``: the bag holds the small topics only (the recorder at SCHED_FIFO 5 when the
    loop is realtime, so that it keeps them all), this process listens to the servo only and at
    normal scheduling: it starts the fault, the bag measures."""
    from par4_bag.reader import open_bag
    from par4_bringup.demo_args import servo_rt_priority
    from par4_bringup.node_config import load_node_parameters
    from par4_description import names
    from par4_runtime.processes import NodeProcess, ProcessGroup, find_executable, prepare_restart, ros_args, wait_for
    from par4_runtime.ros_env import free_domain_id, ros_env

    domain = free_domain_id()
    env = ros_env(domain_id=domain)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    logs = tmp / name
    bag = logs / "bag"
    params = {
        "servo": {"goal_pose": GOAL, "watchdog_timeout": WATCHDOG},
        # as `par4 demo --mode realtime` runs it: images too old to command with are skipped
        "vision": {"max_image_age": load_node_parameters("realtime")["vision"]["max_image_age"]},
        "sim": {"mode": "realtime", "camera_rate": camera_rate, "max_command_age": WATCHDOG},
        "recorder": {"output_dir": str(bag), "stats_period": 0.0, "include_regex":
                     "^/(servo/status|servo/commands|servo/commands_stamped|leg_edges|joint_states)$"
                     if watchdog_only else
                     "^/(camera/image_raw|servo/status|servo/commands|servo/commands_stamped|leg_edges|joint_states)$"},
    }
    exe = {"sim": "sim_node", "vision": "vision_node", "servo": "servo_node", "recorder": "recorder_node"}
    if rt:  # as `par4 demo --mode realtime` does: the loop nodes at SCHED_FIFO, the recorder not
        for n in ("sim", "vision", "servo"):
            params[n]["realtime_priority"] = rt
        params["servo"]["realtime_priority"] = servo_rt or servo_rt_priority(rt)
        if watchdog_only:
            params["recorder"].update(realtime_priority=5, queue_depth=1000)

    def node(n: str) -> NodeProcess:
        return NodeProcess(n, [find_executable(exe[n]), *ros_args(params[n])], env, logs)

    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)] if load else []
    if rt and not watchdog_only:  # the measuring process at the loop's priority too, or its own delays
        # would be measured; reset on fork: the processes it starts get normal scheduling (the nodes set their own)
        with contextlib.suppress(PermissionError, AttributeError, OSError):
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(LISTENER_RT or rt))
    listener = Listener(light=watchdog_only)
    group = ProcessGroup()
    row: dict[str, Any] = {"run": name, "fault": fault, "target": target, "load": load, "rt_priority": rt,
                           "servo_rt_priority": params["servo"].get("realtime_priority", 0),
                           "camera_rate_hz": camera_rate}
    try:
        for n in ("recorder", "servo", "vision", "sim"):
            group.add(node(n))
        if target == "recorder":  # its loss does not need a moving robot: data on disk is enough
            mcap = bag / "bag_0.mcap"
            ready = wait_for(lambda: mcap.exists() and mcap.stat().st_size > 200_000, timeout=90.0)
        else:
            ready = wait_for(listener.moving, timeout=move_timeout)
        if not ready:
            row["error"] = "the robot never moved" if target != "recorder" else "no data recorded"
            with listener.lock:
                row["states"] = _states(list(listener.status))
                row["edges_received"] = len(listener.edges)
            row["log_tails"] = {p.name: p.log_text().splitlines()[-4:] for p in group.nodes}
            return row
        # a restarted servo or vision must find the goal still far: the fault comes soon after the start
        time.sleep(0.3 if restart and fault == "kill" and target in ("servo", "vision") else 1.0)
        victim = next(p for p in group.nodes if p.name == target)
        with listener.lock:
            row["e_at_fault"] = round(listener.status[-1][1].error_norm, 4) if listener.status else None
        t_fault = time.time()
        row["t_fault_ns"] = int(t_fault * 1e9)
        if fault == "kill":
            victim.send(signal.SIGKILL)
        elif fault == "stop":
            victim.send(signal.SIGSTOP)
            time.sleep(0.3)
            victim.send(signal.SIGCONT)
        time.sleep(1.5)
        if fault == "kill" and target != "recorder" and restart:  # restart it: the loop must resume
            victim.proc.wait(timeout=5.0)
            topic = names.SERVO_STATUS if target == "servo" else names.LEG_EDGES
            row["dropped_before_restart"] = prepare_restart(lambda: listener.node.count_publishers(topic) == 0)
            t_restart = time.time()
            group.add(node(target))
            # resumed: the law commands again (SERVOING or one of its outcomes), and the robot moves
            row["resumed"] = wait_for(lambda: any(t > t_restart and s.state in LAW_STATES
                                                  for t, s in list(listener.status)), timeout=60.0)
            moved = wait_for(lambda: any(t > t_restart and np.abs(c).max() > 1e-3
                                         for t, c in list(listener.commands)), timeout=5.0 if row["resumed"] else 0.0)
            with listener.lock:
                after = [(t, s) for t, s in listener.status if t > t_restart]
                first_move = next((t for t, c in listener.commands if t > t_restart and np.abs(c).max() > 1e-3), None)
            first_law = next(((t, s) for t, s in after if s.state in LAW_STATES), None)
            row["resume_s"] = None if first_law is None else round(first_law[0] - t_restart, 2)
            row["e_at_resume"] = None if first_law is None else round(first_law[1].error_norm, 4)
            row["moved_after_restart"] = moved
            new_node = group.nodes[-1]
            stamps = [float(m.group(1)) for m in re.finditer(r"^\[\w+\] \[(\d+\.\d+)\]", new_node.log_text(), re.M)]
            stamps = [x for x in stamps if x > t_restart]  # its log file is the killed node's, appended
            row["restarted_first_log_s"] = round(stamps[0] - t_restart, 2) if stamps else None
            row["move_s"] = None if first_move is None else round(first_move - t_restart, 2)
            row["states_after_restart"] = _states(after)  # what the servo said, to tell why it waits
            if not row["resumed"]:
                row["log_tails"] = {p.name: p.log_text().splitlines()[-6:] for p in group.nodes if p.proc}
        time.sleep(0.5)
        with listener.lock:
            status, joints = list(listener.status), list(listener.joints)
        stale = [t - _stamp(s) for t, s in status if any(s.joint_velocities) and t - _stamp(s) > WATCHDOG + 0.05]
        row["stale_commands"] = len(stale)
        row["worst_stale_ms"] = round(max(stale) * 1e3, 1) if stale else 0.0
        if watchdog_only:  # this process listened at normal scheduling: the bag's count is the one
            row["stale_commands_listener"] = row.pop("stale_commands")
        if target == "vision" and fault == "kill":
            # the nodes' own stamps in the bag (watchdog_bag): the recorder finishes it first
            rec = next(p for p in group.nodes if p.name == "recorder")
            row["recorder_exit"] = rec.stop(timeout=15.0)
            bag_row = watchdog_from_bag(bag, int(t_fault * 1e9), WATCHDOG, WATCHDOG)
            row["bag"] = bag_row
            row["watchdog_ms"] = bag_row.get("watchdog_ms")
            row["robot_stopped_ms"] = bag_row.get("robot_stopped_ms")
            # the stale check over the whole run in the nodes' times: non-zero commands sent more than
            # the watchdog time after their frame's stamp
            row["stale_commands_bag"] = bag_row.get("stale_commands")
            row["late_stamped_sent"] = bag_row.get("late_stamped_sent")
            row["stale_motion"] = bag_row.get("stale_motion")
        if target in ("servo", "vision") and fault in ("kill", "stop"):
            zero_v = [t for t, v in joints if t > t_fault and v.size and not v.any()]
            row["robot_held"] = bool(zero_v) or row.get("robot_stopped_ms") is not None
        # the recorder stopped above to finish the bag is no casualty
        survivors = [p for p in group.nodes if p is not victim and p.proc is not None
                     and not (p.name == "recorder" and "recorder_exit" in row)]
        row["survived"] = all(p.alive() for p in survivors)
        if target == "recorder":
            victim.proc.wait(timeout=5.0)
            p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag)],
                               capture_output=True, text=True, timeout=120)
            row["recover_exit"] = p.returncode
            if p.returncode == 0:
                b = open_bag(bag)
                last = max(m.log_time for m in b.messages()) * 1e-9
                row["data_lost_ms"] = round((t_fault - last) * 1e3, 1)
                row["messages_kept"] = b.message_count
        return row
    finally:
        group.stop(timeout=8.0)
        sim = next((p for p in group.nodes if p.name == "sim"), None)
        if sim is not None:  # its exit line: the stamped commands it refused as too old
            m = re.search(r"refused (\d+) commands stamped more than max_command_age", sim.log_text())
            row["sim_refused_stale"] = int(m.group(1)) if m else 0
        servo = next((p for p in group.nodes if p.name == "servo"), None)
        if servo is not None:  # its exit line: how often its watchdog timer did not run on time
            m = re.search(r"watchdog timer late (\d+) times .* the longest gap ([\d.]+) ms", servo.log_text())
            row["servo_timer_late"] = [int(m.group(1)), float(m.group(2))] if m else [0, 0.0]
        listener.close()
        for b in burners:
            b.kill()
            b.wait()
        with contextlib.suppress(PermissionError, AttributeError, OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        subprocess.run([find_executable("fastdds"), "shm", "clean"], capture_output=True, timeout=30)


def recorder_kill_tries(n: int, tmp: Path, flush_period: float = 0.2, rt: int = 0) -> list[float]:
    """``n`` times: the recorder on the synthetic run (images 320x240 at 250 Hz, joints, status) with
    two busy loops, SIGKILLed after 1.5 s, ``par4 bag recover``: -> kill time - last message [s]."""
    from par4_bag.reader import open_bag
    from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
    from par4_runtime.ros_env import free_domain_id, ros_env

    losses = []
    for k in range(n):
        env = ros_env(domain_id=free_domain_id())
        d = tmp / f"rec{k}"
        bag = d / "bag"
        params = {"output_dir": str(bag), "include_regex": "^/(camera/image_raw|servo/status|joint_states)$",
                  "stats_period": 0.0, "flush_period": flush_period, "realtime_priority": rt}
        burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
        rec = NodeProcess("recorder", [find_executable("recorder_node"), *ros_args(params)], env, d).start()
        pub = NodeProcess("publisher", [sys.executable, "-m", "par4_bag.synthetic", "--frames", "3000", "--rate",
                                        "250", "--wait-for", "image,status"], env, d).start()
        try:
            mcap = bag / "bag_0.mcap"
            if not wait_for(lambda mcap=mcap: mcap.exists() and mcap.stat().st_size > 50_000, 60):
                losses.append(math.nan)
                continue
            time.sleep(1.5)
            rec.send(signal.SIGKILL)
            killed = time.time_ns()
            wait_for(lambda rec=rec: not rec.alive(), 10)
        finally:
            for b in burners:
                b.kill()
                b.wait()
            pub.stop()
            rec.stop()
        p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag)],
                           capture_output=True, text=True, timeout=120)
        if p.returncode != 0:
            losses.append(math.nan)
            continue
        last = max(m.log_time for m in open_bag(bag).messages())
        losses.append((killed - last) * 1e-9)
        print(f"recorder SIGKILL {k + 1}/{n}: last message {losses[-1] * 1e3:.0f} ms before the kill", flush=True)
    return losses


def watchdog_tries(n: int, rt: int, camera_rate: float, servo_rt: int = 0, loads: tuple[bool, ...] = (False, True),
                   keep: Path | None = None) -> dict[str, Any]:
    """``n`` vision SIGKILLs without and ``n`` with two busy loops (no restart), measured from the
    bag (``watchdog_only``): last frame answered -> first zero command, -> robot stopped, per try;
    the stamped commands' checks; what the servo said when the robot never moved. ``keep``: the
    logs and bags go there (one folder per try) instead of a temporary folder."""
    from par4_bringup.demo_args import servo_rt_priority

    out: dict[str, Any] = {"camera_rate_hz": camera_rate, "rt_priority": rt,
                           "servo_rt_priority": servo_rt or servo_rt_priority(rt)}
    for load in loads:
        rows = []
        with contextlib.ExitStack() as stack:
            tmp = keep or Path(stack.enter_context(tempfile.TemporaryDirectory()))
            for k in range(n):
                name = f"watchdog-{camera_rate:g}hz-{'load' if load else 'quiet'}-{k}"
                row = run_fault(name, "kill", "vision", load, tmp, rt, camera_rate, restart=False, move_timeout=60.0,
                                servo_rt=servo_rt, watchdog_only=True)
                row["load_avg_after"] = list(os.getloadavg())
                if keep is not None:
                    row["logs"] = str(tmp / name)
                print(json.dumps(row), flush=True)
                rows.append(row)
        ok = [r for r in rows if r.get("watchdog_ms") is not None]
        out["load" if load else "quiet"] = {
            "tries": n, "moved": len(ok), "watchdog_ms": [r["watchdog_ms"] for r in ok],
            "robot_stopped_ms": [r.get("robot_stopped_ms") for r in ok],
            "within_50ms": sum(r["watchdog_ms"] <= 50.0 for r in ok),
            "robot_stopped_within_ms": {str(b): sum((r.get("robot_stopped_ms") or math.inf) <= b for r in ok)
                                        for b in (50, 60, 100)},
            "status_holes": sum(bool(r["bag"].get("status_hole")) for r in ok),
            "stale_commands": sum(r.get("stale_commands_bag") or 0 for r in rows),
            "late_stamped_sent": sum(r.get("late_stamped_sent") or 0 for r in rows),
            "sim_refused_stale": sum(r.get("sim_refused_stale") or 0 for r in rows),
            "stale_motion": sum(r.get("stale_motion") or 0 for r in rows),
            "stale_motion_judged": sum(r["bag"].get("stale_motion_judged") or 0 for r in ok), "rows": rows}
    return out


def full_disk_runs(tmp: Path) -> list[dict[str, Any]]:
    """A real ENOSPC (a tmpfs of a few hundred kB, :mod:`par4_bag.small_disk`) under (a) the recorder
    node recording the synthetic run, (b) ``par4 demo --mode realtime`` whose run folder is on it.

    (a): the recorder's exit code and its line, the messages it says are on disk against those
    ``par4 bag recover -o <elsewhere>`` gets back (and holes in their sequence numbers), the in-place
    recover's exit code (no room: one line, exit 2); (b): the demo's exit code, its BAG INCOMPLETE
    lines, any traceback."""

    from par4_bag.reader import open_bag
    from par4_bag.small_disk import SmallDiskError, small_disk
    from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
    from par4_runtime.ros_env import free_domain_id, ros_env

    rows: list[dict[str, Any]] = []
    env = ros_env(domain_id=free_domain_id())
    row: dict[str, Any] = {"run": "full-disk-recorder", "disk_kb": 400}
    try:
        with small_disk(tmp / "disk_a", 400) as disk:
            bag = disk / "bag"
            params = {"output_dir": str(bag), "include_regex": "^/(camera/image_raw|servo/status|joint_states)$",
                      "stats_period": 0.0}
            rec = NodeProcess("recorder", [find_executable("recorder_node"), *ros_args(params)], env, tmp).start()
            pub = NodeProcess("publisher", [sys.executable, "-m", "par4_bag.synthetic", "--frames", "3000", "--rate",
                                            "250", "--wait-for", "image,status"], env, tmp).start()
            try:
                row["recorder_stopped_itself"] = wait_for(lambda: not rec.alive(), 90)
            finally:
                pub.stop()
            row["recorder_exit"] = rec.stop()
            log = rec.log_text()
            line = next((x for x in log.splitlines() if "writing the bag failed" in x), "")
            row["recorder_line"] = line.split("]: ", 1)[-1]
            m = re.search(r"; (\d+) messages", line)
            row["said_on_disk"] = int(m.group(1)) if m else None
            row["traceback"] = "Traceback" in log
            p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag)],
                               capture_output=True, text=True, timeout=120)
            row["recover_in_place_exit"] = p.returncode
            row["recover_in_place_line"] = p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ""
            row["left_on_disk"] = sorted(x.name for x in bag.iterdir())
            out = tmp / "recovered_a"
            p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag), "-o", str(out)],
                               capture_output=True, text=True, timeout=120)
            row["recover_elsewhere_exit"] = p.returncode
            if p.returncode == 0:
                seqs: dict[str, list[int]] = {}
                for msg in open_bag(out).messages():
                    seqs.setdefault(msg.topic, []).append(msg.sequence)
                row["recovered"] = sum(len(v) for v in seqs.values())
                row["holes"] = sum(max(v) - min(v) + 1 - len(v) for v in seqs.values())
        rows.append(row)
        row = {"run": "full-disk-demo", "disk_kb": 1024}
        with small_disk(tmp / "disk_b", 1024) as disk:
            t0 = time.monotonic()
            p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "demo", "--mode", "realtime", "--output",
                                str(disk), "--timeout", "60", "--no-report"],
                               capture_output=True, text=True, timeout=300, env=env)
            row["seconds"] = round(time.monotonic() - t0, 1)
            row["demo_exit"] = p.returncode
            row["bag_incomplete_lines"] = [x for x in p.stderr.splitlines() if "BAG INCOMPLETE" in x]
            row["outcome_line"] = next((x for x in (p.stdout + p.stderr).splitlines() if "outcome" in x), "")
            row["traceback"] = "Traceback" in p.stdout + p.stderr
        rows.append(row)
    except SmallDiskError as exc:
        row["error"] = str(exc)
        rows.append(row)
    return rows


RUNS = [  # name, fault, target, load
    ("vision-kill", "kill", "vision", False),
    ("vision-kill-load", "kill", "vision", True),
    ("vision-stop", "stop", "vision", False),
    ("vision-stop-load", "stop", "vision", True),
    ("servo-kill", "kill", "servo", False),
    ("sim-stop", "stop", "sim", False),
    ("sim-kill", "kill", "sim", False),
    ("recorder-kill-load", "kill", "recorder", True),
]


def _machine() -> dict[str, Any]:
    model = ""
    with contextlib.suppress(StopIteration, OSError):
        model = next(line.split(":", 1)[1].strip() for line in subprocess.run(
            ["lscpu"], capture_output=True, text=True).stdout.splitlines() if line.startswith("Model name"))
    from par4_bringup.doctor import source_commit

    commit = source_commit(ROOT)
    return {"cpu": model or platform.processor(), "cpus": os.cpu_count(), "load_avg": list(os.getloadavg()),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "commit": commit}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fuzz", type=int, default=300, help="inputs per kind (part 1)")
    ap.add_argument("--skip-runs", action="store_true", help="part 1 only")
    ap.add_argument("--only", default="", help="run only the part-2 runs whose name contains this")
    ap.add_argument("--camera-rate", type=float, default=100.0, help="camera rate of the part-2 runs [Hz]")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of sim, vision, servo (0: normal)")
    ap.add_argument("--restarts", type=int, default=1, help="servo and vision SIGKILL + restart runs, each this often")
    ap.add_argument("--watchdog-tries", type=int, default=0,
                    help="vision SIGKILL (no restart) this many times without and with two busy loops: the watchdog")
    ap.add_argument("--watchdog-rate", type=float, default=250.0, help="camera rate of those tries [Hz]")
    ap.add_argument("--watchdog-loads", default="quiet,load", help="which of those sets: quiet, load or both")
    ap.add_argument("--servo-rt", type=int, default=0,
                    help="the servo's SCHED_FIFO priority (0: par4 demo's, 10 above --rt-priority)")
    ap.add_argument("--listener-rt", type=int, default=0,
                    help="this measuring process's SCHED_FIFO priority (0: --rt-priority); above the loop, it "
                         "receives on time when the loop takes both cores")
    ap.add_argument("--recorder-kills", type=int, default=10, help="recorder SIGKILL tries under load (0: none)")
    ap.add_argument("--recorder-rt", type=int, default=0, help="the recorder's SCHED_FIFO priority in those tries")
    ap.add_argument("--no-full-disk", action="store_true", help="skip the full-disk runs")
    ap.add_argument("--keep-logs", default="", help="keep the watchdog tries' node logs and bags in this folder")
    ap.add_argument("-o", "--output", default="", help="results file (default benchmarks/results/faults*.json)")
    args = ap.parse_args()
    global LISTENER_RT
    LISTENER_RT = args.listener_rt
    out = Path(args.output) if args.output else RESULTS
    if not args.output and args.rt_priority:
        out = RESULTS.with_name(f"faults_rt{args.rt_priority}.json")
    result: dict[str, Any] = {"machine_before": _machine(), "argv": sys.argv[1:]}

    def save() -> None:  # after each part: a run cut short keeps what it measured
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2))

    t0 = time.monotonic()
    result["fuzz"] = fuzz_cores(args.fuzz)
    result["fuzz_seconds"] = round(time.monotonic() - t0, 1)
    save()
    print("| input | tried | commands issued | exceptions |\n|---|---:|---:|---:|")
    for r in result["fuzz"]:
        issued = "-" if r["commands"] is None else r["commands"]
        print(f"| {r['input']} | {r['tried']} | {issued} | {r['exceptions']} |")
    runs: list[dict[str, Any]] = []
    result["runs"] = runs
    if not args.skip_runs:
        with tempfile.TemporaryDirectory() as tmp:
            for name, fault, target, load in RUNS:
                if args.only and args.only not in name:
                    continue
                repeat = args.restarts if (fault, load) == ("kill", False) and target in ("servo", "vision") else 1
                for k in range(repeat):
                    row = run_fault(f"{name}-{k}" if repeat > 1 else name, fault, target, load, Path(tmp),
                                    args.rt_priority, args.camera_rate)
                    row["load_avg_after"] = list(os.getloadavg())
                    print(json.dumps(row), flush=True)
                    runs.append(row)
                    save()
    if args.watchdog_tries and not args.skip_runs:
        loads = tuple(x == "load" for x in args.watchdog_loads.split(","))
        keep = Path(args.keep_logs) if args.keep_logs else None
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
        result["watchdog"] = watchdog_tries(args.watchdog_tries, args.rt_priority, args.watchdog_rate,
                                            args.servo_rt, loads, keep)
        save()
    if not args.skip_runs and not args.no_full_disk and (not args.only or args.only in "full-disk"):
        with tempfile.TemporaryDirectory() as tmp:
            result["full_disk"] = full_disk_runs(Path(tmp))
        for r in result["full_disk"]:
            print(json.dumps(r), flush=True)
        save()
    if args.recorder_kills and not args.skip_runs:
        with tempfile.TemporaryDirectory() as tmp:
            losses = recorder_kill_tries(args.recorder_kills, Path(tmp), rt=args.recorder_rt)
        ok = [x for x in losses if math.isfinite(x)]
        result["recorder_kills"] = {"flush_period": 0.2, "recorder_rt_priority": args.recorder_rt,
                                    "losses_ms": [round(x * 1e3, 1) for x in losses],
                                    "within_flush_period": sum(x <= 0.2 for x in ok), "tries": len(losses),
                                    "load_avg": list(os.getloadavg())}
        print(f"recorder SIGKILL under load: within 0.2 s in {result['recorder_kills']['within_flush_period']} of "
              f"{len(losses)}, losses {result['recorder_kills']['losses_ms']} ms")
    result["machine_after"] = _machine()
    save()
    if runs:
        keys = ["run", "survived", "stale_commands", "watchdog_ms", "robot_stopped_ms", "robot_held", "resumed",
                "resume_s", "data_lost_ms", "error"]
        print("\n| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
        for r in runs:
            print("| " + " | ".join(str(r.get(k, "")) for k in keys) + " |")
    print(f"\nwritten {out}")


if __name__ == "__main__":
    main()
