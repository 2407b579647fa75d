"""The regression pairs of issue 19 through images, under one or more configurations.

    .venv/bin/python benchmarks/convergence_pairs.py [--config default] [--config part_ramp=4 ...]
        [--pairs A B C issue1 issue2] [--output benchmarks/results/convergence_pairs.json]

Each pair is run as one pair of ``benchmarks/convergence.py`` (:func:`convergence.run_pair`: goal
taught by showing, the in-process pipeline, the same outcome, class and tolerance), noise-free, one
after the other in this process. A ``--config`` is ``default`` or ``tracker:KEY=VALUE,...`` /
``servo:KEY=VALUE,...`` separated by ``;`` (e.g. ``tracker:part_ramp=4``). Pairs A, B, C are those
of ``tests/test_convergence_pairs.py`` (A and B are also issue 19's third and fourth pairs);
issue1 and issue2 are issue 19's first two. Prints a table and writes the rows with the CPU model,
clock, load before and after, and the commit.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import convergence as conv  # noqa: E402 (the benchmark beside this script)

RESULTS = Path(__file__).resolve().parent / "results" / "convergence_pairs.json"
PAIRS = {  # (start, goal): x, y, z [m], theta [deg]
    "A": ((-0.047, 0.014, -0.838, -29.737), (0.026, 0.098, -0.939, 7.729)),
    "B": ((0.109, -0.091, -0.778, -4.562), (-0.053, -0.104, -0.815, 16.924)),
    "C": ((0.1007, 0.13, -0.8608, 13.805), (-0.1189, 0.1404, -0.8676, -1.476)),
    "issue1": ((0.074, 0.088, -0.906, 5.183), (0.033, 0.113, -0.917, 26.347)),
    "issue2": ((-0.148, -0.038, -0.939, -17.091), (-0.131, -0.143, -0.938, 17.787)),
}


def _pose(p: tuple[float, float, float, float]) -> list[float]:
    return [p[0], p[1], p[2], math.radians(p[3])]


def parse_config(text: str) -> dict[str, dict[str, Any]]:
    """'default' or 'tracker:k=v,k=v;servo:k=v' -> {"tracker": {...}, "servo": {...}}."""
    out: dict[str, dict[str, Any]] = {"tracker": {}, "servo": {}}
    if text == "default":
        return out
    for part in text.split(";"):
        where, _, kvs = part.partition(":")
        if where not in out:
            raise SystemExit(f"config part {part!r}: expected tracker:... or servo:...")
        out[where].update(conv._setting(kv) for kv in kvs.split(",") if kv)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", action="append", default=None, help="default, or tracker:KEY=VALUE,...;servo:...")
    ap.add_argument("--pairs", nargs="+", default=list(PAIRS), choices=list(PAIRS))
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--wall-timeout", type=float, default=300.0)
    ap.add_argument("--output", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    configs = args.config or ["default"]
    results: dict[str, Any] = json.loads(args.output.read_text()) if args.output.exists() else {}
    before = conv.machine()
    print(f"# Regression pairs ({before['cpu_model']}, {before['cpu_mhz']} MHz, commit {before['commit']}, "
          f"load {before['load_average'][0]:.1f})\n")
    print("| config | pair | outcome | class | mm | deg | level | floor | rough | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for text in configs:
        cfg = parse_config(text)
        rows = []
        for name in args.pairs:
            start, goal = PAIRS[name]
            task = {"index": name, "start": _pose(start), "goal": _pose(goal), "noise": 0.0,
                    "duration": args.duration, "wall_timeout": args.wall_timeout, **cfg}
            t0 = time.perf_counter()
            row = conv.run_pair(task)
            row.setdefault("wall_s", time.perf_counter() - t0)
            rows.append(row)
            st = row.get("outcome_stats") or {}
            print(f"| {text} | {name} | {row['outcome']} | {row['cls']} | {conv._num(row.get('position_error_mm'))} "
                  f"| {conv._num(row.get('theta_error_deg'))} | {_sci(st.get('level'))} | {_sci(st.get('floor'))} "
                  f"| {_sci(st.get('rough'))} | {row['wall_s']:.0f} |", flush=True)
        results[text] = {"machine": before, "load_average_after": list(os.getloadavg()), "settings": cfg,
                         "runs": rows}
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=1, default=_plain) + "\n")
    print(f"\nload after {os.getloadavg()[0]:.1f}; written {args.output}")
    return 0


def _sci(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2e}"


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v))


if __name__ == "__main__":
    sys.exit(main())
