"""CPU the servo's process takes for a stream of joint states and edges, alone (no sim, no vision).

    .venv/bin/python benchmarks/servo_cpu.py [--edges-rate 250] [--joints-rate 500] [--seconds 15]

``benchmarks/node_cpu.py`` measures every node of the loop at once, where a loaded machine moves
each share by more than a change in one node; here one servo_node (``queue_policy newest``, SCHED_FIFO
``--rt-priority`` where permitted) gets joint states and edges from this process at fixed rates
(the model's edges at the start pose, stamped now, so each is answered; this process at SCHED_FIFO
``--feeder-rt``, below the servo), and its process CPU
(``/proc/<pid>/stat``) is read over ``--seconds`` after ``--warmup``. The code measured is the one
the interpreter imports (``PYTHONPATH`` or another checkout's venv). Prints one line, writes JSON
(``--output``) with the CPU model, clock, load and the tree's commit.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", "rb") as f:
        fields = f.read().rsplit(b")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def main() -> None:
    import numpy as np
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    import par4_servo.servo_node as servo_module
    from par4_bringup.doctor import machine_info, source_commit
    from par4_description import load_params, model_edges, names
    from par4_interfaces.msg import LegEdges
    from par4_runtime.processes import NodeProcess, find_executable, ros_args
    from par4_runtime.ros_env import free_domain_id, ros_env
    from par4_servo.messages import arrays_to_edges

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edges-rate", type=float, default=250.0)
    ap.add_argument("--joints-rate", type=float, default=500.0)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--rt-priority", type=int, default=20, help="the servo's SCHED_FIFO priority (0: normal)")
    ap.add_argument("--feeder-rt", type=int, default=5,
                    help="this process's SCHED_FIFO priority: it keeps its rates on a loaded machine (0: normal)")
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "servo_cpu.json"))
    args = ap.parse_args()
    params = load_params()
    me = model_edges(params, None, params.start_pose)
    goal = [float(v) for v in params.scenarios["general"][:3]] + [float(np.degrees(params.scenarios["general"][3]))]
    env = ros_env(domain_id=free_domain_id())
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})
    logs = Path("/tmp") / f"servo_cpu_{os.getpid()}"
    argv = [find_executable("servo_node"), *ros_args({"goal_pose": goal, "queue_policy": "newest",
                                                     "realtime_priority": args.rt_priority})]
    proc = NodeProcess("servo", argv, env, logs).start()
    if args.feeder_rt:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(args.feeder_rt))
        except PermissionError:
            print("servo_cpu: no permission for SCHED_FIFO: the feeder runs with normal scheduling")
    rclpy.init()
    node = rclpy.create_node("servo_cpu_feeder")
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    pub_j = node.create_publisher(JointState, names.JOINT_STATES, qos)
    pub_e = node.create_publisher(LegEdges, names.LEG_EDGES, qos)
    answers = [0]
    node.create_subscription(Float64MultiArray, names.SERVO_COMMANDS, lambda m: answers.__setitem__(0, answers[0] + 1),
                             qos)
    js = JointState(name=list(names.JOINT_NAMES), position=[float(v) for v in me.q])
    try:
        t_end = time.monotonic() + 60.0
        while (pub_e.get_subscription_count() == 0 or pub_j.get_subscription_count() == 0) and time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
        dt_j, dt_e = 1.0 / args.joints_rate, 1.0 / args.edges_rate
        t0 = time.monotonic()
        next_j = next_e = t0
        cpu0 = answered0 = None
        sent = 0
        while True:
            now = time.monotonic()
            if cpu0 is None and now - t0 >= args.warmup:
                cpu0, answered0, w0, sent0 = _cpu_s(proc.proc.pid), answers[0], now, sent
            if now - t0 >= args.warmup + args.seconds:
                break
            if now >= next_j:
                js.header.stamp = node.get_clock().now().to_msg()
                pub_j.publish(js)
                next_j += dt_j
            if now >= next_e:
                pub_e.publish(arrays_to_edges(me.n_c, me.n_p, np.ones((4, 2), dtype=bool),
                                              node.get_clock().now().to_msg()))
                sent += 1
                next_e += dt_e
            rclpy.spin_once(node, timeout_sec=max(0.0, min(next_j, next_e) - time.monotonic()))
        window = time.monotonic() - w0
        cpu = _cpu_s(proc.proc.pid) - cpu0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        proc.stop()
    commit = source_commit(ROOT)
    result = {"benchmark": "servo_cpu", "machine": machine_info(), "commit": commit,
              "servo_module": servo_module.__file__, "edges_rate_hz": args.edges_rate,
              "joints_rate_hz": args.joints_rate, "window_s": round(window, 2),
              "servo_cpu_share": round(cpu / window, 4), "edges_sent": sent - sent0,
              "commands_received": answers[0] - answered0, "load_avg_end": list(os.getloadavg())}
    print(f"servo ({servo_module.__file__}): {100 * cpu / window:.1f} % of a core over {window:.1f} s, edges "
          f"{args.edges_rate:g} Hz, joints {args.joints_rate:g} Hz; {result['edges_sent']} edges sent, "
          f"{result['commands_received']} commands back; load {os.getloadavg()[0]:.1f}")
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
