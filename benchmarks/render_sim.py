"""Renderer speed and accuracy, and the camera rate the simulator node sustains on this machine.

1. Render time per frame (``par4_sim.render.Renderer.render``) along a moving trajectory (a new
   pose every frame, so nothing is reused), for: no degradation, noise, blur, noise + blur,
   distractor, lens distortion (k1 = -0.05, and a strong lens), each harder-image option
   (``par4_sim.image_options.ImageOptions``; motion blur at the path's joint velocities), the cases
   interleaved frame by frame. Wall-clock median / 90th percentile / minimum and median thread CPU time [ms].
   ``--render-only`` runs just this part and part 2 through the two lenses (no node, nothing
   realtime), writes benchmarks/results/render_cases.json and docs/figures/image_options.png (a
   crop of each case's frame, labelled).
2. Silhouette accuracy: for seeded random workspace poses, the line fitted to the 0.5-level
   crossings of each rendered observed edge (``par4_sim.edge_fit``) against model.md's line:
   largest distance over the visible segment [px].
3. The node: ``sim_node`` as a process in realtime mode at camera_rate 100 / 250 / 500 Hz
   (joint states 500 Hz) while this process streams joint-velocity commands (the robot moves, so
   every frame is rendered anew) and counts the images it receives. Rates from the received stamps
   over the last seconds of each run; the node's own count from its exit line; the simulator's CPU
   time (all its threads, /proc) per received frame, which depends less on others' load than rates.
   The probe is light (images taken serialised, rclpy's C++ EventsExecutor; see
   ``par4_sim.testing.Probe``): the two cores are shared by the simulator, the probe and others' work.
4. Lockstep: frames per wall-clock second with an immediate fake servo in this process.
5. Filling ``sensor_msgs/Image.data`` (uint8[]) with a 640x480 frame in rclpy Jazzy: assigning a
   numpy array (the generated setter builds ``array.array('B', value)`` element by element), bytes,
   an ``array.array('B')`` (one memcpy), and what the node does: ``np.copyto`` into a numpy view of the
   message's own buffer. (At publish, rclpy copies the buffer into the C message with one memcpy.)
6. Start-up: a fresh process imports ``par4_sim.render`` and renders one frame; with an empty numba
   cache (``NUMBA_CACHE_DIR`` = a new directory: the kernel is compiled) and again with that cache
   (loaded). Import time and first-render time [ms].

    .venv/bin/python benchmarks/render_sim.py [--seconds 4] [--domain 31] [--frames 400] [--render-only]

Prints a Markdown table and writes benchmarks/results/render_sim.json. The machine is shared:
the load average at the start of each part is recorded with it.

One file of about 450 lines on purpose: the six parts are one function each over the same
parameters, machine record and results file, and docs/results.md cites them by part.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import threading
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from fresh_start import startup_runs

from par4_description import igm, load_params
from par4_description.geometry import random_poses
from par4_runtime.processes import wait_for
from par4_runtime.ros_env import ros_env
from par4_sim.edge_fit import fit_rendered_edges
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer, RenderOptions

ROOT = Path(__file__).resolve().parent
PARAMS = load_params()
LENS_K1 = load_params(overrides={"camera.distortion": [-0.05, 0.0, 0.0, 0.0, 0.0]})
LENS_STRONG = load_params(overrides={"camera.distortion": [-0.3, 0.1, 0.002, -0.001, 0.02]})
EVERY_OPTION = ImageOptions(shading=0.6, light_angle=30.0, background_texture=8.0, background_gradient=40.0,
                            motion_blur_exposure=0.004, lighting_drift_gain=0.3, lighting_drift_offset=10.0,
                            lighting_drift_period=0.5, occluder="disc", occluder_center=(250.0, 150.0))  # fmt: skip
LENSES = {"k1 -0.05": LENS_K1, "k1 -0.3 k2 0.1 p1 0.002 p2 -0.001 k3 0.02": LENS_STRONG}
CASES = {  # name: a fresh renderer
    "clean": lambda: Renderer(PARAMS, RenderOptions()),
    "noise 3": lambda: Renderer(PARAMS, RenderOptions(noise_sigma=3.0)),
    "blur 1 px": lambda: Renderer(PARAMS, RenderOptions(blur_sigma=1.0)),
    "noise 3 + blur 1 px": lambda: Renderer(PARAMS, RenderOptions(noise_sigma=3.0, blur_sigma=1.0)),
    "distractor": lambda: Renderer(PARAMS, RenderOptions(distractor=True)),
    "lens k1 -0.05": lambda: Renderer(LENS_K1),
    "lens k1 -0.3 k2 0.1 p1 p2 k3": lambda: Renderer(LENS_STRONG),
    "shading 0.6, light 30 deg": lambda: Renderer(PARAMS, image=ImageOptions(shading=0.6, light_angle=30.0)),
    "background texture 8 + gradient 40": lambda: Renderer(
        PARAMS, image=ImageOptions(background_texture=8.0, background_gradient=40.0)
    ),
    "motion blur 4 ms, 8 samples": lambda: Renderer(PARAMS, image=ImageOptions(motion_blur_exposure=0.004)),
    "lighting drift 0.3 / 10": lambda: Renderer(
        PARAMS, image=ImageOptions(lighting_drift_gain=0.3, lighting_drift_offset=10.0, lighting_drift_period=0.5)
    ),
    "occluder disc 40 px": lambda: Renderer(PARAMS, image=ImageOptions(occluder="disc", occluder_center=(250, 150))),
    "every image option + noise 2, blur 1": lambda: Renderer(PARAMS, RenderOptions(noise_sigma=2.0, blur_sigma=1.0),
                                                             image=EVERY_OPTION),  # fmt: skip
}
# Joint velocities that move the nacelle up (about D_inv (0, 0, 1, 0) at the start pose) [rad/s per m/s].
UP = np.array([-3.065, -3.065, -2.975, -2.975])


def load() -> float:
    return os.getloadavg()[0]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def trajectory(n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """n poses along a smooth path through the workspace, and their joints."""
    s = np.linspace(0.0, 2.0 * math.pi, n)
    X = np.stack((0.08 * np.sin(s), 0.06 * np.sin(2 * s), -0.85 + 0.05 * np.cos(s), np.radians(15.0) * np.sin(s)), 1)
    return list(X), [igm(PARAMS.robot, x) for x in X]


def bench_render(frames: int) -> dict:
    """The cases interleaved frame by frame (a load spike hits every case alike); wall-clock and
    thread CPU time per frame."""
    Xs, qs = trajectory(frames)
    out = {"load_average": load(), "frames": frames, "cases": {}}
    renderers = {name: make() for name, make in CASES.items()}
    for r in renderers.values():
        r.render(qs[-1], Xs[-1])  # warm up (and keep the first timed frame from hitting the cache)
    wall: dict[str, list[float]] = {name: [] for name in CASES}
    cpu: dict[str, list[float]] = {name: [] for name in CASES}
    for k, (q, X) in enumerate(zip(qs, Xs, strict=True)):
        qdot = (qs[min(k + 1, frames - 1)] - qs[max(k - 1, 0)]) / (0.002 * (min(k + 1, frames - 1) - max(k - 1, 0)))
        for name, r in renderers.items():
            c0, t0 = time.thread_time(), time.perf_counter()
            r.render(q, X, 0.002 * k, qdot=qdot)  # the path at 2 ms a frame
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.thread_time() - c0)
    for name in CASES:
        ms, cpu_ms = np.array(wall[name]) * 1e3, np.array(cpu[name]) * 1e3
        out["cases"][name] = {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
                              "min_ms": float(ms.min()), "cpu_median_ms": float(np.median(cpu_ms))}  # fmt: skip
    return out


def bench_accuracy(n: int, params=PARAMS) -> dict:
    r = Renderer(params)
    errors, angles, fitted, visible = [], [], 0, 0
    for X in [PARAMS.start_pose, *random_poses(PARAMS, n, np.random.default_rng(11))]:
        X = np.asarray(X, dtype=float)
        res = r.render(igm(params.robot, X), X)
        fit = fit_rendered_edges(res.image, res, r)
        ok = ~np.isnan(fit.error_px)
        visible += int(res.visible.sum())
        fitted += int(ok.sum())
        errors += fit.error_px[ok].tolist()
        angles += fit.normal_angle_deg[ok].tolist()
    e = np.array(errors)
    return {"poses": n + 1, "visible_edges": visible, "fitted_edges": fitted, "max_px": float(e.max()),
            "p99_px": float(np.percentile(e, 99)), "median_px": float(np.median(e)),
            "max_angle_deg": float(np.max(angles))}  # fmt: skip


_STARTUP = """
import json, time
t0 = time.perf_counter()
from par4_sim.render import Renderer
t1 = time.perf_counter()
from par4_description import igm, load_params
p = load_params()
r = Renderer(p)
t2 = time.perf_counter()
r.render(igm(p.robot, p.start_pose), p.start_pose)
t3 = time.perf_counter()
print(json.dumps({"import_ms": 1e3 * (t1 - t0), "first_render_ms": 1e3 * (t3 - t2)}))
"""


def bench_startup() -> dict:
    """Import and first render in fresh processes: numba compiles (empty cache), then loads the cache."""
    return {"load_average": load(), **startup_runs(_STARTUP)}


def bench_image_fill() -> dict:
    import array

    from sensor_msgs.msg import Image

    img = np.random.default_rng(0).integers(0, 256, (480, 640), dtype=np.uint8)
    msg = Image()
    buf = array.array("B", img.tobytes())
    msg.data = buf
    view = np.frombuffer(msg.data, dtype=np.uint8).reshape(img.shape)
    ways = {
        "msg.data = ndarray": (lambda: setattr(msg, "data", img.reshape(-1)), 3),
        "msg.data = bytes (tobytes)": (lambda: setattr(msg, "data", img.tobytes()), 200),
        "msg.data = array.array('B')": (lambda: setattr(msg, "data", buf), 200),
        "np.copyto(view of msg.data, image)": (lambda: np.copyto(view, img), 200),
    }
    out = {"load_average": load(), "cases": {}}
    for name, (fn, n) in ways.items():
        fn()
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        out["cases"][name] = {"median_us": float(np.median(times) * 1e6), "runs": n}
    msg.data = buf
    return out


def bench_node(rate: float, seconds: float, log_dir: Path) -> dict:
    from par4_sim.testing import Probe, start_sim

    probe = Probe(f"bench_probe_{int(rate)}", hash_images=False, light=True)
    start_load = load()
    sim = start_sim(log_dir, f"sim_{int(rate)}", camera_rate=float(rate), joint_state_rate=500.0,
                    velocity_limit=2.0, acceleration_limit=200.0)  # fmt: skip
    stop = threading.Event()

    def commands() -> None:  # the nacelle goes up and down by about 2 cm, 1 Hz
        t0 = time.monotonic()
        while not stop.is_set():
            probe.send_command(0.12 * math.cos(2 * math.pi * (time.monotonic() - t0)) * UP)
            time.sleep(0.01)

    try:
        if not wait_for(lambda: len(probe.snapshot()[0]) > 5 or not sim.alive(), 30.0) or not sim.alive():
            raise RuntimeError(f"sim_node did not start: {sim.log_text()}")
        feeder = threading.Thread(target=commands, daemon=True)
        feeder.start()
        time.sleep(1.0)
        c0, w0 = cpu_seconds(sim.pid), time.monotonic()
        time.sleep(seconds)
        cpu = (cpu_seconds(sim.pid) - c0) / (time.monotonic() - w0)
        images, joints = probe.snapshot()
    finally:
        stop.set()
        sim.stop()
        probe.close()
    t_end = images[-1][0]
    window = [t for t, _ in images if t >= t_end - seconds * 1e9]
    js = [t for t, *_ in joints if t >= t_end - seconds * 1e9]
    received = (len(window) - 1) / ((window[-1] - window[0]) * 1e-9)
    gaps = np.diff(np.array(window)) * 1e-6
    m = re.search(r"published (\d+) frames and (\d+) joint states in ([\d.]+) s", sim.log_text())
    published = float(m.group(1)) / float(m.group(3)) if m else None
    moved = np.ptp(np.array([j[1] for j in joints[-200:]]), axis=0).max() if joints else 0.0
    js_hz = (len(js) - 1) / ((js[-1] - js[0]) * 1e-9) if len(js) > 1 else 0.0
    return {"camera_rate": rate, "received_hz": received, "joint_states_hz": js_hz,
            "published_hz_whole_run": published, "max_gap_ms": float(gaps.max()),
            "p99_gap_ms": float(np.percentile(gaps, 99)), "robot_moved_rad": float(moved),
            "sim_cpu_percent_of_one_core": 100.0 * cpu,
            "sim_cpu_ms_per_frame": 1e3 * cpu / received,
            "load_average": start_load}  # fmt: skip


def bench_lockstep(frames: int, rate: float, log_dir: Path) -> dict:
    from par4_sim.testing import Probe, start_sim

    probe = Probe("bench_lockstep_probe", hash_images=False)
    q_goal = igm(PARAMS.robot, np.array([0.05, -0.05, -0.86, 0.0]))
    latest: dict[int, np.ndarray] = {}
    answered: list[int] = []
    lock = threading.Lock()

    def on_joint(t, msg) -> None:
        with lock:
            latest[t] = np.array(msg.position)
        answer()

    def on_image(t, msg) -> None:
        with lock:
            pending.append(t)
        answer()

    pending: list[int] = []

    def answer() -> None:
        with lock:
            for t in [t for t in pending if t in latest]:
                pending.remove(t)
                answered.append(t)
                probe.send_status(t, np.clip(3.0 * (q_goal - latest[t]), -1.0, 1.0))

    probe.on_joint, probe.on_image = on_joint, on_image
    start_load = load()
    sim = start_sim(log_dir, "sim_lockstep", mode="lockstep", camera_rate=rate, joint_state_rate=500.0)
    try:
        if not wait_for(lambda: len(answered) > 10 or not sim.alive(), 30.0):
            raise RuntimeError(f"lockstep did not start: {sim.log_text()}")
        t0, n0 = time.monotonic(), len(answered)
        wait_for(lambda: len(answered) >= n0 + frames or not sim.alive(), 120.0)
        wall = time.monotonic() - t0
        n = len(answered) - n0
    finally:
        sim.stop()
        probe.close()
    return {"camera_rate": rate, "frames": n, "wall_s": wall, "frames_per_wall_s": n / wall,
            "load_average": start_load}  # fmt: skip


GALLERY = {  # name: (renderer, nacelle speed along x_b [m/s])
    "clean": (lambda: Renderer(PARAMS), 0.0),
    "lens k1 -0.3 k2 0.1 p1 p2 k3": (lambda: Renderer(LENS_STRONG), 0.0),
    "shading 0.6, light 30 deg": (lambda: Renderer(PARAMS, image=ImageOptions(shading=0.6, light_angle=30.0)), 0.0),
    "texture 8 + gradient 40": (
        lambda: Renderer(PARAMS, image=ImageOptions(background_texture=8.0, background_gradient=40.0)), 0.0
    ),
    "motion blur 20 ms, nacelle 0.3 m/s along x": (
        lambda: Renderer(PARAMS, image=ImageOptions(motion_blur_exposure=0.02)), 0.3
    ),
    "lighting drift 0.3 / 10, at its peak": (lambda: Renderer(PARAMS, image=ImageOptions(
        lighting_drift_gain=0.3, lighting_drift_offset=10.0, lighting_drift_period=4.0)), 0.0),
    "occluder disc 40 px": (lambda: Renderer(PARAMS, image=ImageOptions(occluder="disc",
                                                                        occluder_center=(250, 150))), 0.0),
    "all, + noise 2, blur 1 px": (lambda: Renderer(PARAMS, RenderOptions(noise_sigma=2.0, blur_sigma=1.0),
                                                   image=EVERY_OPTION), 0.3),
}  # fmt: skip


def gallery(path: Path) -> None:
    """One frame per :data:`GALLERY` case at t = 1 s (pose X below), half size, labelled, 4 columns."""
    import cv2

    X = np.array([0.05, -0.03, -0.85, math.radians(10.0)])
    q = igm(PARAMS.robot, X)
    tiles = []
    dx = np.array([1e-4, 0.0, 0.0, 0.0])
    along_x = (igm(PARAMS.robot, X + dx) - igm(PARAMS.robot, X - dx)) / 2e-4  # joint velocities per m/s along x_b
    for name, (make, speed) in GALLERY.items():
        img = make().render(q, X, 1.0, qdot=speed * along_x).image
        img = cv2.cvtColor(cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2BGR)
        cv2.rectangle(img, (0, 0), (319, 18), (0, 0, 0), -1)
        cv2.putText(img, name, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    rows = [np.hstack(tiles[k : k + 4]) for k in range(0, len(tiles), 4)]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack(rows), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def cpu_model() -> str:
    """The CPU model name (``lscpu``'s "Model name", from /proc/cpuinfo)."""
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def cpu_mhz() -> float | None:
    """The current clock of CPU 0 [MHz] (/proc/cpuinfo)."""
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("cpu MHz"):
            return float(line.split(":", 1)[1])
    return None


def render_table(results: dict) -> list[str]:
    r, m = results["render"], results["machine"]
    lines = [
        f"## Renderer (640x480, {r['frames']} frames along a moving path, load average {r['load_average']:.2f}, "
        f"{m['cpu_model']} at {m['cpu_mhz']} MHz, {m['cpus']} CPUs)",
        "",
        "| case | median [ms] | p90 [ms] | min [ms] | median thread CPU [ms] |",
        "|---|---|---|---|---|",
    ]
    return lines + [
        f"| {k} | {v['median_ms']:.3f} | {v['p90_ms']:.3f} | {v['min_ms']:.3f} | {v['cpu_median_ms']:.3f} |"
        for k, v in r["cases"].items()
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=4.0, help="measured seconds per node run (default 4)")
    ap.add_argument("--frames", type=int, default=400, help="frames per render case (default 400)")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("PAR4_TEST_DOMAIN_ID", 31)))
    ap.add_argument("--render-only", action="store_true", help="only the render time per case (part 1)")
    args = ap.parse_args()
    os.environ.update(ros_env(domain_id=args.domain))
    results: dict = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "cpu_model": cpu_model(),
                                 "cpu_mhz": cpu_mhz(), "python": platform.python_version()}}  # fmt: skip
    print("rendering...", flush=True)
    results["render"] = bench_render(args.frames)
    if args.render_only:
        gallery(ROOT.parent / "docs" / "figures" / "image_options.png")
        results["accuracy_lens"] = {name: bench_accuracy(40, p) for name, p in LENSES.items()}
        lines = render_table(results) + ["", "Silhouettes through the lens, re-undistorted, vs model.md's lines:", ""]
        lines += [f"- {name}: {a['fitted_edges']} of {a['visible_edges']} visible edges fitted ({a['poses']} poses), "
                  f"max {a['max_px']:.4f} px, p99 {a['p99_px']:.4f} px, median {a['median_px']:.5f} px; normals "
                  f"within {a['max_angle_deg']:.4f} deg" for name, a in results["accuracy_lens"].items()]  # fmt: skip
        print("\n".join(lines))
        out = ROOT / "results" / "render_cases.json"
        out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"\nwrote {out}")
        return
    print("silhouette accuracy...", flush=True)
    results["accuracy"] = bench_accuracy(40)
    print("start-up...", flush=True)
    results["startup"] = bench_startup()
    print("Image.data fill...", flush=True)
    results["image_fill"] = bench_image_fill()
    results["node"] = []
    with TemporaryDirectory() as tmp:
        for rate in (100.0, 250.0, 500.0):
            print(f"sim_node at {rate:g} Hz...", flush=True)
            results["node"].append(bench_node(rate, args.seconds, Path(tmp)))
        print("lockstep...", flush=True)
        results["lockstep"] = bench_lockstep(500, 500.0, Path(tmp))
    sustained = [r["camera_rate"] for r in results["node"] if r["received_hz"] >= 0.95 * r["camera_rate"]]
    results["max_sustained_camera_rate_hz"] = max(sustained) if sustained else None

    a = results["accuracy"]
    lines = render_table(results)
    lines += [
        "",
        f"Silhouette vs model.md line ({a['poses']} poses, {a['fitted_edges']} of {a['visible_edges']} visible "
        f"edges clean enough to fit): max {a['max_px']:.4f} px, p99 {a['p99_px']:.4f} px, median "
        f"{a['median_px']:.5f} px; normals within {a['max_angle_deg']:.4f} deg.",
        "",
        "## sim_node, realtime, robot moving (received by a subscriber in another process)",
        "",
        "| camera_rate [Hz] | received [Hz] | joint_states [Hz] | p99 gap [ms] | max gap [ms] | sim CPU [% core] "
        "| sim CPU per frame [ms] | load avg |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {n['camera_rate']:g} | {n['received_hz']:.1f} | {n['joint_states_hz']:.1f} | {n['p99_gap_ms']:.2f} | "
        f"{n['max_gap_ms']:.2f} | {n['sim_cpu_percent_of_one_core']:.0f} | {n['sim_cpu_ms_per_frame']:.2f} | "
        f"{n['load_average']:.2f} |"
        for n in results["node"]
    ]
    st = results["startup"]
    lines += [
        "",
        f"## Start-up of a fresh process (load average {st['load_average']:.2f})",
        "",
        "| numba cache | import par4_sim.render [ms] | first render [ms] |",
        "|---|---|---|",
    ]
    lines += [
        f"| {k} | {v['import_ms']:.0f} | {v['first_render_ms']:.0f} |" for k, v in st.items() if k != "load_average"
    ]
    f = results["image_fill"]
    lines += [
        "",
        f"## Filling sensor_msgs/Image.data with a 640x480 frame (rclpy Jazzy, load average {f['load_average']:.2f})",
        "",
        "| way | median [us] |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v['median_us']:.1f} |" for k, v in f["cases"].items()]
    ls = results["lockstep"]
    lines += [
        "",
        "Highest camera rate sustained (received >= 95 % of the setting): "
        f"{results['max_sustained_camera_rate_hz']} Hz.",
        f"Lockstep with an immediate fake servo: {ls['frames_per_wall_s']:.1f} frames per wall-clock second "
        f"({ls['frames']} frames, load average {ls['load_average']:.2f}).",
    ]
    print("\n".join(lines))
    out = ROOT / "results" / "render_sim.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
