"""End-to-end benchmark of the closed loop (issue 7): sim -> vision -> servo -> sim through images.

(One file over 400 lines: a user runs it alone, ``--quick``, to measure their machine.)

    .venv/bin/python benchmarks/e2e.py [--quick] [--timeout 40] [--rates 100 250 350 500]

Every run is one :func:`par4_bringup.demo.run_demo` (separate processes on their own domain, bag,
report). Run folders are kept under ``runs/bench/e2e-<time>/`` (git-ignored).

(a) lockstep, scenarios ``rotation`` and ``general`` (seed Sec. V), image noise sigma 0 and 8:
    outcome, final C4 position and theta error (ground truth), convergence / settle time (status
    time), peak |qdot|, final ||e|| (seed eq. 45-48: e -> 0 exponentially).
(b) realtime, ``general``, camera at several rates: end-to-end latency from the image stamp to the
    ``servo/commands`` message answering it, and dropped frames; and one run at 250 Hz held for
    ``--hold-seconds`` (60): the loop converges then holds at the goal, so its p99 is over ~15 000
    frames instead of ~1 300 (where one host stall of 50 ms is already 1 %).

Latency: each ``servo/status`` has the stamp of the image it answers (lockstep protocol, also kept in
realtime) and is published right after its command with the same joint velocities; the command of
a status is the last command published before it with identical values. Two clocks of the bag:
``log`` = the command's receive time at the recorder (bag log time), ``pub`` = its DDS source
timestamp (publish time at the servo). Both minus the image stamp (the time the frame was due: the
sim is a hardware-timed camera), so waiting for the sim to run, rendering, transport, edge
extraction and control are in. The target is on ``pub`` (the command *published*); ``log`` adds the
hop to the recorder. ``pub`` splits into three stages with the DDS publish times of the image and of
the edges: sim (stamp -> image published: rendering), vision (-> edges published: transport and
edge extraction), servo (-> command published: transport and control). The loop's first START_S
(0.5 s from the first answered frame: endpoints still matching at different times, the tracker's
first detection) is left out of the statistics; its maximum is reported apart. A run's
latency is judged only when the bag kept MIN_LATENCY_COVERAGE (80 %) of its frames: above 250 Hz
the recorder starves and the few frames left say little.

Drops, counted twice: by the nodes (frames the sim skipped, images lost before the vision and edges
before the servo: holes in the publishers' sequence numbers), and from the bag (run tail excluded:
the demo stops the servo first, then the vision and the sim): images without edges, edges without
a status, and frames lost (the answered frames a 1/rate stream would have between the first and the
last answered stamp, minus those there are). A run has no drop when the nodes count none and the bag
shows none, unless the recorder missed messages of those topics (then the bag's holes are the
recorder's). Late frames (published by the sim more than one period after their stamp: the process
did not run in time, the frame is still answered) are counted apart; they are not drops. Nor are
skipped frames (a node behind answers the newest frame and counts the ones it passed over): they
are not answered either, so the summary prints them beside the drops, by rate.

(c) ``--view``: the realtime runs again with the live view served (``par4 demo --view``) to a
Foxglove WebSocket client (``par4_bringup.view_client``) subscribed to every channel: the loop's
latency and drops with the view beside those without, and what the client got (images per second
against the camera rate, image stamp -> client receive time).

During each realtime run ``benchmarks/host_stalls.py``'s sleepers (SCHED_FIFO 99, one per CPU,
every 2 ms) record how long the host itself stopped running a CPU (``--no-host-stalls``: off).

Prints a Markdown table and writes benchmarks/results/e2e.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from par4_bag.decode import DecodeError, deserialize, header_stamp_ns
from par4_bag.reader import open_bag
from par4_bag.report_load import STATE_SERVOING, TOPICS, TYPES, find_topic
from par4_bag.report_stats import frame_gaps
from par4_bringup.demo import LOOP_RT_PRIORITY, DemoConfig, run_demo
from par4_bringup.demo_nodes import view_niceness
from par4_bringup.doctor import machine_info
from par4_bringup.foxglove_view import TOPICS as VIEW_TOPICS
from par4_bringup.foxglove_view import VIEW_NICENESS
from par4_bringup.node_logs import loop_lost, loop_skipped, node_log_counts
from par4_runtime.stamps import stamp_ns

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host_stalls import StallSampler  # noqa: E402
from node_cpu import NodeCpu  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "e2e.json"
START_S = 0.5  # [s] from the first answered frame: the loop's start-up, latency reported apart
MIN_LATENCY_COVERAGE = 0.8  # a run's latency is judged only if the bag kept this share of its frames
TARGETS = {
    "lockstep": {0.0: {"position_mm": 0.1, "theta_deg": 0.01}, 8.0: {"position_mm": 0.5, "theta_deg": 0.05}},
    "realtime": {"median_ms": 3.0, "p99_ms": 6.0, "no_drop_rate_hz": 250.0, "goal_rate_hz": 500.0},
}


def _stats(x: np.ndarray) -> dict[str, float | int] | None:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return {"median_ms": float(np.median(x)), "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max()),
            "min_ms": float(x.min()), "count": int(x.size)}


def analyse_bag(bag_path: Path, rate: float) -> dict[str, Any]:
    """Latencies, drops and the settle time of one run, from its bag."""
    bag = open_bag(bag_path)
    found = {k: find_topic(bag, TOPICS[k], TYPES[k]) for k in ("image", "edges", "status", "commands")}
    missing = [k for k, t in found.items() if t is None]
    if missing:
        return {"error": f"bag without {missing}"}
    key_of = {t.name: k for k, t in found.items()}
    images: list[int] = []
    edges: list[int] = []
    pub_of: dict[str, dict[int, int]] = {"image": {}, "edges": {}}  # header stamp -> DDS publish time
    status: list[tuple[int, int, int, int, float, tuple[float, ...]]] = []  # stamp, log, pub, state, |e|, qdot
    commands: list[tuple[int, int, tuple[float, ...]]] = []  # log, pub, data
    for m in bag.messages(topics=list(key_of)):
        key = key_of[m.topic]
        if key in ("image", "edges"):
            s = header_stamp_ns(m.data)
            if s is not None:
                (images if key == "image" else edges).append(s)
                pub_of[key].setdefault(s, m.publish_time)
            continue
        try:
            msg = deserialize(m.type_name, m.data)
        except DecodeError:
            continue
        if key == "status":
            st = stamp_ns(msg.header.stamp)
            status.append((st, m.log_time, m.publish_time, int(msg.state), float(msg.error_norm),
                           tuple(float(v) for v in msg.joint_velocities)))
        else:
            commands.append((m.log_time, m.publish_time, tuple(float(v) for v in msg.data)))
    img = np.sort(np.asarray(images, dtype=np.int64))
    edge_set = set(edges)
    commands.sort(key=lambda c: c[1])
    cmd_pub = np.asarray([c[1] for c in commands], dtype=np.int64)
    # the window where the loop ran: first to last status answering an image (edges stamp = image stamp)
    answering = sorted(s for s in status if s[0] in edge_set)
    lo, hi = (answering[0][0], answering[-1][0]) if answering else (0, -1)
    # and where the bag holds the images too (the recorder sometimes matches a publisher 1-2 s late:
    # frames before that are missing from the bag, not lost by the loop)
    if img.size:
        lo = max(lo, int(img[0]))
    first_status = min((s[0] for s in status), default=None)
    n_window = sum(1 for s in answering if lo <= s[0] <= hi)
    bag_late = {k: round((min(v) - first_status) / 1e9, 3) if v and first_status is not None else None
                for k, v in (("image", images), ("edges", edges))}
    lat_log, lat_pub, lat_status, lat_start, unmatched = [], [], [], [], 0
    stage: dict[str, list[float]] = {"render": [], "vision": [], "servo": []}
    steady_from = answering[0][0] + int(START_S * 1e9) if answering else 0
    for st, log, pub, _state, _e, qd in answering:
        i = int(np.searchsorted(cmd_pub, pub, side="right")) - 1
        while i >= 0 and commands[i][2] != qd and pub - commands[i][1] < 50_000_000:
            i -= 1
        matched = i >= 0 and commands[i][2] == qd
        if st < steady_from:  # start-up: latency reported apart (its maximum)
            if matched:
                lat_start.append((commands[i][1] - st) / 1e6)
            continue
        lat_status.append((log - st) / 1e6)
        if not matched:
            unmatched += 1
            continue
        lat_log.append((commands[i][0] - st) / 1e6)
        lat_pub.append((commands[i][1] - st) / 1e6)
        t_img, t_edges = pub_of["image"].get(st), pub_of["edges"].get(st)
        if t_img is not None and t_edges is not None:
            stage["render"].append((t_img - st) / 1e6)
            stage["vision"].append((t_edges - t_img) / 1e6)
            stage["servo"].append((commands[i][1] - t_edges) / 1e6)
    status_stamps = {s[0] for s in status}
    in_win = np.asarray(sorted(e for e in edge_set if lo <= e <= hi), dtype=np.int64)
    # frames lost before the servo: answered frames a 1/rate stream would have in the window minus
    # those there are (the sim stamps a frame with the time it was due, on the 1/rate grid)
    if in_win.size > 1:
        frames_lost = max(int(round((in_win[-1] - in_win[0]) * 1e-9 * rate)) + 1 - int(in_win.size), 0)
    else:
        frames_lost = 0
    # late: frames the sim published more than one period after their stamp (it did not run in time;
    # the frame is still answered, later)
    late = sum(1 for st, pub in pub_of["image"].items() if lo <= st <= hi and (pub - st) * 1e-9 * rate > 1.0)
    dt, period, gaps = frame_gaps(img)
    # settle time: the monitor's rule of run_demo (last 2 % improvement of ||e|| while SERVOING)
    best, best_at = math.inf, None
    for st, _log, _pub, state, e, _qd in answering:
        if state == STATE_SERVOING and e < 0.98 * best:
            best, best_at = e, (st - lo) / 1e9
    qd_all = np.asarray([s[5] for s in status], dtype=float)
    span_s = (img[-1] - img[0]) / 1e9 if img.size > 1 else 0.0
    try:
        rec = json.loads(bag.custom_data.get("par4_recorder_counts", "{}"))
    except ValueError:
        rec = {}
    return {
        "recorder_missed": {k: int(v.get("seq_gaps", 0)) + int(v.get("overflow", 0)) for k, v in rec.items()
                            if any(k.endswith("/" + TOPICS[t]) for t in ("image", "edges", "status", "commands"))},
        "bag_first_stamp_after_first_status_s": bag_late,
        "latency_stamp_to_command_log": _stats(np.asarray(lat_log)),
        "latency_stamp_to_command_pub": _stats(np.asarray(lat_pub)),
        "latency_stamp_to_status_log": _stats(np.asarray(lat_status)),
        # the first START_S of the loop (endpoints still being matched, the first detection): excluded
        # above
        "startup_latency_pub": _stats(np.asarray(lat_start)),
        # the command latency in three stages (DDS publish times): stamp -> image published (sim:
        # rendering), -> edges published (transport, vision), -> command published (transport, servo)
        "latency_stages": {k: _stats(np.asarray(v)) for k, v in stage.items()},
        "statuses_without_command": unmatched,
        "loop_window_s": (hi - lo) / 1e9 if answering else 0.0,
        "answered_frames": n_window,
        "answered_rate_hz": (n_window - 1) / ((hi - lo) / 1e9) if hi > lo else None,
        "frames_lost": frames_lost,
        "late_frames": late,
        "images": int(img.size),
        "image_rate_hz": (img.size - 1) / span_s if span_s > 0 else None,
        "image_period_s": period,
        "sim_missed_frames": int(gaps),
        "max_image_gap_ms": float(dt.max() * 1e3) if dt.size else None,
        "images_without_edges": int(sum(1 for s in images if lo <= s <= hi and s not in edge_set)),
        "edges_without_status": int(sum(1 for s in edges if lo <= s <= hi and s not in status_stamps)),
        "tail_images_without_edges": int(sum(1 for s in images if s > hi and s not in edge_set)),
        "tail_edges_without_status": int(sum(1 for s in edges if s > hi and s not in status_stamps)),
        "settle_time_s": best_at,
        "peak_abs_qdot_rad_s": float(np.abs(qd_all).max()) if qd_all.size else None,
    }


def cpu_busy(seconds: float = 1.0) -> float:
    """Fraction of all cores busy over ``seconds`` (/proc/stat), NaN when unreadable."""
    def read() -> tuple[int, int]:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        return sum(v), v[3] + v[4]  # total, idle + iowait
    try:
        t0, i0 = read()
        time.sleep(seconds)
        t1, i1 = read()
    except (OSError, ValueError, IndexError):
        return math.nan
    return 1.0 - (i1 - i0) / max(t1 - t0, 1)


def wait_idle(limit: float, max_wait: float) -> tuple[float, float]:
    """Wait (at most ``max_wait`` s) until the cores are less than ``limit`` busy; (busy, waited s)."""
    t0 = time.monotonic()
    busy = cpu_busy()
    while busy > limit and time.monotonic() - t0 < max_wait:
        time.sleep(2.0)
        busy = cpu_busy()
    return busy, time.monotonic() - t0




class ViewWatcher:
    """A Foxglove client that connects to a demo's view as soon as it serves and keeps what it gets."""

    def __init__(self, niceness: int = VIEW_NICENESS) -> None:
        self.niceness = niceness
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            self.port = sock.getsockname()[1]
        self.client = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._connect, daemon=True)
        self._thread.start()

    def _connect(self) -> None:
        from par4_bringup.view_socket_client import SocketClient as Client

        # the client at the view's nice value (par4 demo's rule): a viewer must not cost the
        # bag; its threads (this one's children) inherit the nice value
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.niceness)
        while not self._stop.is_set() and self.client is None:
            try:
                self.client = Client(self.port, keep=5)  # counts and times of all, payloads of the last 5
            except OSError:
                time.sleep(0.2)

    def stop(self) -> dict[str, Any]:
        """What the client received: counts, image rate in the loop, image stamp -> receive time, and
        the view's own counts (its last /par4/view: received, sent, skipped, lost before it)."""
        from par4_bringup.view_client import check_image

        self._stop.set()
        self._thread.join(timeout=5.0)
        if self.client is None:
            return {"connected": False}
        self.client.close()
        c = self.client
        stamps = np.asarray(c.log_times.get(VIEW_TOPICS["image"], []), dtype=np.int64)
        recv = np.asarray(c.arrivals.get(VIEW_TOPICS["image"], []), dtype=np.int64)
        span = (stamps[-1] - stamps[0]) / 1e9 if stamps.size > 1 else 0.0
        images = c.messages.get(VIEW_TOPICS["image"], [])
        return {"connected": True, "counts": {k: len(v) for k, v in c.log_times.items()},
                "image_size": list(check_image(images[-1][1])) if images else None,
                "image_rate_hz": (stamps.size - 1) / span if span > 0 else None,
                "image_stamp_to_client": _stats((recv - stamps) / 1e6) if stamps.size else None,
                "view_stats": c.view_stats, "client_cpu_s": c.cpu_s, "client_error": c.error}


