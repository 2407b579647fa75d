"""CPU each node's process takes while the realtime loop runs (issue 18), from ``/proc/<pid>/stat``.

    .venv/bin/python benchmarks/node_cpu.py [--rates 100 250] [--seconds 12] [--repeat 1]

A node's per-frame path (``benchmarks/frame_cost.py``, thread CPU) is not what its process costs:
the middleware's threads, rclpy's takes and wake-ups, the joint states at twice the camera rate,
the timers and the publishes are not in it. Here each realtime run (``par4 demo --mode realtime``,
general scenario, the loop holding at the goal once there, nodes at SCHED_FIFO where permitted) is
sampled every 0.25 s: utime + stime of every process below this one, by node, over the window from
``--warmup`` seconds after the three loop nodes run until the first of them stops. Reported: the
share of one core each node took, and that share divided by the camera rate (ms of CPU per frame).

Run it with another checkout's venv (``/other/.venv/bin/python benchmarks/node_cpu.py``) to measure
that code: the nodes are the ones the interpreter imports. Writes benchmarks/results/node_cpu.json
(``--output``), with the CPU model, clock, load and the measured tree's commit.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
NODES = ("sim_node", "vision_node", "servo_node", "recorder_node", "view_node")
LOOP = ("sim_node", "vision_node", "servo_node")
TICK = os.sysconf("SC_CLK_TCK")


def _stat(pid: int) -> tuple[int, int] | None:
    """(ppid, utime + stime [ticks]) of a process, None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            raw = f.read()
    except OSError:
        return None
    rest = raw[raw.rfind(b")") + 2:].split()  # after "pid (comm) ": state is field 3
    return int(rest[1]), int(rest[11]) + int(rest[12])


def _node_of(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:
        return None
    for a in argv[:3]:  # the interpreter, then the node's entry point
        name = os.path.basename(a.decode(errors="replace"))
        if name in NODES:
            return name
    return None


class NodeCpu:
    """Samples the CPU time of the node processes below ``root`` (default: this process) in a thread."""

    def __init__(self, root: int | None = None, period: float = 0.25, warmup: float = 3.0) -> None:
        self.root, self.period, self.warmup = root or os.getpid(), period, warmup
        self.samples: list[tuple[float, dict[str, int]]] = []  # (time, node -> ticks); one process per node
        self._names: dict[int, str | None] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> NodeCpu:
        self._thread.start()
        return self

    def _sample(self) -> dict[str, int]:
        stats = {}
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                s = _stat(int(entry))
                if s is not None:
                    stats[int(entry)] = s
        out: dict[str, int] = {}
        for pid, (_, ticks) in stats.items():
            p, depth = pid, 0
            while p in stats and p != self.root and depth < 12:  # an ancestor is the root: ours
                p, depth = stats[p][0], depth + 1
            if p != self.root or pid == self.root:
                continue
            if pid not in self._names:
                self._names[pid] = _node_of(pid)
            name = self._names[pid]
            if name is not None:
                out[name] = out.get(name, 0) + ticks
        return out

    def _run(self) -> None:
        # below the loop's processes: the sampler must not take their CPU
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        while not self._stop.is_set():
            self.samples.append((time.monotonic(), self._sample()))
            self._stop.wait(self.period)

    def stop(self) -> dict[str, Any]:
        """{node: share of one core} over the loop's window, and the window [s]."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        running = [(t, s) for t, s in self.samples if all(n in s for n in LOOP)]
        if not running:
            return {"window_s": 0.0, "cpu_share": {}}
        t_start = running[0][0] + self.warmup
        window = [(t, s) for t, s in running if t >= t_start]
        # the last sample before a loop node stopped: its ticks no longer grow once it is gone
        if len(window) < 2:
            return {"window_s": 0.0, "cpu_share": {}}
        (t0, a), (t1, b) = window[0], window[-1]
        share = {n: (b[n] - a[n]) / TICK / (t1 - t0) for n in b if n in a}
        return {"window_s": t1 - t0, "cpu_share": share, "total_cores": sum(share.values())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[100.0, 250.0])
    ap.add_argument("--seconds", type=float, default=12.0, help="length of each run [s]")
    ap.add_argument("--warmup", type=float, default=3.0, help="left out after the loop nodes start [s]")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "results" / "node_cpu.json"))
    a = ap.parse_args(argv)
    import par4_bringup
    from par4_bringup.demo import DemoConfig, run_demo
    from par4_bringup.doctor import machine_info, source_commit
    from par4_bringup.node_logs import node_log_counts

    tree = Path(par4_bringup.__file__).resolve().parents[4]
    out = ROOT / "runs" / "bench" / f"node_cpu-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    m = machine_info()
    print(f"node_cpu: {m['cpu_model']} ({m['cpu_mhz']} MHz, {m['cores']} cores), load {m['load_average']}, "
          f"tree {tree} at {source_commit(tree)}", flush=True)
    rows = []
    for rate in a.rates:
        for _ in range(a.repeat):
            load = os.getloadavg()
            sampler = NodeCpu(warmup=a.warmup).start()
            cfg = DemoConfig(scenario="general", mode="realtime", camera_rate=rate, timeout=a.seconds,
                             output=str(out), quiet=True, stop_at_goal=False)
            try:
                res = run_demo(cfg)
            finally:
                cpu = sampler.stop()
            counts = node_log_counts(Path(res.run_dir) / "logs")
            row = {"camera_rate_hz": rate, "load_avg_at_start": list(load), **cpu,
                   "ms_per_frame": {n: 1e3 * v / rate for n, v in cpu["cpu_share"].items()},
                   "node_counts": counts, "outcome": res.outcome, "position_error_mm": res.position_error_mm,
                   "run_dir": str(res.run_dir)}
            rows.append(row)
            shares = ", ".join(f"{n.removesuffix('_node')} {100 * v:.0f} %" for n, v in cpu["cpu_share"].items())
            print(f"  {rate:g} Hz: {shares} (of a core, {cpu['window_s']:.1f} s window; "
                  f"{cpu.get('total_cores', 0):.2f} cores), load {load[0]:.2f}; {res.outcome}", flush=True)
    doc = {"benchmark": "node_cpu", "issue": 18, "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
           "machine": {**machine_info(), "load_avg_at_end": list(os.getloadavg())},
           "tree": str(tree), "commit": source_commit(tree), "runs": rows}
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    Path(a.output).write_text(json.dumps(doc, indent=1, default=float))
    print(f"wrote {a.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
