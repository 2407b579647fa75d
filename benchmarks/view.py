"""Where the live view's CPU goes per camera image, offline (no loop, no realtime timing).

    .venv/bin/python benchmarks/view.py [--seconds 6] [--rates 100 250] [--skip-nodes]

(a) Stages, in this process, 640 x 480 mono8 images as the sim publishes them (CDR bytes), CPU
    time per image (``time.thread_time`` of the thread doing the stage, or a process's user +
    system time):
    - ROS take: a publisher process sends the CDR images at the rate; this process takes them raw
      (best effort, queue 2, the view node's subscription) with the direct spinner;
    - CDR -> CdrImage (``decode_image``, the check of an image forwarded as its CDR); the
      conversion through the SDK's message objects (``RawImage(data=tobytes())`` + protobuf
      encoding, for reference); ``scaled_image_cdr`` (1/2 per side);
    - the SDK's log call with a client subscribed, and the SDK's server threads (this process's
      CPU minus the logging thread's) sending to a client in another process; that client's CPU
      (``--client``: ``socket``, :mod:`par4_bringup.view_socket_client`, or ``websockets``,
      :mod:`par4_bringup.view_client`).
    - ``Channel.log`` of a 1 KB and a 307 KB message, one call every 10 ms and in a burst: what a
      message costs in the wake-ups of the SDK's server thread.
(b) Processes: a publisher sends images, leg_edges and servo/status at the rate to a
    ``view_node`` (its default policy, and one image in 2, and 1/2 size), a client subscribed to
    every channel, and (``--recorder``) a ``recorder_node`` beside them: CPU of each process in %
    of one core, what the view says it received / sent / lost (``/par4/view``), what the client
    got, what the recorder missed.

Prints Markdown tables and writes benchmarks/results/view.json (with the CPU, clock and load).

One file of about 500 lines on purpose: (a) and (b) share the publisher process, the CDR frames
and the client, and both tables go into the one results file docs/results.md quotes.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import struct
import sys
import textwrap
import time
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from par4_bringup.doctor import machine_info
from par4_runtime.image_cdr import STAMP_OFFSET, decode_image, encode_image_prefix
from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "view.json"
W, H = 640, 480

PUBLISHER = textwrap.dedent(
    """
    import json, struct, sys, time
    import numpy as np, rclpy
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import Marker, MarkerArray
    from par4_description import names
    from par4_description.params import load_params
    from par4_description.tf import robot_transforms
    from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus
    from par4_runtime.cdr import tf_message_cdr
    from par4_runtime.image_cdr import STAMP_OFFSET, encode_image_prefix

    rate, seconds, demo, subs = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1", int(sys.argv[4])
    rclpy.init(args=[])
    node = rclpy.create_node("view_bench_publisher")
    qos = QoSProfile(depth=10)
    pubs = {"image": node.create_publisher(Image, names.IMAGE, qos)}
    if demo:
        pubs["edges"] = node.create_publisher(LegEdges, names.LEG_EDGES, qos)
        pubs["status"] = node.create_publisher(ServoStatus, names.SERVO_STATUS, qos)
        pubs["tf"] = node.create_publisher(TFMessage, names.TF, QoSProfile(depth=100))
        pubs["markers"] = node.create_publisher(MarkerArray, names.ROBOT_MARKERS, QoSProfile(depth=2))
    robot = load_params(None).robot
    markers = MarkerArray(markers=[Marker(ns="leg", id=i, type=Marker.CYLINDER if i % 2 else Marker.CUBE)
                                   for i in range(16)])
    rng = np.random.default_rng(0)
    prefix = encode_image_prefix("par4_camera_optical_frame", 480, 640, "mono8", 640)
    frames = [bytearray(prefix + rng.integers(0, 255, 640 * 480, dtype=np.uint8).tobytes()) for _ in range(8)]
    edges = LegEdges(edges=[LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=[0.6, -0.8, 40.0 * i + 10],
                                    valid=True) for i in range(8)])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and pubs["image"].get_subscription_count() < subs:
        time.sleep(0.05)
    time.sleep(1.0)
    sent = {k: 0 for k in pubs}
    n = int(rate * seconds)
    print("START", flush=True)
    t_start = time.monotonic()
    for k in range(n):
        ns = time.time_ns()
        buf = frames[k % len(frames)]
        struct.pack_into("<iI", buf, STAMP_OFFSET, *divmod(ns, 10**9))
        pubs["image"].publish(bytes(buf)); sent["image"] += 1
        if demo:
            edges.header.stamp.sec, edges.header.stamp.nanosec = divmod(ns, 10**9)
            pubs["edges"].publish(edges); sent["edges"] += 1
            st = ServoStatus(state=1, error_norm=1.0 / (k + 1)); st.header = edges.header
            pubs["status"].publish(st); sent["status"] += 1
            pubs["tf"].publish(tf_message_cdr(ns, robot_transforms(robot, np.zeros(4), np.array([0, 0, -0.9, 0.0]))))
            sent["tf"] += 1
            if k % max(1, round(rate / 10)) == 0:  # the sim's marker_rate, 10 Hz
                pubs["markers"].publish(markers); sent["markers"] += 1
        delay = t_start + (k + 1) / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    print("END", flush=True)
    time.sleep(1.5)
    print("RESULT " + json.dumps({"sent": sent, "elapsed": time.monotonic() - t_start}), flush=True)
    node.destroy_node(); rclpy.try_shutdown()
    """
)
CLIENT = textwrap.dedent(
    """
    import json, signal, sys, time
    import numpy as np
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))  # the benchmark's "done": report now
    port, n_channels, seconds, kind = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    if kind == "socket":
        from par4_bringup.view_socket_client import SocketClient as Client
    else:
        from par4_bringup.view_client import Client
    c = Client(port, keep=5)
    c.wait_subscribed(n_channels)
    print("SUBSCRIBED", flush=True)
    cpu0 = time.process_time()
    end = time.monotonic() + seconds
    while time.monotonic() < end and c.thread.is_alive() and not stop:
        time.sleep(0.1)
    cpu = time.process_time() - cpu0
    c.close()
    got = c.messages
    img = "/camera/image"
    lat = (np.asarray(c.arrivals.get(img, []), dtype=np.int64)
           - np.asarray(c.log_times.get(img, []), dtype=np.int64)) / 1e6
    print("RESULT " + json.dumps({
        "client": kind, "counts": {k: len(v) for k, v in c.log_times.items()}, "cpu_s": cpu,
        "image_bytes": len(got[img][-1][1]) if got.get(img) else 0,
        "stamp_to_client_ms": {"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99))}
        if lat.size else None,
        "view_stats": c.view_stats, "error": getattr(c, "error", None)}), flush=True)
    """
)


_RUNS = [0]


def unique(name: str) -> str:
    """A process name of its own (its log file in the work folder is read for its results)."""
    _RUNS[0] += 1
    return f"{name}{_RUNS[0]}"


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds of each thread of ``pid``, summed by thread name (the main thread as 'main')."""
    out: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            text = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = "main" if tid == str(pid) else text.split("(", 1)[1].rsplit(")", 1)[0]
        name = re.sub(r"[-_.#]?\d+$", "", name) or name  # worker-3 -> worker
        f = text.rsplit(")", 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    return out


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _line(text: str, key: str) -> str | None:
    return next((ln.split(" ", 1)[1] for ln in text.splitlines() if ln.startswith(key + " ")), None)


def cdr_frame(rng: np.random.Generator, t_ns: int = 1_700_000_000 * 10**9) -> bytes:
    prefix = bytearray(encode_image_prefix("par4_camera_optical_frame", H, W, "mono8", W))
    struct.pack_into("<iI", prefix, STAMP_OFFSET, *divmod(t_ns, 10**9))
    return bytes(prefix) + rng.integers(0, 255, W * H, dtype=np.uint8).tobytes()


def per_call_us(fn, n: int) -> float:
    fn()
    t0 = time.thread_time_ns()
    for _ in range(n):
        fn()
    return (time.thread_time_ns() - t0) / n / 1e3


def conversion_stages(n: int) -> dict[str, float]:
    """CPU per image [us] of the pure stages (no server, no client)."""
    from foxglove.messages import RawImage, Timestamp

    from par4_bringup.view_cdr import scaled_image_cdr

    data = cdr_frame(np.random.default_rng(0))
    img = decode_image(data)

    def sdk_object() -> bytes:
        m = RawImage(timestamp=Timestamp(img.sec, img.nanosec), frame_id=img.frame_id, width=img.width,
                     height=img.height, encoding=img.encoding, step=img.step, data=img.data.tobytes())
        return m.encode()

    return {
        "decode_image (CDR -> CdrImage)": per_call_us(lambda: decode_image(data), n),
        "former: RawImage(data=tobytes()) + encode": per_call_us(sdk_object, n),
        "scaled_image_cdr, 1/2 per side": per_call_us(lambda: scaled_image_cdr(img, 2), n),
    }


CLIENT_KIND = ["socket"]  # --client


def start_client(work: Path, port: int, n_channels: int, seconds: float, env: dict[str, str]) -> NodeProcess:
    script = work / "client.py"
    script.write_text(CLIENT)
    client = NodeProcess(unique("client"), [sys.executable, str(script), str(port), str(n_channels), str(seconds),
                                            CLIENT_KIND[0]], env=env, log_dir=work).start()
    assert wait_for(lambda: "SUBSCRIBED" in client.log_text() or not client.alive(), 30), client.log_text()
    return client


def server_and_client(work: Path, rate: float, seconds: float, env: dict[str, str]) -> dict[str, Any]:
    """The SDK's log call and server threads in this process, the client in another, ``rate`` images/s."""
    from par4_bringup.foxglove_view import TOPICS, LoopView

    view = LoopView(port=0)
    client = start_client(work, view.port, len(TOPICS), seconds + 2.0, env)
    rng = np.random.default_rng(1)
    frames = [bytearray(cdr_frame(rng)) for _ in range(8)]
    n = int(rate * seconds)
    ccpu0 = cpu_seconds(client.pid)
    t0, p0, log_cpu = time.monotonic(), time.process_time(), 0
    for k in range(n):
        buf = frames[k % 8]
        struct.pack_into("<iI", buf, STAMP_OFFSET, *divmod(time.time_ns(), 10**9))
        c0 = time.thread_time_ns()
        view.image_cdr(bytes(buf))
        log_cpu += time.thread_time_ns() - c0
        delay = t0 + (k + 1) / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.5)
    proc_cpu = time.process_time() - p0
    small = small_messages(view)
    ccpu = cpu_seconds(client.pid) - ccpu0
    client.send(signal.SIGINT)
    assert wait_for(lambda: "RESULT" in client.log_text() or not client.alive(), seconds + 30), client.log_text()
    view.stop()
    got = json.loads(_line(client.log_text(), "RESULT") or "{}")
    client.stop()
    received = got.get("counts", {}).get(TOPICS["image"], 0)
    loop_cpu = log_cpu / 1e9
    return {"rate_hz": rate, "images": n, "received": received,
            "view image_cdr (check + log) [us]": log_cpu / n / 1e3,
            "SDK server threads [us]": max(proc_cpu - loop_cpu, 0.0) / n * 1e6,
            "client process [us per image received]": ccpu / max(received, 1) * 1e6,
            "stamp_to_client_ms": got.get("stamp_to_client_ms"), "small_messages_us": small}


def log_probe(work: Path, env: dict[str, str], n: int = 300) -> dict[str, dict[str, float]]:
    """CPU per ``Channel.log`` call [us] (the calling thread's, and this process's: the SDK's server
    threads too) of a 1 KB and a 307 KB message with a client subscribed, one call every 10 ms (the
    server asleep between them) and in a burst: what a message costs in wake-ups."""
    from par4_bringup.foxglove_view import TOPICS, LoopView

    view = LoopView(port=0)
    client = start_client(work, view.port, len(TOPICS), 600.0, env)
    out = {}
    try:
        for size in (1000, W * H):
            data = [bytes(np.random.default_rng(k).integers(0, 255, size, dtype=np.uint8)) for k in range(8)]
            for pace in (0.01, 0.0):
                log = 0
                p0 = time.process_time()
                for k in range(n):
                    c0 = time.thread_time_ns()
                    view.image_ch.log(data[k % 8], log_time=k + 1)
                    log += time.thread_time_ns() - c0
                    if pace:
                        time.sleep(pace)
                time.sleep(0.3)
                out[f"{size} B, {'every 10 ms' if pace else 'burst'}"] = {
                    "log call": log / n / 1e3, "process": (time.process_time() - p0) / n * 1e6}
    finally:
        client.send(signal.SIGINT)
        wait_for(lambda: not client.alive(), 20)
        client.stop()
        view.stop()
    return out


def small_messages(view: Any, n: int = 200) -> dict[str, float]:
    """CPU per message [us] of the small inputs (client subscribed): rclpy's deserialisation, the
    view's conversion and log call."""
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import Marker, MarkerArray

    from par4_description.params import load_params
    from par4_description.tf import robot_transforms
    from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus
    from par4_runtime.cdr import tf_message_cdr

    p = load_params(None)
    tf = tf_message_cdr(1_700_000_000 * 10**9, robot_transforms(p.robot, np.zeros(4), np.array([0, 0, -0.9, 0.0])))
    edges = LegEdges(edges=[LegEdge(leg=i // 2 + 1, edge=i % 2 + 1, normal_pixel=[0.6, -0.8, 40.0 * i + 10],
                                    valid=True) for i in range(8)])
    status = ServoStatus(state=1, error_norm=0.5, joint_velocities=[0.1] * 4, twist=[0.0] * 4)
    markers = MarkerArray(markers=[Marker(ns="leg", id=i, type=Marker.CYLINDER if i % 2 else Marker.CUBE)
                                   for i in range(16)])
    view.edges(edges, desired=True)  # as in a run: the desired edges drawn with the detected ones
    cases = {"tf (5 transforms), forwarded CDR": (TFMessage, tf, view.tf_cdr), "leg_edges -> annotations": (
        LegEdges, serialize_message(edges), view.edges_cdr), "servo/status -> JSON": (
        ServoStatus, serialize_message(status), view.status_cdr), "robot_markers (16), forwarded CDR": (
        MarkerArray, serialize_message(markers), view.markers_cdr)}
    out = {}
    for name, (cls, data, fn) in cases.items():
        if cls in (LegEdges, ServoStatus):  # what reading them as rclpy objects would cost instead
            out[f"{name}: rclpy deserialise (not used)"] = per_call_us(
                lambda cls=cls, data=data: deserialize_message(data, cls), n)
        out[f"{name}: view from CDR + log"] = per_call_us(lambda fn=fn, data=data: fn(data), n)
    return out


def ros_take(work: Path, rate: float, seconds: float, env: dict[str, str]) -> dict[str, Any]:
    """CPU of taking the CDR images (best effort, depth 2, raw) with the direct spinner, per image."""
    import threading

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from par4_description import names
    from par4_runtime.ros_spin import DirectSpinner

    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})
    script = work / "publisher.py"
    script.write_text(PUBLISHER)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("view_bench_take", context=context)
    n = [0]
    node.create_subscription(Image, names.IMAGE, lambda _m: n.__setitem__(0, n[0] + 1),
                             QoSProfile(depth=2, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    spinner = DirectSpinner(node)
    cpu = [0]
    done = threading.Event()

    def spin() -> None:
        c0 = time.thread_time_ns()
        while not done.is_set():
            spinner.spin_once(0.05)
        cpu[0] = time.thread_time_ns() - c0

    pub = NodeProcess(unique("pub"), [sys.executable, str(script), str(rate), str(seconds), "0", "1"], env=env,
                      log_dir=work).start()
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: "START" in pub.log_text() or not pub.alive(), 60), pub.log_text()
        n0 = n[0]
        assert wait_for(lambda: "RESULT" in pub.log_text() or not pub.alive(), seconds * 4 + 30), pub.log_text()
    finally:
        done.set()
        thread.join(timeout=5)
        pub.stop()
        spinner.destroy()
        rclpy.shutdown(context=context)
    sent = json.loads(_line(pub.log_text(), "RESULT") or "{}").get("sent", {}).get("image", 0)
    return {"rate_hz": rate, "sent": sent, "taken": n[0] - n0,
            "ROS take (spin + take, raw) [us]": cpu[0] / max(n[0], 1) / 1e3}


def node_case(work: Path, rate: float, seconds: float, env: dict[str, str], params: dict[str, Any],
              recorder: bool, view: bool = True, view_exe: str = "") -> dict[str, Any]:
    """Publisher -> view_node (+ client) [+ recorder_node]: CPU per process, counts."""
    from par4_bringup.foxglove_view import TOPICS

    name = "_".join(f"{k}{v}" for k, v in params.items()) or "default"
    bag = work / unique(f"bag_{name}_{rate:g}_")
    procs: dict[str, NodeProcess] = {}
    try:
        if view:
            procs["view"] = NodeProcess(unique(f"view_{name}"), [view_exe or find_executable("view_node"),
                                                         *ros_args({"port": 0, **params})], env=env,
                                        log_dir=work).start()
            assert wait_for(lambda: "ws://" in procs["view"].log_text() or not procs["view"].alive(), 30)
            port = int(next(ln for ln in procs["view"].log_text().splitlines() if "ws://" in ln)
                       .rsplit(":", 1)[1])
            # another view_node (--view-exe) may not serve /par4/view
            # the client stays until the run is over (SIGINT below), however long the others take to start
            procs["client"] = start_client(work, port, len(TOPICS) - int(bool(view_exe)), 600.0, env)
        if recorder:
            from par4_bag.recorder_params import par4_topics
            from par4_bringup.node_config import load_node_parameters

            rec = {**load_node_parameters("realtime")["recorder"], "output_dir": str(bag), "topics": par4_topics(),
                   "stats_period": 0.0}  # as par4 demo runs it
            procs["recorder"] = NodeProcess(unique(f"rec_{name}"), [find_executable("recorder_node"), *ros_args(rec)],
                                            env=env, log_dir=work).start()
            assert wait_for(lambda: "subscribed to" in procs["recorder"].log_text(), 30), procs["recorder"].log_text()
        script = work / "publisher.py"
        script.write_text(PUBLISHER)
        subs = int(view) + int(recorder)
        pub = procs["pub"] = NodeProcess(unique("pub"), [sys.executable, str(script), str(rate), str(seconds), "1",
                                                 str(subs)], env=env, log_dir=work).start()
        assert wait_for(lambda: "START" in pub.log_text() or not pub.alive(), 60), pub.log_text()
        watch = [k for k in ("view", "client", "recorder") if k in procs]
        cpu0, w0 = {k: cpu_seconds(procs[k].pid) for k in watch}, time.monotonic()
        threads0 = thread_cpu(procs["view"].pid) if view else {}
        assert wait_for(lambda: "END" in pub.log_text() or not pub.alive(), seconds * 4 + 30), pub.log_text()
        time.sleep(0.5)
        window = time.monotonic() - w0
        threads = {k: 1e3 * (v - threads0.get(k, 0.0)) / (rate * seconds)
                   for k, v in (thread_cpu(procs["view"].pid) if view else {}).items()}
        cpu_s = {k: cpu_seconds(procs[k].pid) - cpu0[k] for k in watch}
        cpu = {k: 100.0 * v / window for k, v in cpu_s.items()}
        assert wait_for(lambda: "RESULT" in pub.log_text() or not pub.alive(), 20), pub.log_text()
        if "client" in procs:
            procs["client"].send(signal.SIGINT)
            assert wait_for(lambda: "RESULT" in procs["client"].log_text() or not procs["client"].alive(), 30)
        for k in ("recorder", "view"):
            if k in procs:
                procs[k].send(signal.SIGINT)
                wait_for(lambda k=k: not procs[k].alive(), 20)
    finally:
        for p in procs.values():
            p.stop()
    out: dict[str, Any] = {"rate_hz": rate, "params": params, "recorder": recorder, "view": view, "view_exe": view_exe,
                           "cpu_percent_of_a_core": cpu, "cpu_ms_per_frame": {
                               k: 1e3 * v / (rate * seconds) for k, v in cpu_s.items()},
                           "view_threads_ms_per_frame": {k: v for k, v in threads.items() if v > 0},
                           "sent": json.loads(_line(pub.log_text(), "RESULT") or "{}").get("sent")}
    if "client" in procs:
        out["client"] = json.loads(_line(procs["client"].log_text(), "RESULT") or "{}")
        out["view_log"] = next((ln for ln in procs["view"].log_text().splitlines() if "view: image" in ln), None)
    if recorder:
        from par4_bag.reader import open_bag

        b = open_bag(bag)
        counts = json.loads(b.custom_data.get("par4_recorder_counts", "{}"))
        out["recorder_missed"] = sum(c["seq_gaps"] + c["overflow"] for c in counts.values())
        out["recorded"] = {t: b.topics[t].count for t in b.topics}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 250.0])
    ap.add_argument("--calls", type=int, default=300, help="calls per pure stage")
    ap.add_argument("--skip-stages", action="store_true")
    ap.add_argument("--skip-nodes", action="store_true")
    ap.add_argument("--recorder", action="store_true", help="(b) with a recorder_node beside, and without the view")
    ap.add_argument("--policies", nargs="*", default=["", "image_every=2", "image_scale=2"],
                    help="view_node parameters of the (b) cases, 'k=v,k=v' ('' = defaults)")
    ap.add_argument("--view-exe", default="", help="(b) this view_node executable instead (e.g. another "
                    "checkout's, to compare)")
    ap.add_argument("--client", choices=("socket", "websockets"), default="socket",
                    help="the client process: the lean socket client or the websockets one")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("PAR4_TEST_DOMAIN_ID", 0)) or 23)
    ap.add_argument("--output", default=str(RESULTS))
    a = ap.parse_args(argv)
    env = ros_env(domain_id=a.domain)
    CLIENT_KIND[0] = a.client
    m = machine_info()
    print(f"view benchmark: {m['cpu_model']} ({m['cpu_mhz']} MHz, {m['cores']} cores), load {m['load_average']}",
          flush=True)
    doc: dict[str, Any] = {"benchmark": "view", "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                           "machine": m, "client": a.client}
    with TemporaryDirectory(prefix="par4_bench_view_") as tmp:
        work = Path(tmp)
        if not a.skip_stages:
            doc["conversion_us"] = conversion_stages(a.calls)
            doc["log_probe_us"] = log_probe(work, env)
            doc["ros_take"] = [ros_take(work, r, a.seconds, env) for r in a.rates]
            doc["server_client"] = [server_and_client(work, r, a.seconds, env) for r in a.rates]
        if not a.skip_nodes:
            cases = []
            for r in a.rates:
                for pol in a.policies:
                    params = {k: int(v) for k, v in (kv.split("=") for kv in pol.split(",") if kv)}
                    cases.append(node_case(work, r, a.seconds, env, params, a.recorder, view_exe=a.view_exe))
                    print(f"  node case {r:g} Hz {params}: {cases[-1]['cpu_percent_of_a_core']}", flush=True)
                if a.recorder:
                    cases.append(node_case(work, r, a.seconds, env, {}, True, view=False))
            doc["nodes"] = cases
    doc["load_after"] = list(os.getloadavg())
    print(markdown(doc))
    Path(a.output).write_text(json.dumps(doc, indent=2))
    return 0


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def markdown(doc: dict[str, Any]) -> str:
    out = []
    if "conversion_us" in doc:
        out += ["| stage (one 640x480 mono8 image) | CPU per image [us] |", "|---|---:|"]
        out += [f"| {k} | {v:.0f} |" for k, v in doc["conversion_us"].items()]
        for r in doc["ros_take"]:
            out.append(f"| ROS take at {r['rate_hz']:g} Hz (best effort, queue 2, raw; {r['taken']} of "
                       f"{r['sent']} taken) | {r['ROS take (spin + take, raw) [us]']:.0f} |")
        for r in doc["server_client"]:
            for k in ("view image_cdr (check + log) [us]", "SDK server threads [us]",
                      "client process [us per image received]"):
                out.append(f"| {k.rsplit(' [', 1)[0]} at {r['rate_hz']:g} Hz ({r['received']} of {r['images']} "
                           f"received) | {r[k]:.0f} |")
        out += [f"| {k} | {v:.0f} |" for k, v in doc["server_client"][0]["small_messages_us"].items()]
        out.append("")
    if "log_probe_us" in doc:
        out += ["| Channel.log with a client, per call | log call [us] | process [us] |", "|---|---:|---:|"]
        out += [f"| {k} | {v['log call']:.0f} | {v['process']:.0f} |" for k, v in doc["log_probe_us"].items()]
        out.append("")
    if "nodes" in doc:
        out += ["| rate [Hz] | view params | recorder | CPU view / client / recorder [% of a core] | "
                "view CPU per frame [ms] | images sent by the view / received by the client | states received | "
                "recorder missed |",
                "|---|---|---|---|---|---|---|---|"]
        for c in doc["nodes"]:
            cpu = c["cpu_percent_of_a_core"]
            cl = c.get("client", {})
            m = re.search(r"view: image (\d+) received, (\d+) sent", c.get("view_log") or "")
            vs = {"sent": m.group(2)} if m else {}  # the view's count at exit
            counts = cl.get("counts", {})
            other = f" ({c['view_exe']})" if c.get("view_exe") and c["view"] else ""
            out.append(f"| {c['rate_hz']:g} | {c['params'] or 'defaults'}{other} | {'yes' if c['recorder'] else 'no'} "
                       f"{'' if c['view'] else '(no view)'} | "
                       + " / ".join(f"{cpu[k]:.0f}" if k in cpu else "-" for k in ("view", "client", "recorder"))
                       + f" | {_fmt(c.get('cpu_ms_per_frame', {}).get('view'))}"
                       + f" | {vs.get('sent', '-')} / {counts.get('/camera/image', '-')} "
                       f"of {(c['sent'] or {}).get('image')}"
                       f" | {counts.get('/par4/servo', '-')} | {c.get('recorder_missed', '-')} |")
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