def one_run(out: Path, mode: str, scenario: str, noise: float, rate: float, timeout: float,
            idle: tuple[float, float] | None = None, rt_priority: int = LOOP_RT_PRIORITY,
            stalls: bool = False, hold: bool = False, view: bool = False,
            view_params: dict[str, Any] | None = None, recorder_rt: int | None = None,
            recorder_params: dict[str, Any] | None = None) -> dict[str, Any]:
    busy, waited = wait_idle(*idle) if idle else (cpu_busy(), 0.0)
    load = os.getloadavg()
    t0 = time.monotonic()
    view_params = view_params or {}
    # the client at the view's nice value: par4 demo's rule unless the run sets one
    nice = int(view_params.get("niceness", view_niceness(DemoConfig(mode=mode, rt_priority=rt_priority))))
    watcher = ViewWatcher(nice) if view else None
    # hold: the loop runs, holding at the goal once there, until the timeout
    cfg = DemoConfig(scenario=scenario, mode=mode, noise=noise, camera_rate=rate, timeout=timeout,
                     output=str(out), quiet=True, rt_priority=rt_priority, stop_at_goal=not hold,
                     view_port=watcher.port if watcher else None, extra={"view": view_params} if view_params else {})
    recorder_params = dict(recorder_params or {})
    if recorder_rt:  # else par4 demo's: normal scheduling
        recorder_params["realtime_priority"] = recorder_rt
    if recorder_params:
        cfg.extra["recorder"] = recorder_params
    sampler = StallSampler().start() if stalls else None  # the host's own stalls during the run
    cpu = NodeCpu(warmup=2.0).start() if mode == "realtime" else None  # what each node's process takes
    try:
        res = run_demo(cfg)
    finally:
        host = sampler.stop() if sampler else None
        seen = watcher.stop() if watcher else None
        node_cpu = cpu.stop() if cpu else None
    run_dir = Path(res.run_dir)
    # what each loop node obtained: it logs "process at SCHED_FIFO N" (or why not)
    logs = {n: (run_dir / "logs" / f"{n}.log") for n in ("sim", "vision", "servo")}
    sched = {n: "SCHED_FIFO" if p.is_file() and "process at SCHED_FIFO" in p.read_text(errors="replace")
             else "normal" for n, p in logs.items()}
    fifo = [n for n, v in sched.items() if v == "SCHED_FIFO"]
    loop_sched = f"FIFO {rt_priority}" if len(fifo) == 3 else "normal" if not fifo else "mixed: FIFO " + ", ".join(fifo)
    row: dict[str, Any] = {"mode": mode, "scenario": scenario, "noise": noise, "camera_rate_hz": rate, "hold": hold,
                           "rt_priority_asked": rt_priority, "scheduling": sched, "loop_sched": loop_sched,
                           "load_avg_1_5_15_at_start": list(load), "cpu_busy_before": busy,
                           "waited_for_idle_s": waited, "bench_wall_s": time.monotonic() - t0,
                           "result": asdict(res), "view": view, "view_params": view_params,
                           "recorder_rt_priority": recorder_rt or 0, "recorder_params": recorder_params}
    if seen is not None:
        row["view_client"] = seen
    if host is not None:
        row["host_stalls"] = host
    if node_cpu is not None:
        row["node_cpu"] = node_cpu
    summary = run_dir / "report" / "summary.json"
    if summary.is_file():
        s = json.loads(summary.read_text())
        row["report"] = {k: s.get(k) for k in ("servo", "pose_error", "latency", "frames")}
    if (run_dir / "bag").exists():
        try:
            row["bag"] = analyse_bag(run_dir / "bag", rate)
        except Exception as exc:  # an unreadable bag is a result too
            row["bag"] = {"error": f"{type(exc).__name__}: {exc}"}
    row["node_logs"] = node_log_counts(run_dir / "logs")
    print(f"  {mode} {scenario} noise {noise:g} {rate:g} Hz ({row['loop_sched']}{', view' if view else ''}): "
          f"{res.outcome}, "
          f"{_f(res.position_error_mm, '.4f')} mm, {_f(res.theta_error_deg, '.5f')} deg, "
          f"wall {res.wall_time:.1f} s, load {load[0]:.2f}, "
          f"busy before {busy:.0%}", flush=True)
    return row


