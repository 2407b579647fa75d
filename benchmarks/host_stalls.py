"""How long this machine stops running a process that wants to run: the floor under any realtime loop.

    .venv/bin/python benchmarks/host_stalls.py [--seconds 120]
    .venv/bin/python benchmarks/host_stalls.py --seconds 10 --hog-cpu 1 [--cfs-busy] [-o FILE]

One sleeper process per CPU, pinned to it, SCHED_FIFO 99 (the highest; normal scheduling where
not permitted), wakes every 2 ms on an absolute schedule and records how late it woke. Nothing of
the project runs meanwhile, so a late wake-up is the host (hypervisor, kernel, interrupts) not
running this CPU. A stall is one wake-up later than the threshold; after one, the schedule restarts
(a 20 ms stall counts once, not 20 times). Stalls on both CPUs within 1 ms of each other are
counted as one stall of the whole machine.

:class:`StallSampler` runs the same sleepers in the background of another benchmark
(``benchmarks/e2e.py`` records the stalls during each realtime run).

``--hog-cpu N`` adds a SCHED_FIFO 1 process spinning on CPU N for the whole run (and with
``--cfs-busy`` a busy loop at normal scheduling pinned there, work the spinner starves): the
sleeper of CPU N preempts the spinner, so what stops it then is the kernel limiting realtime
tasks as a class: RT throttling (``/proc/sys/kernel/sched_rt_runtime_us`` of every
``sched_rt_period_us``, -1 = off) or the fair server's reserve for normal tasks. The file's value
is recorded with the result; this script never writes it.

Prints a Markdown table and writes benchmarks/results/host_stalls.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "host_stalls.json"
PERIOD_NS = 2_000_000
THRESHOLDS_MS = (2.0, 4.0, 8.0, 16.0, 50.0)


def _spin(cpu: int, seconds: float, priority: int) -> None:
    """Spin on ``cpu`` for ``seconds`` (SCHED_FIFO ``priority``; 0 = normal scheduling)."""
    os.sched_setaffinity(0, {cpu})
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def rt_settings() -> dict[str, Any]:
    """The kernel's limits on realtime tasks as this run saw them."""
    out: dict[str, Any] = {}
    for name in ("sched_rt_runtime_us", "sched_rt_period_us"):
        with contextlib.suppress(OSError, ValueError):
            out[name] = int(Path(f"/proc/sys/kernel/{name}").read_text())
    with contextlib.suppress(OSError):
        out["kernel"] = platform.release()
    return out


def _sleeper(cpu: int, seconds: float, min_late_ns: int, stop, out: mp.Queue) -> None:
    """Wake every PERIOD_NS on CPU ``cpu`` for ``seconds`` or until ``stop`` is set; put (cpu, policy,
    wakes, stalls) on ``out``: stalls = [(due wake-up time [ns, CLOCK_MONOTONIC], lateness [ns])]."""
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
        policy = "SCHED_FIFO 99"
    except PermissionError:
        policy = "normal"
    stalls: list[tuple[int, int]] = []
    clock, sleep = time.monotonic_ns, time.sleep
    now = clock()
    end, due, wakes = now + int(seconds * 1e9), now, 0
    while now < end and (wakes % 100 or not stop.is_set()):
        due += PERIOD_NS
        wait = due - clock()
        if wait > 0:
            sleep(wait * 1e-9)
        now = clock()
        wakes += 1
        if now - due > min_late_ns:
            stalls.append((due, now - due))
            due = now  # restart the schedule after a stall
    out.put((cpu, policy, wakes, stalls))


class StallSampler:
    """The per-CPU sleepers in the background: ``start()``, then ``stop()`` -> :func:`summarise` of them."""

    def __init__(self, min_late_ms: float = 2.0, max_seconds: float = 600.0) -> None:
        self.min_late_ns = int(min_late_ms * 1e6)
        self.max_seconds = max_seconds
        self._queue: mp.Queue | None = None
        self._stop = None
        self._procs: list[mp.Process] = []
        self._t0 = 0.0

    def start(self) -> StallSampler:
        ctx = mp.get_context("fork")
        self._queue, self._stop = ctx.Queue(), ctx.Event()
        args = (self.max_seconds, self.min_late_ns, self._stop, self._queue)
        self._procs = [ctx.Process(target=_sleeper, args=(c, *args), daemon=True)
                       for c in sorted(os.sched_getaffinity(0))]
        for p in self._procs:
            p.start()
        self._t0 = time.monotonic()
        return self

    def stop(self, wait: bool = False) -> dict[str, Any]:
        """Stop the sleepers (at once, or with ``wait`` when their ``max_seconds`` are over) and summarise."""
        assert self._queue is not None and self._stop is not None
        if not wait:
            self._stop.set()
        results = [self._queue.get() for _ in self._procs]
        for p in self._procs:
            p.join()
        return summarise(results, time.monotonic() - self._t0)


