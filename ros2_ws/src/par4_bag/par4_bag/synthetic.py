"""A small synthetic servo run (images, edges, status, commands, joint states, poses) for tests.

Not the simulator: eight straight "leg edges" move from an initial to a desired set of image lines
with ||e(t)|| = ||e(0)|| exp(-gain t), and the pose follows the same decay toward the goal, so a
report of it has known answers (decay rate = gain, final pose error ~ 0).

``python -m par4_bag.synthetic --frames 150 --rate 50`` publishes it in real time (waiting for a
subscriber on every topic first); :func:`write_bag` writes it straight into a bag without ROS.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from par4_description import names
from par4_runtime.stamps import set_stamp

WIDTH, HEIGHT = 320, 240
GAIN = 2.0  # [1/s]
GOAL = (0.1, -0.1, -0.85, 20.0)  # x y z [m] theta [deg]
START = (0.0, 0.0, -0.9, 0.0)
TOPICS = {  # key -> (topic, type); desired_edges: the s* the servo publishes (transient local)
    "image": ("/" + names.IMAGE, "sensor_msgs/msg/Image"),
    "joints": ("/" + names.JOINT_STATES, "sensor_msgs/msg/JointState"),
    "edges": ("/" + names.LEG_EDGES, "par4_interfaces/msg/LegEdges"),
    "status": ("/" + names.SERVO_STATUS, "par4_interfaces/msg/ServoStatus"),
    "commands": ("/" + names.SERVO_COMMANDS, "std_msgs/msg/Float64MultiArray"),
    "pose": ("/" + names.GROUND_TRUTH_POSE, "geometry_msgs/msg/PoseStamped"),
    "desired_edges": ("/" + names.SERVO_DESIRED_EDGES, "par4_interfaces/msg/LegEdges"),
}


def _line(angle: float, dist: float) -> np.ndarray:
    """Pixel line p = (cos a, sin a, -(cos a cx + sin a cy + d)): distance d from the centre."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c, s, -(c * WIDTH / 2 + s * HEIGHT / 2 + dist)])


DESIRED = [(math.radians(20 + 40 * k), 30.0 + 4 * k) for k in range(8)]
INITIAL = [(a + math.radians(12), d + 25.0) for a, d in DESIRED]


def edges_at(s: float) -> list[np.ndarray]:
    """The 8 pixel lines at progress ``s`` (1 = initial, 0 = desired)."""
    return [_line(ad + s * (ai - ad), dd + s * (di - dd)) for (ad, dd), (ai, di) in zip(DESIRED, INITIAL, strict=True)]


def render(lines: list[np.ndarray]) -> np.ndarray:
    import cv2

    from par4_bag.report_figures import line_in_image

    img = np.full((HEIGHT, WIDTH), 30, dtype=np.uint8)
    for p in lines:
        seg = line_in_image(p, WIDTH, HEIGHT)
        if seg is not None:
            (u0, u1), (v0, v1) = seg
            cv2.line(img, (int(u0), int(v0)), (int(u1), int(v1)), 220, 2)
    return img


def _stamp(msg_header: Any, ns: int) -> None:
    set_stamp(msg_header.stamp, ns)
    msg_header.frame_id = names.CAMERA_FRAME


def _edges_msg(lines: list[np.ndarray], ns: int) -> Any:
    from par4_interfaces.msg import LegEdge, LegEdges

    msg = LegEdges()
    _stamp(msg.header, ns)
    for k, p in enumerate(lines):
        msg.edges.append(LegEdge(leg=k // 2 + 1, edge=k % 2 + 1, normal_pixel=[float(v) for v in p],
                                 normal_camera=[0.0, 0.0, 1.0], residual=0.1, num_samples=30, valid=True))
    return msg