def _f(v: Any, fmt: str) -> str:
    return "n/a" if v is None else format(v, fmt)


def lockstep_row(r: dict[str, Any]) -> dict[str, Any]:
    res, bag = r["result"], r.get("bag", {})
    tgt = TARGETS["lockstep"][r["noise"]]
    ok = (res["outcome"] in ("converged", "settled") and res["position_error_mm"] is not None
          and res["position_error_mm"] < tgt["position_mm"] and res["theta_error_deg"] < tgt["theta_deg"])
    t = res["convergence_time"] if res["convergence_time"] is not None else bag.get("settle_time_s")
    return {"pass": bool(ok), "time_s": t, "target": tgt}


def realtime_row(r: dict[str, Any]) -> dict[str, Any]:
    bag = r.get("bag", {})
    lat = bag.get("latency_stamp_to_command_pub") or {}  # target: image stamp -> command *published*
    # drops: the nodes' own counts, and the bag's when it is complete (a recorder that missed messages
    # of the loop's topics makes frames look lost that the loop answered)
    drops = (bag.get("images_without_edges"), bag.get("edges_without_status"), bag.get("frames_lost"))
    bag_complete = sum(bag.get("recorder_missed", {}).values()) == 0
    no_drop = loop_lost(r.get("node_logs", {})) == 0 and (all(d == 0 for d in drops) or not bag_complete)
    # the latency stands for the run only if the bag kept most of its frames (the recorder starves
    # above 250 Hz): measured frames / the frames of the steady window at the camera rate
    window = max(float(bag.get("loop_window_s") or 0.0) - START_S, 0.0)
    coverage = lat.get("count", 0) / (r["camera_rate_hz"] * window) if window > 0 else 0.0
    measured = coverage >= MIN_LATENCY_COVERAGE
    lat_ok = bool(lat) and measured and lat["median_ms"] <= TARGETS["realtime"]["median_ms"] \
        and lat["p99_ms"] <= TARGETS["realtime"]["p99_ms"]
    # skipped frames (the newest answered instead) are not lost, but not answered either
    skipped = loop_skipped(r.get("node_logs", {}))
    return {"no_drop": no_drop, "skipped": skipped, "every_frame_answered": no_drop and skipped == 0,
            "latency_pass": lat_ok, "latency_coverage": coverage, "latency_measured": measured}