def summarise(results: list[tuple[int, str, int, list[tuple[int, int]]]], seconds: float) -> dict[str, Any]:
    """Counts of stalls per threshold and per CPU, the longest ones, and whole-machine stalls."""
    per_cpu = {}
    every: list[tuple[int, int, int]] = []  # due, late, cpu
    for cpu, policy, wakes, stalls in sorted(results):
        late_ms = np.array([s[1] for s in stalls], dtype=float) / 1e6
        per_cpu[f"cpu{cpu}"] = {
            "policy": policy,
            "wakes": wakes,
            "max_ms": float(late_ms.max()) if late_ms.size else 0.0,
            "over_ms": {f"{t:g}": int(np.sum(late_ms > t)) for t in THRESHOLDS_MS},
        }
        every += [(due, late, cpu) for due, late in stalls]
    every.sort()
    # whole machine: a stall of each CPU overlapping in time (each stall spans [due, due + late])
    both = 0
    spans = {c: [(d, d + lt) for d, lt, cc in every if cc == c] for c in {e[2] for e in every}}
    if len(spans) >= 2:
        a, b = (spans[c] for c in sorted(spans)[:2])
        j = 0
        for s0, e0 in a:
            while j < len(b) and b[j][1] < s0:
                j += 1
            if j < len(b) and b[j][0] <= e0 and (min(e0, b[j][1]) - max(s0, b[j][0])) > 1_000_000:
                both += 1
    longest = sorted(every, key=lambda e: -e[1])[:10]
    t0 = every[0][0] if every else 0
    return {
        "seconds": seconds,
        "period_ms": PERIOD_NS / 1e6,
        "per_cpu": per_cpu,
        "stalls_of_both_cpus_over_1ms": both,
        "longest": [{"cpu": c, "late_ms": round(lt / 1e6, 2), "at_s": round((d - t0) / 1e9, 3)}
                    for d, lt, c in longest],
    }


def table(summary: dict[str, Any]) -> str:
    heads = " | ".join(f"> {t:g} ms" for t in THRESHOLDS_MS)
    rows = [f"| CPU | scheduling | wake-ups | stalls {heads} | longest [ms] |",
            "|---|---|---|" + "---|" * len(THRESHOLDS_MS) + "---|"]
    minutes = summary["seconds"] / 60.0
    for cpu, r in summary["per_cpu"].items():
        counts = " | ".join(f"{n} ({n / minutes:.1f}/min)" for n in r["over_ms"].values())
        rows.append(f"| {cpu} | {r['policy']} | {r['wakes']} | {counts} | {r['max_ms']:.1f} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--hog-cpu", type=int, default=-1, help="a SCHED_FIFO 1 spinner on this CPU (-1: none)")
    ap.add_argument("--cfs-busy", action="store_true", help="and a normal busy loop pinned to that CPU")
    ap.add_argument("-o", "--output", default=str(RESULTS), help="results file")
    args = ap.parse_args()
    load = os.getloadavg()
    hogs: list[mp.Process] = []
    if args.hog_cpu >= 0:
        ctx = mp.get_context("fork")
        hogs = [ctx.Process(target=_spin, args=(args.hog_cpu, args.seconds + 1.0, 1), daemon=True)]
        if args.cfs_busy:
            hogs.append(ctx.Process(target=_spin, args=(args.hog_cpu, args.seconds + 1.0, 0), daemon=True))
    sampler = StallSampler(max_seconds=args.seconds).start()
    for h in hogs:
        h.start()
    summary = sampler.stop(wait=True)
    for h in hogs:
        h.join()
    summary.update({
        "benchmark": "host_stalls",
        "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_avg_1_5_15_at_start": list(load), "load_avg_1_5_15_at_end": list(os.getloadavg())},
        "rt_limits": rt_settings(),
        "hog": {"cpu": args.hog_cpu, "priority": "SCHED_FIFO 1", "cfs_busy": args.cfs_busy} if hogs else None,
    })
    print(f"Host stalls over {args.seconds:g} s, {PERIOD_NS / 1e6:g} ms sleepers "
          f"(load average at start {load[0]:.2f}):\n")
    print(table(summary))
    print(f"\nstalls of both CPUs at once (over 1 ms): {summary['stalls_of_both_cpus_over_1ms']}")
    print("longest:", ", ".join(f"{e['late_ms']} ms (cpu{e['cpu']}, {e['at_s']} s)" for e in summary["longest"][:5]))
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
