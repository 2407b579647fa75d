"""How much CPU the live view and the recorder get while a realtime demo runs, and how long they
wait for it: what docs/results.md's "The live view at 100 Hz" quotes beside ``e2e.py --view``.

    .venv/bin/python benchmarks/view_sched.py watch OUT.jsonl SECONDS   # beside a run, nice 5
    .venv/bin/python benchmarks/view_sched.py report OUT.jsonl

``watch`` samples once a second the machine's ``/proc/stat`` and, for every process of
view_node, recorder_node, sim_node, vision_node and servo_node, the sum over its threads of
``/proc/<pid>/task/<tid>/schedstat`` (time on a CPU, time waiting in a run queue). ``report``
prints, per process lifetime (its first sample left out: start-up), CPU and run-queue wait in %
of the wall time (summed over threads: a process of 4 threads may wait 400 %), and the machine's
idle share over the same samples.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

NAMES = ("view_node", "recorder_node", "sim_node", "vision_node", "servo_node")


def processes() -> dict[str, tuple[int, int]]:
    out = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[:2]
        except OSError:
            continue
        name = next((n for n in NAMES if any(c.endswith(n.encode()) for c in cmd)), None)
        if name is None:
            continue
        run = wait = 0
        try:
            for tid in os.listdir(f"/proc/{pid}/task"):
                a, b, _ = Path(f"/proc/{pid}/task/{tid}/schedstat").read_text().split()
                run, wait = run + int(a), wait + int(b)
        except OSError:  # ended meanwhile
            continue
        out[f"{name}:{pid}"] = (run, wait)
    return out


def watch(path: str, seconds: float) -> None:
    end = time.time() + seconds
    with open(path, "w") as f:
        while time.time() < end:
            cpu = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
            f.write(json.dumps({"t": time.time(), "cpu": cpu, "procs": processes(), "load": os.getloadavg()}) + "\n")
            f.flush()
            time.sleep(1.0)


def report(path: str) -> None:
    rows = [json.loads(line) for line in Path(path).read_text().splitlines()]
    life: dict[str, list] = {}
    for i, r in enumerate(rows):
        for k, v in r["procs"].items():
            life.setdefault(k, []).append((i, r["t"], v))
    for k, s in sorted(life.items(), key=lambda kv: kv[1][0][1]):
        if len(s) < 4:
            continue
        (i0, t0, (r0, w0)), (i1, t1, (r1, w1)) = s[1], s[-1]
        d = [y - x for x, y in zip(rows[i0]["cpu"], rows[i1]["cpu"], strict=True)]
        dt = t1 - t0
        print(f"{k:22s} {dt:5.1f} s  cpu {100 * (r1 - r0) / 1e9 / dt:5.1f} %  run-queue wait "
              f"{100 * (w1 - w0) / 1e9 / dt:5.1f} %  machine idle {100 * (d[3] + d[4]) / max(sum(d), 1):4.1f} %")


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "watch":
        watch(sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 600.0)
    elif len(sys.argv) == 3 and sys.argv[1] == "report":
        report(sys.argv[2])
    else:
        sys.exit(__doc__)