def latency_cell(ev: dict[str, Any]) -> str:
    if not ev.get("latency_measured", True):
        return f"n/a (bag kept {ev['latency_coverage']:.0%} of the frames)"
    return "PASS" if ev["latency_pass"] else "FAIL"


def host_cell(h: dict[str, Any] | None) -> str:
    """Stalls over 4 ms summed over the CPUs, and the longest, of the sampler run alongside."""
    if not h:
        return "n/a"
    cpus = h["per_cpu"].values()
    return f"{sum(c['over_ms']['4'] for c in cpus)}, {max(c['max_ms'] for c in cpus):.0f}"


def cpu_cell(c: dict[str, Any] | None) -> str:
    """Each loop node's share of a core during the run (``benchmarks/node_cpu.py``)."""
    share = (c or {}).get("cpu_share") or {}
    if not share:
        return "n/a"
    return " / ".join(_f(100 * share[n] if n in share else None, ".0f")
                      for n in ("sim_node", "vision_node", "servo_node", "recorder_node"))


def markdown(rows: list[dict[str, Any]]) -> str:
    out = []
    lock = [r for r in rows if r["mode"] == "lockstep"]
    if lock:
        out += ["### (a) lockstep, camera 250 Hz (ground-truth pose error at the end)", "",
                "| scenario | noise | outcome | pos err [mm] | theta err [deg] | conv./settle t [s] | "
                "peak abs qdot [rad/s] | final norm e | target | pass |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in lock:
            res, ev = r["result"], r["eval"]
            kind = "conv" if res["convergence_time"] is not None else "settle"
            out.append(f"| {r['scenario']} | {r['noise']:g} | {res['outcome']} | {_f(res['position_error_mm'], '.4f')} "
                       f"| {_f(res['theta_error_deg'], '.5f')} | {_f(ev['time_s'], '.3f')} ({kind}) "
                       f"| {_f(r.get('bag', {}).get('peak_abs_qdot_rad_s'), '.4f')} "
                       f"| {_f(res['final_error_norm'], '.3e')} "
                       f"| < {ev['target']['position_mm']:g} mm, < {ev['target']['theta_deg']:g} deg "
                       f"| {'PASS' if ev['pass'] else 'FAIL'} |")
        out.append("")
    rt = [r for r in rows if r["mode"] == "realtime"]
    if rt:
        out += ["### (b) realtime, general scenario: image stamp -> servo/commands, and drops", "",
                "| camera [Hz] | loop sched. | answered [Hz] | outcome | pos err [mm] | latency med / p99 / max [ms] | "
                "stage medians sim / vision / servo [ms] | img w/o edges | edges w/o status | "
                "frames lost / late | "
                "rec. missed | frames published / answered / skipped (node logs) | lost in the loop (node logs) | "
                "host stalls > 4 ms, longest [ms] | "
                "CPU busy before | node CPU sim / vision / servo / recorder [% of a core] | latency (<= 3 / 6 ms) | "
                "no drop |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rt:
            b, ev, res, logs = r.get("bag", {}), r["eval"], r["result"], r.get("node_logs", {})

            def trio(s: dict | None) -> str:
                return "n/a" if not s else f"{s['median_ms']:.2f} / {s['p99_ms']:.2f} / {s['max_ms']:.2f}"

            st = b.get("latency_stages") or {}
            stages = " / ".join(_f((st.get(k) or {}).get("median_ms"), ".2f") for k in ("render", "vision", "servo"))
            held = f" (held, {r['result']['wall_time']:.0f} s)" if r.get("hold") else ""
            held += " + view" if r.get("view") else ""
            out.append(f"| {r['camera_rate_hz']:g}{held} | {r.get('loop_sched', 'normal')} "
                       f"| {_f(b.get('answered_rate_hz'), '.1f')} | {res['outcome']} "
                       f"| {_f(res['position_error_mm'], '.3f')} | {trio(b.get('latency_stamp_to_command_pub'))} "
                       f"| {stages} | {b.get('images_without_edges')} "
                       f"| {b.get('edges_without_status')} | {b.get('frames_lost')} / {b.get('late_frames')} "
                       f"| {sum(b.get('recorder_missed', {}).values())} "
                       f"| {_f(logs.get('sim', {}).get('frames'), '.0f')} "
                       f"/ {_f(logs.get('vision', {}).get('images'), '.0f')} / {loop_skipped(logs)} "
                       f"| {_f(loop_lost(logs), 'd')} "
                       f"| {host_cell(r.get('host_stalls'))} "
                       f"| {r['cpu_busy_before']:.0%} "
                       f"| {cpu_cell(r.get('node_cpu'))} "
                       f"| {latency_cell(ev)} | {'yes' if ev['no_drop'] else 'NO'} |")
        out.append("")
    viewed = [r for r in rt if r.get("view")]
    if viewed:
        out += ["### (c) the live view's client during the realtime runs with --view", "",
                "| camera [Hz] | connected | images: view received / sent / skipped / lost before it | "
                "client received (size) | image rate at the client [Hz] | "
                "image stamp -> client median / p99 / max [ms] | annotations | servo states (view lost) |",
                "|---|---|---|---|---|---|---|---|"]
        for r in viewed:
            v = r.get("view_client", {})
            c, lat = v.get("counts", {}), v.get("image_stamp_to_client")
            im, st = (v.get("view_stats") or {}).get("image", {}), (v.get("view_stats") or {}).get("status", {})
            trio = "n/a" if not lat else f"{lat['median_ms']:.1f} / {lat['p99_ms']:.1f} / {lat['max_ms']:.1f}"
            size = "x".join(map(str, v["image_size"])) if v.get("image_size") else "-"
            view = " / ".join(str(im.get(k, "-")) for k in ("received", "sent", "skipped", "lost"))
            out.append(f"| {r['camera_rate_hz']:g} | {'yes' if v.get('connected') else 'NO'} | {view} "
                       f"| {c.get(VIEW_TOPICS['image'], 0)} ({size}) | {_f(v.get('image_rate_hz'), '.1f')} | {trio} "
                       f"| {c.get(VIEW_TOPICS['annotations'], 0)} | {c.get(VIEW_TOPICS['servo'], 0)} "
                       f"({st.get('lost', '-')}) |")
        out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: lockstep general noise 0, realtime 250 Hz")
    ap.add_argument("--timeout", type=float, default=40.0, help="wall-clock limit of a realtime run [s]")
    ap.add_argument("--lockstep-timeout", type=float, default=90.0, help="wall-clock limit of a lockstep run [s]")
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 250.0, 350.0, 500.0],
                    help="camera rates of the realtime runs, loop nodes at SCHED_FIFO (par4 demo's default)")
    ap.add_argument("--rt-priority", type=int, default=LOOP_RT_PRIORITY)
    ap.add_argument("--repeat", type=int, default=3, help="runs per camera rate with SCHED_FIFO (drops vary)")
    ap.add_argument("--normal-rates", type=float, nargs="*", default=[100.0, 250.0],
                    help="camera rates also run with normal scheduling (--rt-priority 0), for comparison")
    ap.add_argument("--idle", type=float, default=0.35,
                    help="before a realtime run, wait until the cores are less than this busy (0..1)")
    ap.add_argument("--max-wait", type=float, default=30.0, help="longest wait for --idle [s]")
    ap.add_argument("--hold-seconds", type=float, default=60.0,
                    help="also one realtime run at 250 Hz this long (0: none): after converging the loop holds at the "
                         "goal (p99 over more frames)")
    ap.add_argument("--no-host-stalls", action="store_true",
                    help="do not run benchmarks/host_stalls.py's 2 ms SCHED_FIFO 99 sleepers during realtime runs")
    ap.add_argument("--view", action="store_true",
                    help="the realtime runs at SCHED_FIFO again with the live view served to a client")
    ap.add_argument("--view-param", action="append", default=[], metavar="NAME=VALUE",
                    help="a view_node parameter for the --view runs (e.g. niceness=0; the client takes the same nice)")
    ap.add_argument("--recorder-param", action="append", default=[], metavar="NAME=VALUE",
                    help="a recorder_node parameter for every run (JSON value), e.g. image_every=4")
    ap.add_argument("--view-only", action="store_true", help="with --view: only the runs with the view")
    ap.add_argument("--recorder-rt", type=int, default=None, metavar="N",
                    help="the recorder's SCHED_FIFO priority in the realtime runs (default 0: normal scheduling, "
                         "as par4 demo runs it)")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--output", default=str(RESULTS))
    a = ap.parse_args(argv)
    out = ROOT / "runs" / "bench" / f"e2e-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()
    m = machine_info()
    print(f"e2e benchmark: runs under {out}; {m['cpu_model']} ({_f(m['cpu_mhz'], '.0f')} MHz, {m['cores']} cores), "
          f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}", flush=True)
    lock_cases = [("general", 0.0)] if a.quick else [(s, n) for s in ("rotation", "general") for n in (0.0, 8.0)]
    rates = [250.0] if a.quick else a.rates
    rows: list[dict[str, Any]] = []
    if not a.skip_lockstep:
        for scenario, noise in lock_cases:
            r = one_run(out, "lockstep", scenario, noise, 250.0, a.lockstep_timeout)
            r["eval"] = lockstep_row(r)
            rows.append(r)
    view_params = {k: json.loads(v) for k, _, v in (p.partition("=") for p in a.view_param)}
    recorder_params = {k: json.loads(v) for k, _, v in (p.partition("=") for p in a.recorder_param)}
    if not a.skip_realtime:
        runs = [] if a.view_only else [(rate, a.rt_priority, False) for rate in rates for _ in range(a.repeat)]
        runs += [(rate, a.rt_priority, True) for rate in (rates if a.view else []) for _ in range(a.repeat)]
        runs += [(rate, 0, False) for rate in ([] if a.quick else a.normal_rates)]
        for rate, prio, view in runs:
            r = one_run(out, "realtime", "general", 0.0, rate, a.timeout, (a.idle, a.max_wait), prio,
                        stalls=not a.no_host_stalls, view=view, view_params=view_params, recorder_rt=a.recorder_rt,
                        recorder_params=recorder_params)
            r["eval"] = realtime_row(r)
            rows.append(r)
        if a.hold_seconds > 0 and not a.quick:
            r = one_run(out, "realtime", "general", 0.0, 250.0, a.hold_seconds, (a.idle, a.max_wait),
                        a.rt_priority, stalls=not a.no_host_stalls, hold=True, recorder_rt=a.recorder_rt,
                        recorder_params=recorder_params)
            r["eval"] = realtime_row(r)
            rows.append(r)
    # the highest rate is the default configuration's (loop nodes at SCHED_FIFO when permitted)
    rt = [r for r in rows if r["mode"] == "realtime" and r["rt_priority_asked"] == a.rt_priority
          and not r.get("view")]
    # sustained: every repeat of that rate without a dropped frame
    by_rate: dict[float, list[bool]] = {}
    for r in rt:
        by_rate.setdefault(r["camera_rate_hz"], []).append(r["eval"]["no_drop"])
    sustained = [rate for rate, ok in by_rate.items() if all(ok)]
    highest = max(sustained) if sustained else None
    all_below = highest is not None and all(all(ok) for rate, ok in by_rate.items() if rate <= highest)
    no_drop_runs = {f"{rate:g}": f"{sum(ok)} of {len(ok)}" for rate, ok in by_rate.items()}
    answered: dict[float, list[int]] = {}
    for r in rt:
        answered.setdefault(r["camera_rate_hz"], []).append(r["eval"].get("skipped", 0))
    print("runs without a dropped frame, by camera rate [Hz]: "
          + ", ".join(f"{k}: {v}" for k, v in no_drop_runs.items())
          + "; frames skipped for a newer one (not dropped, not answered), by rate: "
          + ", ".join(f"{rate:g}: {'/'.join(str(n) for n in ns)}" for rate, ns in answered.items()))
    table = markdown(rows)
    print("\n" + table)
    if rt:
        print(f"highest camera rate with no dropped frame in every run: {_f(highest, 'g')} Hz"
              f"{'' if all_below or highest is None else ' (a lower rate dropped frames)'}")
    doc = {
        "benchmark": "e2e",
        "issue": 7,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        "machine": {**machine_info(), "load_avg_1_5_15_at_start": list(load0),
                    "load_avg_1_5_15_at_end": list(os.getloadavg())},
        "quick": a.quick,
        "runs_dir": str(out.relative_to(ROOT)),
        "targets": {"lockstep": {f"noise_{k:g}": v for k, v in TARGETS["lockstep"].items()},
                    "realtime": TARGETS["realtime"]},
        "latency_definition": "image header stamp -> servo/commands answering it (matched through servo/status "
                              "stamp + identical joint velocities); log = recorder receive time, pub = DDS source "
                              "timestamp at the servo (the target's); stages: sim = stamp -> image pub, vision = "
                              "-> edges pub, servo = -> command pub",
        "highest_rate_no_drop_hz": highest,
        "runs_without_drop_by_rate": no_drop_runs,
        "runs": rows,
        "markdown": table,
    }
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    Path(a.output).write_text(json.dumps(doc, indent=1, default=float))
    print(f"wrote {a.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
