"""Print the README's topic and parameter tables from the code (the one definition of each).

    .venv/bin/python scripts/readme_tables.py > /tmp/tables.md
"""

from __future__ import annotations

import yaml

from par4_bag import recorder_params
from par4_description import names
from par4_description.params import default_params_path
from par4_runtime.node_params import flatten
from par4_runtime.ros_main import REALTIME_PRIORITY
from par4_servo import node_params as servo_params
from par4_sim import node_params as sim_params
from par4_vision import node_params as vision_params

TOPICS = [
    (names.JOINT_STATES, "sensor_msgs/JointState", "sim", "vision, servo",
     "q1..q4 encoder reading [rad] (true q - joint_offsets), velocity [rad/s]"),
    (names.IMAGE, "sensor_msgs/Image", "sim", "vision", "mono8 640x480 camera image"),
    (names.CAMERA_INFO, "sensor_msgs/CameraInfo", "sim", "vision",
     "K and plumb_bob D of the model (the calibration a driver publishes), same stamp as the image"),
    (names.GROUND_TRUTH_POSE, "geometry_msgs/PoseStamped", "sim", "demo, report", "true C4 pose, theta as yaw"),
    (names.ROBOT_MARKERS, "visualization_msgs/MarkerArray", "sim", "Foxglove, RViz", "arms, 8 legs, nacelle, camera"),
    (names.LEG_EDGES, "par4_interfaces/LegEdges", "vision", "servo", "8 edges, stamped with their image"),
    (names.VISION_DEBUG_IMAGE, "sensor_msgs/Image", "vision", "you", "bgr8, edges drawn (debug_image:=true)"),
    (names.SERVO_COMMANDS_STAMPED, "sensor_msgs/JointState", "servo", "sim (realtime), a driver",
     "the command stamped with the image it answers: name q1..q4, velocity [rad/s]; refuse it when the stamp "
     "is older than the bound (sim: max_command_age), stop when commands stop (par4_servo README, "
     "\"Command contract\")"),
    (names.SERVO_COMMANDS, "std_msgs/Float64MultiArray", "servo", "a ros2_control driver",
     "the same command unstamped: data = qdot of q1..q4 [rad/s], one per leg_edges; stop the motors when "
     "they stop (par4_servo README)"),
    (names.SERVO_STATUS, "par4_interfaces/ServoStatus", "servo", "sim (lockstep), demo", "state, reason, e, V, qdot"),
    (names.SERVO_GOAL_EDGES, "par4_interfaces/LegEdges", "you", "servo", "new desired edges s*"),
    (names.SERVO_GOAL_POSE, "geometry_msgs/PoseStamped", "you", "servo", "new desired pose (s* from the model)"),
    (names.SERVO_DESIRED_EDGES, "par4_interfaces/LegEdges", "servo", "recorder, reprocess",
     "the s* in use: on each new goal (transient local), then every second"),
    (names.SERVO_DESIRED_JOINTS, "sensor_msgs/JointState", "servo", "recorder, reprocess",
     "its q* when known, same stamp"),
    (names.TF_STATIC, "tf2_msgs/TFMessage", "sim (or static_tf_node)", "Foxglove, RViz, tf2",
     f"{names.BASE_FRAME} -> {names.CAMERA_FRAME} (the parameter file's camera pose), transient local"),
    (names.TF, "tf2_msgs/TFMessage", "sim", "Foxglove, RViz, tf2",
     f"{names.BASE_FRAME} -> {names.NACELLE_FRAME}, par4_arm_1..4 (ground truth, each frame's stamp)"),
    (names.CLOCK, "rosgraph_msgs/Clock", "sim (lockstep)", "every node (use_sim_time)",
     "the simulated time: each frame's stamp before its messages"),
]


def cell(v: object) -> str:
    return str(v).replace("|", "\\|").replace("\n", " ")


def table(rows: list[tuple], header: tuple[str, ...]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def main() -> None:
    print("### Topics\n")
    print(table([(f"`{t[0]}`", *t[1:]) for t in TOPICS], ("topic", "type", "from", "to", "content")))
    print(f"\nService: `servo_node/{names.CAPTURE_GOAL[2:]}` (std_srvs/Trigger): the current edges become the goal.\n")
    raw = yaml.safe_load(default_params_path().read_text())
    print("### Robot and camera (`par4_description/config/par4.yaml`, every node; `-p key:=value` overrides)\n")
    print(table([(f"`{k}`", v) for k, v in flatten({k: v for k, v in raw.items() if k != "scenarios"}).items()],
                ("key", "nominal")))
    print("\n### Every loop node (`sim_node`, `vision_node`, `servo_node`) and `recorder_node`\n")
    print(table([(f"`{REALTIME_PRIORITY}`", 0, "SCHED_FIFO priority 1-99 of the node's process once started, "
                  "middleware threads included (0 = normal scheduling; `par4 demo --mode realtime`: 10 for the "
                  "sim and the vision, 20 for the servo (its watchdog timer preempts them), 0 for the "
                  "recorder; a recorder below the loop keeps its SIGKILL loss within "
                  "flush_period on a loaded machine; without the permission the node logs why and keeps "
                  "normal scheduling)")],
                ("parameter", "default", "meaning")))
    for title, specs in [
        ("sim_node", sim_params.SCHEMA),
        ("vision_node", vision_params.all_specs()),
        ("servo_node", servo_params.SCHEMA),
        ("recorder_node", recorder_params.SCHEMA),
    ]:
        print(f"\n### `{title}`\n")
        print(table([(f"`{s.name}`", s.default, s.description) for s in specs], ("parameter", "default", "meaning")))


if __name__ == "__main__":
    main()
