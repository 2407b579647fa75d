"""What camera rate this machine can hold: each process's per-frame path timed here, then a budget.

The realtime loop is four processes that work on every frame: the sim simulates the robot to the
frame (its joint states) and renders and publishes it, the vision decodes, predicts, tracks and
publishes the edges, the servo decodes them, steps the controller and publishes its answer, the
recorder writes it all. Each piece is timed in this process with the thread's CPU clock on frames of
a short closed-loop approach (the cores the nodes run, :mod:`par4_bringup.pipeline`, and the nodes'
message paths: the CDR decodes and encodes they run), and the rate is judged with a budget on what
the processes cost as they run.

A process running the loop costs more than its pieces: the middleware's threads, rclpy's takes and
wake-ups, the joint states at twice the camera rate, its timers and publishes. ``RUN_FACTOR`` is,
per process, its CPU per frame while the realtime loop runs (``benchmarks/node_cpu.py``:
``/proc/<pid>/stat`` over the run) over the pieces' CPU per frame timed here, both measured on
this project's 2-core AMD EPYC (2.0 GHz) at 100 Hz (docs/results.md, "Realtime on any machine":
sim 50 %, vision 42 %, servo 40 %, recorder 35 % of a core, against pieces of 1.37, 1.39, 0.86 and
0.66 ms timed here at the same load; the sim then published 5 joint states per frame, where
``par4 demo`` now gives it 2, par4_sim.node_params.realtime_joint_state_rate); those costs scale
with the machine as the pieces do, so the ratio carries over to first order. On the 2-core Intel
Xeon (2.0 GHz) at 50-70 Hz with 2 joint states per frame, the four took 1.30-1.60 cores and 70 Hz
held (docs/results.md, "Joint states at twice the camera rate"), where this budget said 57-72 Hz. At
rate f, a process may take at most ``PROCESS_SHARE`` of a core, and all of them together at most
``MACHINE_SHARE`` of the machine's cores (SCHED_FIFO tasks are throttled by the kernel at 95 % of
the CPU, ``sched_rt_runtime_us``; the rest is for the operating system and the host's stalls). The
shares give the runs of ``benchmarks/e2e.py`` on that machine their verdicts: 100 Hz, held (the
four processes took 1.67 of the 2 cores), fits; 150 Hz and above, where the vision skipped frames,
do not. Thread CPU time grows when the host is busy (other
guests on the cores, cache pressure): measured on a loaded machine the verdict errs on the safe side.
With the live view (``view=True``, ``par4 demo --view``) its process is a fifth one in the budget.
"""

from __future__ import annotations

import io
import math
import os
import platform
import struct
import subprocess
import time
from dataclasses import asdict, dataclass

import numpy as np

from par4_description.params import Par4Params

__all__ = ["StageCost", "Assessment", "machine_info", "source_commit", "measure_stage_costs", "process_costs",
           "run_costs", "assess"]

# The live view's process (par4 demo --view, a client subscribed to everything) as it runs, over its
# piece timed here: on the 2-core Intel Xeon (2.0 GHz) at 50-70 Hz it took 12-17 % of a core, 1.7-3.4
# ms per frame (median 2.5), against 0.33-0.40 ms for the piece timed by par4 doctor on the same host
# within minutes (docs/results.md, "The live view in the budget"); most of it is the rclpy take of
# the image and the copies into and out of the SDK's server, which scale with the machine as the piece does.
VIEW_RUN_FACTOR = 7.0
PROCESS_SHARE = 0.85  # largest share of one core one process may take as it runs
MACHINE_SHARE = 0.85  # largest share of all cores the four processes together may take as they run
# CPU per frame of each process as it runs, over its pieces' (the module docstring)
RUN_FACTOR = {"sim": 3.6, "vision": 3.0, "servo": 4.6, "recorder": 5.3, "view": VIEW_RUN_FACTOR}
STAGES = ("simulate", "render", "publish", "track", "control", "record")
PROCESS_OF = {"simulate": "sim", "render": "sim", "publish": "sim", "track": "vision", "control": "servo",
              "record": "recorder", "view": "view"}
VIEW_STAGE = "view"  # timed with view=True: the live view's process (par4 demo --view) in the budget too


@dataclass(frozen=True)
class StageCost:
    """CPU time of one stage per frame [ms] (the thread's CPU clock: time the process was
    preempted is not in it): mean (the work a frame costs, chunk compressions spread over their
    frames), median and 90th percentile over ``frames`` frames."""

    name: str
    mean_ms: float
    median_ms: float
    p90_ms: float
    frames: int


