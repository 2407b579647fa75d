"""What camera rate this machine can hold: each stage of the loop timed here, then a budget.

The realtime loop is four processes that work on every frame: the sim renders it, the vision
tracks it, the servo answers it, the recorder writes it. Each stage is timed in this process on
frames of a short closed-loop approach (the cores the nodes run, :mod:`par4_bringup.pipeline`),
and the rate is judged with a budget: at rate f, a process must spend at most ``PROCESS_SHARE`` of
a camera period on its stage, and the four stages together at most ``MACHINE_SHARE`` of the
machine's cores. The rest of each period is message transport (serialisation, DDS, wake-ups), the
operating system and the host's own stalls, which these timings do not include.

The two shares are set from end-to-end runs (``benchmarks/e2e.py``) on this project's 2-core
machine, whose stage costs this module measured: the loop held 250 Hz without a lost frame and
lost frames at 350 Hz in 2 of 3 runs (README, "Latency and rate in real time"); shares of 0.5 put
the limit between the two (stage costs measured on an AMD EPYC at 2.0 GHz: 3.3 ms a frame in all).
"""

from __future__ import annotations

import io
import math
import os
import platform
import time
from dataclasses import asdict, dataclass

import numpy as np

from par4_description.params import Par4Params

__all__ = ["StageCost", "Assessment", "machine_info", "measure_stage_costs", "assess"]

PROCESS_SHARE = 0.5  # largest share of a camera period one process may spend on its stage
MACHINE_SHARE = 0.5  # largest share of all cores the four stages together may take
STAGES = ("render", "track", "control", "record")
PROCESS_OF = {"render": "sim", "track": "vision", "control": "servo", "record": "recorder"}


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
        verdict = "fits" if self.fits else "does NOT fit: expect lost frames"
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


def _cost(name: str, ms: np.ndarray) -> StageCost:
    return StageCost(name, float(ms.mean()), float(np.median(ms)), float(np.percentile(ms, 90)), int(ms.size))


def measure_stage_costs(params: Par4Params | None = None, noise: float = 0.0, frames: int = 150,
                        compression: str = "zstd") -> dict[str, StageCost]:
    """Time render, track (prediction included), control and record on ``frames`` frames of the
    general scenario's approach, taught goal, image noise ``noise`` (the numba kernels compile
    first if their cache is empty; that is not timed)."""
    from par4_bag.mcap_writer import McapFile
    from par4_bringup.pipeline import Pipeline, PipelineConfig, teach_goal
    from par4_description.params import load_params

    params = params if params is not None else load_params()
    goal_pose = params.scenarios.get("general", params.start_pose)
    pipe = Pipeline(params, params.start_pose, teach_goal(params, params, goal_pose),
                    config=PipelineConfig(noise=noise))
    for _ in range(5):  # warm: kernels loaded, tracker initialised
        _, _, out = pipe.frame()
        pipe.advance(out.qdot)
    buf = np.empty((params.camera.height, params.camera.width), dtype=np.uint8)
    mcap = McapFile(io.BytesIO(), compression=compression)
    mcap.start("ros2", "par4 doctor")
    schema = mcap.register_schema("sensor_msgs/msg/Image", "ros2msg", b"")
    channel = mcap.register_channel("camera/image_raw", "cdr", schema, {})
    small = mcap.register_channel("joint_states", "cdr", 0, {})
    times = {s: np.empty(frames) for s in STAGES}
    sim, c = pipe.sim, pipe.config
    for k in range(frames):
        t = (pipe.k) / c.camera_rate
        t0 = time.thread_time()
        pipe.renderer.render(sim.q, sim.X, t, out=buf)
        t1 = time.thread_time()
        q = sim.measured_q()
        try:
            prediction = pipe.predictor.predict(q)
        except ValueError:
            prediction = None
        edges = pipe.tracker.track(buf, prediction)
        t2 = time.thread_time()
        out = pipe.controller.step(edges.normal_camera, edges.normal_pixel, edges.valid, q)
        t3 = time.thread_time()
        data = buf.tobytes()
        mcap.add_message(channel, k, data, k)
        for _ in range(5):  # joint states (2), edges, status, command: small next to the image
            mcap.add_message(small, k, data[:600], k)
        if k % 12 == 11:  # a 4 MB chunk holds about 13 images
            mcap.flush_chunk()
        t4 = time.thread_time()
        for name, dt in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            times[name][k] = dt * 1e3
        pipe.advance(out.qdot)
    return {s: _cost(s, times[s]) for s in STAGES}


def assess(costs: dict[str, StageCost], rate: float, cores: int | None = None) -> Assessment:
    """The budget of the module docstring on the stages' mean costs."""
    if not (rate > 0.0 and math.isfinite(rate)):
        raise ValueError(f"camera rate must be a positive number of Hz, got {rate!r}")
    cores = int(cores or os.cpu_count() or 1)
    worst = max(costs.values(), key=lambda c: c.mean_ms)
    per_process = PROCESS_SHARE * 1e3 / worst.mean_ms
    total_ms = sum(c.mean_ms for c in costs.values())
    whole = MACHINE_SHARE * cores * 1e3 / total_ms
    if per_process <= whole:
        highest, limit = per_process, f"the {PROCESS_OF[worst.name]}'s {worst.name} ({worst.mean_ms:.2f} ms)"
    else:
        highest, limit = whole, f"{cores} cores for {total_ms:.2f} ms of work per frame"
    return Assessment(rate=rate, fits=rate <= highest, highest_rate=highest, limit=limit, cores=cores)


def report(costs: dict[str, StageCost], assessment: Assessment) -> dict[str, object]:
    """JSON-ready: the machine, each stage, the verdict."""
    return {"machine": machine_info(), "stages": {k: asdict(v) for k, v in costs.items()},
            "process_share": PROCESS_SHARE, "machine_share": MACHINE_SHARE, **asdict(assessment),
            "verdict": assessment.text()}