def frame(k: int, rate: float, t0_ns: int) -> Iterator[tuple[str, Any]]:
    """The messages of frame ``k`` (key of :data:`TOPICS`, message), in lockstep order."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray

    from par4_interfaces.msg import ServoStatus

    t = k / rate
    ns = t0_ns + int(round(t * 1e9))
    s = math.exp(-GAIN * t)
    qdot = [0.3 * s * c for c in (1.0, -0.5, 0.8, -0.2)]

    js = JointState(name=["q1", "q2", "q3", "q4"], position=[0.1 * (1 - s)] * 4, velocity=qdot)
    _stamp(js.header, ns)
    js.header.frame_id = ""
    yield "joints", js

    lines = edges_at(s)
    img = Image(height=HEIGHT, width=WIDTH, encoding="mono8", step=WIDTH, data=render(lines).tobytes())
    _stamp(img.header, ns)
    yield "image", img

    yield "edges", _edges_msg(lines, ns)

    st = ServoStatus(state=ServoStatus.STATE_SERVOING if s > 1e-3 else ServoStatus.STATE_CONVERGED,
                     feature_space="pixel", gain=GAIN, condition_number=12.0, compute_time=1e-4)
    _stamp(st.header, ns)
    e0 = 0.5
    st.error_norm = e0 * s
    st.edge_error_sq = [(e0 * s) ** 2 / 8.0] * 8
    st.edge_used = [True] * 8
    st.joint_velocities = qdot
    yield "status", st
    yield "commands", Float64MultiArray(data=qdot)

    pose = PoseStamped()
    _stamp(pose.header, ns)
    pose.header.frame_id = names.BASE_FRAME
    x, y, z, th = (g + s * (a - g) for a, g in zip(START, GOAL, strict=True))
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
    half = math.radians(th) / 2
    pose.pose.orientation.z, pose.pose.orientation.w = math.sin(half), math.cos(half)
    yield "pose", pose


def desired_edges_msg() -> Any:
    """s* computed from the goal pose (stamp 0: it belongs to no camera image)."""
    return _edges_msg(edges_at(0.0), 0)


def write_bag(path: str | Path, frames: int = 60, rate: float = 50.0, t0_ns: int = 1_700_000_000_000_000_000,
              old_layout: bool = False, recorder_behind: float = 0.0) -> Path:
    """The run written directly into a bag (publish and log time = stamp + 1 ms per message in the frame).

    ``old_layout``: LegEdges and ServoStatus with the schema and CDR of the interfaces before
    ``LegEdge.status`` and ``ServoStatus.reasons`` (:mod:`par4_bag.old_layout`), as a bag recorded
    then holds them. ``recorder_behind`` [s] > 0: log times as a recorder that far behind gives
    them, each frame's messages taken together with the next four frames', that long after the
    last of them was published (the publish times stay the true ones)."""
    from rclpy.serialization import serialize_message

    from par4_bag.mcap_writer import BagWriter
    from par4_bag.msgdefs import MessageDefinition, definition

    encode: dict[str, Any] = {}
    w = BagWriter(path, custom_data={"goal": " ".join(str(v) for v in GOAL)})
    for name, type_name in TOPICS.values():
        schema = definition(type_name)
        encode[name] = serialize_message
        if old_layout:
            from par4_bag import old_layout as old

            if type_name in old.TYPES:
                schema = MessageDefinition(type_name, "ros2msg", old.old_definition(type_name))
                encode[name] = old.old_cdr
        w.add_topic(name, schema, [{"history": "keep_last", "depth": 10, "reliability": "reliable",
                                    "durability": "volatile"}])
    desired = TOPICS["desired_edges"][0]
    w.write(desired, encode[desired](desired_edges_msg()), t0_ns)
    for k in range(frames):
        ns = t0_ns + int(round(k / rate * 1e9))
        batch_end = t0_ns + int(round((k // 5 * 5 + 5) / rate * 1e9))  # the frame that ends its batch of 5
        for i, (key, msg) in enumerate(frame(k, rate, t0_ns)):
            pub = ns + (i + 1) * 1_000_000
            log = batch_end + int(recorder_behind * 1e9) + i if recorder_behind > 0 else pub
            w.write(TOPICS[key][0], encode[TOPICS[key][0]](msg), log, publish_time=pub)
    w.close()
    return Path(path)


def main(argv: list[str] | None = None) -> int:
    """Publish the run in real time (a test publisher process)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--wait", type=float, default=15.0, help="longest wait for the subscribers [s]")
    parser.add_argument("--wait-for", default=",".join(TOPICS), help="topics (keys of TOPICS) to wait for")
    args = parser.parse_args(argv)
    wait_for = [k for k in args.wait_for.split(",") if k]

    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile

    from par4_bag.decode import message_class

    rclpy.init(args=[])
    node = rclpy.create_node("par4_synthetic_run")
    pubs = {}
    for key, (name, type_name) in TOPICS.items():
        qos = QoSProfile(depth=100)
        if key == "desired_edges":
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        pubs[key] = node.create_publisher(message_class(type_name), name, qos)
    deadline = time.monotonic() + args.wait
    while wait_for and time.monotonic() < deadline and min(pubs[k].get_subscription_count() for k in wait_for) < 1:
        time.sleep(0.05)
    missing = [TOPICS[k][0] for k in wait_for if pubs[k].get_subscription_count() < 1]
    if missing:
        print(f"no subscriber on {missing} after {args.wait} s", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 1
    time.sleep(0.3)
    t0_ns = time.time_ns()
    pubs["desired_edges"].publish(desired_edges_msg())
    start = time.monotonic()
    for k in range(args.frames):
        for key, msg in frame(k, args.rate, t0_ns):
            pubs[key].publish(msg)
        delay = start + (k + 1) / args.rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.5)
    print(f"published {args.frames} frames", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