@dataclass(frozen=True)
class Assessment:
    """Whether ``rate`` fits; ``highest_rate`` [Hz] is the largest that does; ``limit`` says what limits it."""

    rate: float
    fits: bool
    highest_rate: float
    limit: str
    cores: int

    def text(self) -> str:
        verdict = "fits" if self.fits else "does NOT fit: expect skipped frames"
        return (f"camera {self.rate:g} Hz {verdict} on this machine; highest rate that fits: "
                f"{self.highest_rate:.0f} Hz (limited by {self.limit})")


def machine_info() -> dict[str, object]:
    """CPU model, clock, core count and load: recorded with every timing this project reports."""
    model, mhz = platform.processor() or "unknown", None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and model in ("unknown", "", platform.machine()):
                    model = value.strip()
                elif key.strip() == "cpu MHz" and mhz is None:
                    mhz = float(value)
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return {"cpu_model": model, "cpu_mhz": mhz, "cores": os.cpu_count(), "load_average": load,
            "python": platform.python_version(), "platform": platform.platform()}


def source_commit(tree: str | os.PathLike[str]) -> str | None:
    """The code a result was measured on: the short hash of ``tree``'s git HEAD, with " +changes" when
    its tracked files differ from it; None outside a git checkout."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True,
                              check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        return head + (" +changes" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def _cost(name: str, ms: np.ndarray) -> StageCost:
    return StageCost(name, float(ms.mean()), float(np.median(ms)), float(np.percentile(ms, 90)), int(ms.size))


def measure_stage_costs(params: Par4Params | None = None, noise: float = 0.0, frames: int = 150,
                        compression: str = "zstd", view: bool = False) -> dict[str, StageCost]:
    """Time each process's per-frame path on ``frames`` frames of the general scenario's approach,
    taught goal, image noise ``noise`` (the numba kernels compile first if their cache is empty; that
    is not timed): simulate (the joint states of a period), render, publish (the sim's frame
    messages: image bytes, camera_info, pose, /tf, two joint states), track (image decode, prediction,
    tracking, edges encode), control (edges decode, the controller and outcome, status and command
    encode), record (the bag's share of a frame); with ``view``, also the live view's (the image's
    copy out of its message and its check, the edges as image annotations, the servo state as JSON)."""
    from sensor_msgs.msg import CameraInfo

    from par4_bag.mcap_writer import McapFile
    from par4_bringup.foxglove_view import clip_lines, edge_annotations, servo_json
    from par4_bringup.pipeline import Pipeline, PipelineConfig, teach_goal
    from par4_bringup.view_cdr import servo_status_fields
    from par4_description.params import load_params
    from par4_runtime.edges_cdr import leg_edge_lines
    from par4_runtime.image_cdr import STAMP_OFFSET, decode_image, encode_image_prefix
    from par4_servo.messages import command_cdr, received_edges_from_cdr, status_cdr
    from par4_servo.status import ServoState
    from par4_sim.frame_messages import FrameMessages
    from par4_vision.messages import edges_to_cdr, image_from_msg, image_msg_from_cdr

    params = params if params is not None else load_params()
    goal_pose = params.scenarios.get("general", params.start_pose)
    pipe = Pipeline(params, params.start_pose, teach_goal(params, params, goal_pose),
                    config=PipelineConfig(noise=noise))
    cam = params.camera
    prefix = encode_image_prefix("camera_optical", cam.height, cam.width, "mono8", cam.width)
    cdr = bytearray(prefix + bytes(cam.width * cam.height))
    buf = np.frombuffer(cdr, dtype=np.uint8, offset=len(prefix)).reshape(cam.height, cam.width)
    info = CameraInfo(width=cam.width, height=cam.height, distortion_model="plumb_bob", d=[float(v) for v in cam.D],
                      k=[float(v) for v in np.asarray(cam.K).ravel()])
    msgs = FrameMessages(info, params.robot, pipe.sim.q, pipe.sim.X)
    mcap = McapFile(io.BytesIO(), compression=compression)
    mcap.start("ros2", "par4 doctor")
    schema = mcap.register_schema("sensor_msgs/msg/Image", "ros2msg", b"")
    channel = mcap.register_channel("camera/image_raw", "cdr", schema, {})
    small = mcap.register_channel("joint_states", "cdr", 0, {})
    stages = (*STAGES, VIEW_STAGE) if view else STAGES
    times = {s: np.empty(frames) for s in stages}
    desired: list = []
    sim, c = pipe.sim, pipe.config
    out = None
    for k in range(-5, frames):  # 5 frames to warm (kernels loaded, tracker initialised)
        t = pipe.k / c.camera_rate
        stamp_ns = 1_000_000_000 + round(t * 1e9)
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        t0 = time.thread_time()
        if out is not None:
            pipe.advance(out.qdot)
        q_enc = sim.measured_q()
        t1 = time.thread_time()
        pipe.renderer.render(sim.q, sim.X, t, out=buf, qdot=sim.qdot)
        t2 = time.thread_time()
        struct.pack_into("<iI", cdr, STAMP_OFFSET, sec, nsec)
        data = bytes(cdr)
        msgs.camera_info(stamp_ns)
        msgs.pose(stamp_ns, sim.X)
        msgs.tf(stamp_ns, sim.q, sim.X)
        for _ in range(2):
            msgs.joint_state(stamp_ns, q_enc, sim.qdot)
        t3 = time.thread_time()
        msg = image_msg_from_cdr(data)
        img, _ = image_from_msg(msg)
        q = params.joints_from_encoders(q_enc)
        try:
            prediction = pipe.predictor.predict(q)
        except ValueError:
            pipe.predictor.last_pose, prediction = None, None
        edges = pipe.tracker.track(img, prediction)
        wire = edges_to_cdr(edges, msg.header)
        t4 = time.thread_time()
        em = received_edges_from_cdr(wire)
        out = pipe.controller.step(*em.arrays, q, em.residual, em.num_samples)
        if out.state == ServoState.SERVOING:
            out = pipe.outcome.observe(t, out, pipe.controller, em.residual, em.num_samples)
        command_cdr(out.qdot)
        status = status_cdr(out, em.header.stamp, pipe.controller.config.feature_space, 1e-4)
        t5 = time.thread_time()
        mcap.add_message(channel, k + 5, data, stamp_ns)
        for _ in range(5):  # joint states (2), edges, status, command: small next to the image
            mcap.add_message(small, k + 5, data[:600], stamp_ns)
        if k % 12 == 11:  # a 4 MB chunk holds about 13 images
            mcap.flush_chunk()
        t6 = time.thread_time()
        if view:  # par4_bringup.foxglove_view.LoopView's work on a frame, the server's copy aside
            img = decode_image(bytes(data))  # the take copies the message out of the middleware
            size = (img.width, img.height)
            sec, nanosec, lines = leg_edge_lines(wire)
            desired = desired or clip_lines(lines, size)  # the desired edges: clipped once
            edge_annotations(sec * 1_000_000_000 + nanosec, lines, desired, size)
            _, _, state, reason, error_norm, twist, qdot = servo_status_fields(status)
            servo_json(state, reason, error_norm, twist, qdot)
        t7 = time.thread_time()
        if k >= 0:
            dts = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6)[:len(stages)]
            for name, dt in zip(stages, dts, strict=True):
                times[name][k] = dt * 1e3
    return {s: _cost(s, times[s]) for s in stages}


def process_costs(costs: dict[str, StageCost]) -> dict[str, float]:
    """Mean CPU per frame of each process [ms]: the sum of its pieces."""
    out: dict[str, float] = {}
    for c in costs.values():
        p = PROCESS_OF[c.name]
        out[p] = out.get(p, 0.0) + c.mean_ms
    return out


def run_costs(costs: dict[str, StageCost]) -> dict[str, float]:
    """CPU per frame of each process as it runs [ms]: its pieces' times ``RUN_FACTOR``."""
    return {p: v * RUN_FACTOR[p] for p, v in process_costs(costs).items()}


def assess(costs: dict[str, StageCost], rate: float, cores: int | None = None) -> Assessment:
    """The budget of the module docstring on the processes' costs as they run."""
    if not (rate > 0.0 and math.isfinite(rate)):
        raise ValueError(f"camera rate must be a positive number of Hz, got {rate!r}")
    cores = int(cores or os.cpu_count() or 1)
    per = run_costs(costs)
    worst = max(per, key=per.get)
    per_process = PROCESS_SHARE * 1e3 / per[worst]
    total_ms = sum(per.values())
    whole = MACHINE_SHARE * cores * 1e3 / total_ms
    if per_process <= whole:
        pieces = " + ".join(f"{c.name} {c.mean_ms:.2f}" for c in costs.values() if PROCESS_OF[c.name] == worst)
        highest = per_process
        limit = f"the {worst}: {per[worst]:.2f} ms per frame as it runs ({RUN_FACTOR[worst]:g} x {pieces})"
    else:
        highest = whole
        limit = f"{cores} core{'s' if cores > 1 else ''} for {total_ms:.2f} ms per frame as the processes run"
    return Assessment(rate=rate, fits=rate <= highest, highest_rate=highest, limit=limit, cores=cores)


def report(costs: dict[str, StageCost], assessment: Assessment) -> dict[str, object]:
    """JSON-ready: the machine, each stage, the verdict."""
    return {"machine": machine_info(), "stages": {k: asdict(v) for k, v in costs.items()},
            "process_share": PROCESS_SHARE, "machine_share": MACHINE_SHARE, "run_factor": RUN_FACTOR,
            "run_costs_ms": run_costs(costs), **asdict(assessment),
            "verdict": assessment.text()}
