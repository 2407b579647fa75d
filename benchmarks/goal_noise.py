"""How well the image sees each goal under noise: the robot held still at the goal, the loop's
rotation correction frame after frame.

    .venv/bin/python benchmarks/goal_noise.py [--pairs 200] [--seed 1] [--indices K ...] [--first N]
        [--noise 8] [--frames 500] [--workers 2] [--against benchmarks/results/convergence_....json]

For each pair of :func:`par4_servo.ideal_loop.random_pairs` (the pairs of
``benchmarks/convergence.py``) the goal is taught as there (:func:`par4_bringup.pipeline.teach_goal`,
the same noise), then the pipeline starts *at* the goal and is held there (zero velocity
integrated) for ``--frames`` frames. Each frame's law asks for a pose correction V / lambda; its
rotation part is what one frame's noise is worth in rotation. Recorded per pair:

- ``rot_noise_deg``: its standard deviation over the frames, and a robust one (1.4826 MAD);
- ``rot_bias_deg``: its mean (what the taught goal is off by as the loop sees it, plus the mean's
  own noise ``rot_noise_deg / sqrt(frames)``);
- ``rot_sensitivity``: sqrt of the rotation entry of (L^T L)^-1, L the goal's interaction matrix
  (``Goal.L_camera``): the rotation's standard deviation per unit of white feature noise, from
  the geometry alone [deg].

With ``--against`` (a ``benchmarks/convergence.py`` results file of the same pairs and noise) each
pair gets that run's outcome, and the table groups the pairs by ``rot_noise_deg``.
Writes ``benchmarks/results/goal_noise.json`` (or ``--output``) with the CPU model, load and commit.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from convergence import add_pair_arguments, machine, pair_indices  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "goal_noise.json"


def measure_goal(task: dict[str, Any]) -> dict[str, Any]:
    """One pair's goal: taught, then held at for ``frames`` frames (in a worker process)."""
    from par4_bringup.pipeline import Pipeline, PipelineConfig, teach_goal
    from par4_description.params import load_params
    from par4_servo.ideal_loop import random_pairs

    params = load_params()
    k, noise = task["index"], task["noise"]
    _start, X_goal = random_pairs(params, task["pairs"], task["seed"])[k]
    row: dict[str, Any] = {"index": k, "goal": [*map(float, X_goal[:3]), math.degrees(float(X_goal[3]))]}
    try:
        goal = teach_goal(params, params, X_goal, noise)
    except ValueError as exc:
        row["error"] = str(exc)[:200]
        return row
    L = np.asarray(goal.L_camera, dtype=float).reshape(-1, 4)
    row["rot_sensitivity"] = math.degrees(math.sqrt(float(np.linalg.inv(L.T @ L)[3, 3])))
    loop = Pipeline(params, X_goal, goal, config=PipelineConfig(noise=noise))
    rot = []
    for _ in range(task["frames"]):
        _q, _edges, out = loop.frame()
        if out.gain > 0.0:
            rot.append(math.degrees(float(out.twist[3]) / out.gain))
        loop.advance(np.zeros(4))
    r = np.asarray(rot)
    row.update(frames=int(r.size))
    if r.size:
        robust = 1.4826 * np.median(np.abs(r - np.median(r)))
        row.update(rot_noise_deg=float(r.std()), rot_noise_robust_deg=float(robust), rot_bias_deg=float(r.mean()))
    return row


def outcomes(path: str | None, noise: float) -> dict[int, bool]:
    """pair index -> whether that convergence run was reached (servo and pose), from a results file."""
    if not path:
        return {}
    data = json.loads(Path(path).read_text())
    out: dict[int, bool] = {}
    for label in data.values():
        for key, block in label.items():
            if key == f"noise {noise:g}":
                for r in block["runs"]:
                    out[r["index"]] = r["cls"] == "reached"
    return out


def table(rows: list[dict[str, Any]], reached: dict[int, bool]) -> str:
    bands = ((0.0, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, math.inf))
    lines = ["| per-frame rotation noise at the goal [deg] | goals | reached in the convergence run | "
             "median rotation sensitivity [deg per unit] | median |bias| [deg] |", "|---|---|---|---|---|"]
    for lo, hi in bands:
        sel = [r for r in rows if "rot_noise_deg" in r and lo <= r["rot_noise_deg"] < hi]
        if not sel:
            continue
        known = [reached[r["index"]] for r in sel if r["index"] in reached]
        share = f"{sum(known)} of {len(known)}" if known else "-"
        sens = float(np.median([r["rot_sensitivity"] for r in sel]))
        bias = float(np.median([abs(r["rot_bias_deg"]) for r in sel]))
        lines.append(f"| {lo:g}-{hi:g} | {len(sel)} | {share} | {sens:.0f} | {bias:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_pair_arguments(ap)
    ap.add_argument("--noise", type=float, default=8.0)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--against", default=None, help="a benchmarks/convergence.py results file of the same pairs")
    ap.add_argument("--output", default=str(RESULTS))
    args = ap.parse_args(argv)
    indices = pair_indices(args)
    tasks = [{"index": k, "pairs": args.pairs, "seed": args.seed, "noise": args.noise, "frames": args.frames}
             for k in indices]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = sorted(pool.imap_unordered(measure_goal, tasks), key=lambda r: r["index"])
    reached = outcomes(args.against, args.noise)
    for r in rows:
        if r["index"] in reached:
            r["reached"] = reached[r["index"]]
    text = table(rows, reached)
    print(text)
    Path(args.output).write_text(json.dumps({"machine": machine(), "settings": vars(args), "runs": rows}, indent=1))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
