"""Recorder throughput and replay jitter on this machine.

For each case a publisher process sends 640x480 mono8 images (a textured scene with camera-like
noise, so chunks do not compress to nothing) for a few seconds, optionally with the demo's other
streams (joint_states at 500 Hz, leg_edges, servo/status and servo/commands at the image rate), to
a ``recorder_node`` process. Measured: messages sent and recorded (lost = sent - recorded), the
recorder's drop counters, throughput (MB/s and messages/s of recorded data), the recorder's CPU
(user + system time over the publishing window, in % of one core) and the bag size. Then the
250 Hz bag is replayed (``par4 replay``, one subscriber) and the publish-time jitter reported.

    .venv/bin/python benchmarks/recorder.py [--seconds 4] [--domain 21]

Prints a Markdown table and writes benchmarks/results/recorder.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import sys
import textwrap
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from par4_bag.reader import open_bag
from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env

ROOT = Path(__file__).resolve().parent
PUBLISHER = textwrap.dedent(
    """
    import struct, sys, time
    import numpy as np, rclpy
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray
    from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus

    rate, seconds, demo = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1"
    rclpy.init(args=[])
    node = rclpy.create_node("bench_publisher")
    qos = QoSProfile(depth=10)
    pubs = {"img": node.create_publisher(Image, "camera/image_raw", qos)}
    if demo:
        pubs["js"] = node.create_publisher(JointState, "joint_states", qos)
        pubs["edges"] = node.create_publisher(LegEdges, "leg_edges", qos)
        pubs["status"] = node.create_publisher(ServoStatus, "servo/status", qos)
        pubs["cmd"] = node.create_publisher(Float64MultiArray, "servo/commands", qos)
    rng = np.random.default_rng(0)
    v, u = np.mgrid[0:480, 0:640]
    scene = (60 + 40 * np.sin(u / 37.0) + 30 * np.cos(v / 23.0)).astype(np.int16)
    for k in range(8):  # leg-like bright bands
        scene[np.abs((u - 80 * k - 20) - 0.3 * (v - 240)) < 6] = 200
    frames = []
    for i in range(16):  # a few noisy frames, reused (noise sigma 3 grey levels)
        f = np.clip(scene + rng.normal(0, 3, scene.shape), 0, 255).astype(np.uint8)
        img = Image(height=480, width=640, encoding="mono8", step=640, data=f.tobytes())
        frames.append(bytearray(serialize_message(img)))
    def templ(msg):
        return bytearray(serialize_message(msg))
    js = templ(JointState(name=["q1", "q2", "q3", "q4"], position=[0.1] * 4, velocity=[0.0] * 4))
    edges_msg = LegEdges(); edges_msg.edges = [LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, valid=True) for i in range(8)]
    edges = templ(edges_msg)
    status = templ(ServoStatus(state=1, feature_space="camera"))
    cmd = bytes(serialize_message(Float64MultiArray(data=[0.0] * 4)))
    def stamped(buf, ns):
        struct.pack_into("<iI", buf, 4, ns // 1_000_000_000, ns % 1_000_000_000)
        return bytes(buf)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and min(p.get_subscription_count() for p in pubs.values()) < 1:
        time.sleep(0.05)
    time.sleep(0.5)
    sent = {k: 0 for k in pubs}
    n = int(rate * seconds)
    t_start = time.monotonic()
    print("START", time.time_ns(), flush=True)
    for k in range(n):
        ns = time.time_ns()
        if demo:
            pubs["js"].publish(stamped(js, ns)); sent["js"] += 1
        pubs["img"].publish(stamped(frames[k % len(frames)], ns)); sent["img"] += 1
        if demo:
            pubs["edges"].publish(stamped(edges, ns)); sent["edges"] += 1
            pubs["status"].publish(stamped(status, ns)); sent["status"] += 1
            pubs["cmd"].publish(cmd); sent["cmd"] += 1
            pubs["js"].publish(stamped(js, ns + int(5e8 / rate))); sent["js"] += 1  # 2 joint states a frame
        delay = t_start + (k + 1) / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - t_start
    print("END", time.time_ns(), flush=True)
    time.sleep(1.0)
    import json
    print("RESULT " + json.dumps({"sent": sent, "elapsed": elapsed}), flush=True)
    node.destroy_node(); rclpy.try_shutdown()
    """
)
SUBSCRIBER = textwrap.dedent(
    """
    import sys, time, rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Image
    rclpy.init(args=[])
    node = rclpy.create_node("bench_subscriber")
    n = [0]
    node.create_subscription(Image, "camera/image_raw", lambda m: n.__setitem__(0, n[0] + 1), QoSProfile(depth=100),
                             raw=True)
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    print("RECEIVED", n[0], flush=True)
    node.destroy_node(); rclpy.try_shutdown()
    """
)
TOPIC_OF = {"img": "/camera/image_raw", "js": "/joint_states", "edges": "/leg_edges", "status": "/servo/status",
            "cmd": "/servo/commands"}


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _line(text: str, key: str) -> str | None:
    return next((ln.split(" ", 1)[1] for ln in text.splitlines() if ln.startswith(key + " ")), None)


def record_case(work: Path, name: str, rate: float, seconds: float, demo: bool, env: dict[str, str]) -> dict:
    bag = work / name
    rec = NodeProcess(f"rec_{name}", [find_executable("recorder_node"), *ros_args({
        "output_dir": str(bag), "exclude_regex": "^/(rosout|parameter_events)$", "stats_period": 0.0})],
        env=env, log_dir=work).start()
    script = work / "publisher.py"
    script.write_text(PUBLISHER)
    pub = NodeProcess(f"pub_{name}", [sys.executable, str(script), str(rate), str(seconds), "1" if demo else "0"],
                      env=env, log_dir=work).start()
    try:
        assert wait_for(lambda: "START" in pub.log_text() or not pub.alive(), 40), pub.log_text()
        cpu0, wall0 = cpu_seconds(rec.pid), time.monotonic()
        assert wait_for(lambda: "END" in pub.log_text() or not pub.alive(), seconds * 4 + 20), pub.log_text()
        time.sleep(0.3)  # the last messages in flight
        cpu1, wall1 = cpu_seconds(rec.pid), time.monotonic()
        assert wait_for(lambda: "RESULT" in pub.log_text() or not pub.alive(), 10), pub.log_text()
        rec.send(signal.SIGINT)
        assert wait_for(lambda: not rec.alive(), 30), rec.log_text()
    finally:
        pub.stop()
        rec.stop()
    result = json.loads(_line(pub.log_text(), "RESULT") or "{}")
    b = open_bag(bag)
    recorded = {k: b.topics[t].count if t in b.topics else 0 for k, t in TOPIC_OF.items() if k in result["sent"]}
    counts = json.loads(b.custom_data.get("par4_recorder_counts", "{}"))
    drops = sum(c["seq_gaps"] + c["overflow"] for c in counts.values())
    data_bytes = sum(c["bytes"] for c in counts.values())
    n_msgs = sum(recorded.values())
    span = b.duration_ns / 1e9 or 1.0
    return {
        "case": name,
        "image_rate_hz": rate,
        "demo_topics": demo,
        "seconds": seconds,
        "publisher_elapsed_s": result["elapsed"],
        "sent": result["sent"],
        "recorded": recorded,
        "lost": sum(result["sent"].values()) - n_msgs,
        "drops_seen_by_recorder": drops,
        "throughput_MB_s": data_bytes / 1e6 / span,
        "messages_per_s": n_msgs / span,
        "recorder_cpu_percent": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "bag_MB": b.size_bytes / 1e6,
        "compression_ratio": data_bytes / max(1, b.size_bytes),
        "bag": bag,
    }


def replay_jitter(work: Path, bag: Path, seconds: float, env: dict[str, str]) -> dict:
    script = work / "subscriber.py"
    script.write_text(SUBSCRIBER)
    sub = NodeProcess("sub", [sys.executable, str(script), str(seconds + 12)], env=env, log_dir=work).start()
    stats = work / "replay.json"
    player = NodeProcess("replay", [sys.executable, "-m", "par4_bringup.cli", "replay", str(bag), "--no-keys",
                                    "--topics", "/camera/image_raw", "--delay", "0.2", "--wait-subscribers", "15",
                                    "--stats-json", str(stats)], env=env, log_dir=work).start()
    try:
        assert wait_for(lambda: not player.alive(), seconds + 40), player.log_text()
        assert wait_for(lambda: "RECEIVED" in sub.log_text() or not sub.alive(), seconds + 20)
    finally:
        player.stop()
        sub.stop()
    doc = json.loads(stats.read_text())
    received = int(_line(sub.log_text(), "RECEIVED") or 0)
    return {"published": sum(doc["published"].values()), "received_by_subscriber": received, **doc["jitter"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="publishing time of each case [s]")
    parser.add_argument("--domain", type=int, default=int(os.environ.get("PAR4_TEST_DOMAIN_ID", 0)) or 21)
    args = parser.parse_args()
    env = ros_env(domain_id=args.domain)
    cases = [("img250", 250.0, False), ("demo250", 250.0, True), ("img500", 500.0, False)]
    rows = []
    with TemporaryDirectory(prefix="par4_bench_rec_") as tmp:
        work = Path(tmp)
        for name, rate, demo in cases:
            rows.append(record_case(work, name, rate, args.seconds, demo, env))
            print(f"[bench] {name}: lost {rows[-1]['lost']}", file=sys.stderr)
        jitter = replay_jitter(work, rows[0]["bag"], args.seconds, env)
    for r in rows:
        r.pop("bag")
    print("| case | image rate [Hz] | other demo topics | sent | recorded | lost | drops seen | MB/s | msg/s | "
          "recorder CPU [% of a core] | bag [MB] | compression |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['case']} | {r['image_rate_hz']:.0f} | {'yes' if r['demo_topics'] else 'no'} | "
              f"{sum(r['sent'].values())} | {sum(r['recorded'].values())} | {r['lost']} | "
              f"{r['drops_seen_by_recorder']} | {r['throughput_MB_s']:.1f} | {r['messages_per_s']:.0f} | "
              f"{r['recorder_cpu_percent']:.0f} | {r['bag_MB']:.1f} | {r['compression_ratio']:.2f} |")
    print()
    print("| replay (250 Hz images) | published | received | jitter mean [ms] | p50 [ms] | p99 [ms] | max [ms] |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    print(f"| par4 replay | {jitter['published']} | {jitter['received_by_subscriber']} | {jitter['mean_ms']:.3f} | "
          f"{jitter['p50_ms']:.3f} | {jitter['p99_ms']:.3f} | {jitter['max_ms']:.3f} |")
    out = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
           "seconds_per_case": args.seconds, "record": rows, "replay_250hz": jitter,
           "note": "2-core machine shared with other developers' work while measured"}
    (ROOT / "results").mkdir(exist_ok=True)
    (ROOT / "results" / "recorder.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
