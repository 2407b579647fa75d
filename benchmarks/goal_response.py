"""How faithfully the tracked edges follow the pose at each goal: the law's one-frame estimate of a
known pose offset, through images, noise-free.

    .venv/bin/python benchmarks/goal_response.py [--pairs 200] [--seed 1] [--indices K ...] [--first N]
        [--scales 1 5] [--workers 2] [--tracker KEY=VALUE ...]
        [--servo KEY=VALUE ...] [--world-seed N [--k1 K]] [--goal X Y Z THETA_DEG ...]
        [--against benchmarks/results/convergence_....json ...]

Near its goal the law V = -lambda N+ e (seed eq. 47) is one Gauss-Newton step: V / lambda is the
pose correction it asks for, and with ideal features it is minus the pose's offset from the goal
(to first order). Through images it is that only as far as the tracked lines follow the pose. For
each pair of :func:`par4_servo.ideal_loop.random_pairs` (the pairs of ``benchmarks/convergence.py``)
the goal is taught noise-free (:func:`par4_bringup.pipeline.teach_goal`), then the pipeline is
placed at the goal offset along one pose coordinate (x, y, z, theta) by ``scale`` times the
convergence benchmark's tolerance (0.1 mm, 0.01 deg), on each side, and tracks that image to its
fixed point (3 frames, as the teaching does). Recorded per offset: the *response*, the asked
correction along that coordinate over minus the offset (1: the image sees the offset as it is; 0:
not at all; negative: the law would move away from the goal), and the cross-talk into the other
coordinates in tolerance units (``asked_tol``: the whole correction; ``theta_from_position_tol``: the
largest rotation asked for a position offset, the position error the image takes for a rotation), and
``image_motion_px``: per coordinate, how far one tolerance moves a true edge at its leg's image ends
(the model's geometry alone: what the tracker has to resolve).

A goal whose rotation response at the tolerance is far from 1 cannot be held within it: the
tracked lines there are not a smooth function of the pose at that scale (docs/results.md, "Why the
runs through images stop short"). With ``--against`` (convergence results files of the same pairs,
noise-free) each goal gets its run's class, and the table groups the goals by their worst rotation
response. ``--world-seed`` draws the robot and camera as ``par4 world`` does (the goals are taught in
that world, the offsets are the world's, the vision and the servo stay on the model), and ``--goal``
gives the goals instead of the pairs'. Writes ``benchmarks/results/goal_response.json`` (or
``--output``) with the CPU, load and commit.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from convergence import TOLERANCE, _setting, add_pair_arguments, machine, pair_indices  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "goal_response.json"
COORDS = ("x", "y", "z", "theta")
TRACK_FRAMES = 3  # the same image tracked to the tracker's fixed point, as teach_goal does


def tolerance_units() -> np.ndarray:
    """(4,) one tolerance of each pose coordinate [m, m, m, rad] (the noise-free convergence tolerance)."""
    mm, deg = TOLERANCE[0.0]
    return np.array([mm * 1e-3] * 3 + [math.radians(deg)])


def asked_correction(loop: Any) -> np.ndarray | None:
    """V / lambda [m, rad] of the last of TRACK_FRAMES frames on the same image (None: no command)."""
    out = None
    for _ in range(TRACK_FRAMES):
        _q, _edges, out = loop.frame()
    if out is None or not out.gain > 0.0:
        return None
    return np.asarray(out.twist, dtype=float) / out.gain


def edge_end_motion_px(params: Any, X_goal: np.ndarray, dX: np.ndarray) -> float:
    """The largest motion [px] of a true edge at its leg's image ends when the pose moves from
    ``X_goal`` by ``dX`` (the robot's IGM, the model's edges): how much the image itself changes."""
    from par4_description.geometry import igm
    from par4_description.lines import model_edges

    X1 = X_goal + dX
    m0 = model_edges(params, igm(params.robot, X_goal), X_goal)
    m1 = model_edges(params, igm(params.robot, X1), X1)
    n0 = m0.n_p / np.linalg.norm(m0.n_p[..., :2], axis=-1, keepdims=True)
    n1 = m1.n_p / np.linalg.norm(m1.n_p[..., :2], axis=-1, keepdims=True)
    ends = np.asarray(m0.end_pixels, dtype=float)[:, None]  # (4, 1, 2, 2): each leg's two ends, for both edges
    feet = ends - (np.einsum("ijkc,ijc->ijk", ends, n0[..., :2]) + n0[..., 2:3])[..., None] * n0[:, :, None, :2]
    moved = np.abs(np.einsum("ijkc,ijc->ijk", feet, n1[..., :2]) + n1[..., 2:3])
    visible = np.asarray(m0.visible, dtype=bool)
    return float(moved[visible].max()) if visible.any() else 0.0


def measure_goal(task: dict[str, Any]) -> dict[str, Any]:
    """One pair's goal: taught, then each offset's response (in a worker process)."""
    from par4_bringup.pipeline import Pipeline, PipelineConfig, teach_goal
    from par4_description.params import load_params
    from par4_servo.ideal_loop import random_pairs

    params = load_params()
    k = task["index"]
    if task.get("goal") is not None:
        X_goal = np.array([*task["goal"][:3], math.radians(task["goal"][3])])
    else:
        X_goal = np.asarray(random_pairs(params, task["pairs"], task["seed"])[k][1], dtype=float)
    world = params
    if task.get("world_seed") is not None:
        from par4_description.world import WorldMagnitudes, draw_world

        world = draw_world(params, task["world_seed"], WorldMagnitudes(k1=task["k1"]))
    row: dict[str, Any] = {"index": k, "goal": [*map(float, X_goal[:3]), math.degrees(float(X_goal[3]))]}
    try:
        goal = teach_goal(world, params, X_goal, 0.0, tracker=task["tracker"])
    except ValueError as exc:
        row["error"] = str(exc)[:200]
        return row
    unit = tolerance_units()
    row["image_motion_px"] = {COORDS[c]: edge_end_motion_px(world, X_goal, np.eye(4)[c] * unit[c]) for c in range(4)}
    offsets = []
    for scale in task["scales"]:
        for c in range(4):
            for sign in (1.0, -1.0):
                dX = np.zeros(4)
                dX[c] = sign * scale * unit[c]
                try:
                    V = asked_correction(Pipeline(params, X_goal + dX, goal, world=world,
                                                   config=PipelineConfig(tracker=dict(task["tracker"]),
                                                                         servo=dict(task["servo"]))))
                except ValueError as exc:  # a pose the renderer refuses
                    offsets.append({"coord": COORDS[c], "scale": scale, "sign": sign, "error": str(exc)[:120]})
                    continue
                entry: dict[str, Any] = {"coord": COORDS[c], "scale": scale, "sign": sign}
                if V is None:
                    entry["error"] = "no command"
                else:
                    entry["response"] = float(-V[c] / dX[c])
                    entry["asked_tol"] = [float(v) for v in V / unit]
                    entry["cross_tol"] = float(np.max(np.abs(np.delete(V / unit, c))))
                offsets.append(entry)
    row["offsets"] = offsets
    rot = [o["response"] for o in offsets if o["coord"] == "theta" and o["scale"] == min(task["scales"])
           and "response" in o]
    if len(rot) == 2:
        row["theta_response_worst"] = float(min(rot, key=lambda r: -abs(r - 1.0)))
    seen_as_rotation = [abs(o["asked_tol"][3]) for o in offsets if o["coord"] != "theta"
                        and o["scale"] == min(task["scales"]) and "asked_tol" in o]
    if seen_as_rotation:
        row["theta_from_position_tol"] = float(max(seen_as_rotation))
    return row


def run_classes(paths: list[str]) -> dict[int, str]:
    """pair index -> class of its noise-free run in convergence results files (later files win)."""
    out: dict[int, str] = {}
    for path in paths:
        data = json.loads(Path(path).read_text())
        for label in data.values():
            block = label.get("noise 0") if isinstance(label, dict) else None
            for r in (block or {}).get("runs", []):
                out[r["index"]] = r["cls"]
    return out


RESPONSE_BANDS = (("0.7-1.3", lambda r: 0.7 <= r <= 1.3), ("0.4-2, not above", lambda r: 0.4 <= r <= 2.0),
                  ("outside 0.4-2 or negative", lambda r: True))
CROSS_BANDS = (("below 1", lambda r: r < 1.0), ("1-3", lambda r: r < 3.0), ("3 and more", lambda r: True))
MOTION_BANDS = (("below 0.003", lambda r: r < 0.003), ("0.003-0.006", lambda r: r < 0.006),
                ("0.006 and more", lambda r: True))


def table(rows: list[dict[str, Any]], classes: dict[int, str], value: Callable[[dict[str, Any]], float | None],
          title: str, bands: tuple = RESPONSE_BANDS) -> str:
    """Goals grouped by ``value(row)`` (the first band whose test passes; None: left out), with their
    runs' classes."""
    lines = [f"| {title} | goals | reached in the convergence run | off target | stall | other failures |",
             "|---|---|---|---|---|---|"]
    groups: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in bands}
    for r in rows:
        v = value(r)
        if v is not None:
            groups[next(name for name, test in bands if test(v))].append(r)
    for name, sel in groups.items():
        if not sel:
            continue
        cls = [classes[r["index"]] for r in sel if r["index"] in classes]
        if cls:
            reached = sum(c == "reached" for c in cls)
            off = sum(c == "off target" for c in cls)
            stall = sum(c == "stall" for c in cls)
            cells = f"{reached} of {len(cls)} | {off} | {stall} | {len(cls) - reached - off - stall}"
        else:
            cells = "- | - | - | -"
        lines.append(f"| {name} | {len(sel)} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_pair_arguments(ap)
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 5.0],
                    help="offsets in tolerance units (0.1 mm, 0.01 deg); the table uses the smallest")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--against", nargs="*", default=[], help="benchmarks/convergence.py results files, noise-free")
    ap.add_argument("--tracker", nargs="+", default=[], metavar="KEY=VALUE",
                    help="tracker settings for the vision (e.g. part_ramp=4), the node's tracker.<KEY>")
    ap.add_argument("--servo", nargs="+", default=[], metavar="KEY=VALUE",
                    help="servo parameters (e.g. edge_weighting=true), the servo node's names")
    ap.add_argument("--world-seed", type=int, default=None, metavar="N",
                    help="the robot and camera drawn as `par4 world --seed N` does (the goals taught in that "
                         "world, the vision and the servo on the model), as benchmarks/robustness.py's worlds")
    ap.add_argument("--k1", type=float, default=0.05, help="with --world-seed: the k1 magnitude (0: no lens)")
    ap.add_argument("--goal", type=float, nargs=4, action="append", default=None, metavar=("X", "Y", "Z", "THETA"),
                    help="a goal [m, m, m, deg] instead of the pairs' goals (repeatable; index = its place)")
    ap.add_argument("--output", default=str(RESULTS))
    args = ap.parse_args(argv)
    indices = pair_indices(args) if args.goal is None else list(range(len(args.goal)))
    tracker = dict(_setting(kv) for kv in args.tracker)
    tasks = [{"index": k, "pairs": args.pairs, "seed": args.seed, "scales": sorted(args.scales), "tracker": tracker,
              "servo": dict(_setting(kv) for kv in args.servo), "goal": None if args.goal is None else args.goal[k],
              "world_seed": args.world_seed, "k1": args.k1} for k in indices]
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = sorted(pool.imap_unordered(measure_goal, tasks), key=lambda r: r["index"])
    classes = run_classes(args.against)
    for r in rows:
        if r["index"] in classes:
            r["cls"] = classes[r["index"]]
    print(table(rows, classes, lambda r: r.get("theta_response_worst"),
                "worst rotation response at the smallest offset (both sides)"))
    print()
    print(table(rows, classes, lambda r: r.get("theta_from_position_tol"),
                "largest rotation asked for a position offset [tolerances]", CROSS_BANDS))
    print()
    print(table(rows, classes, lambda r: r["image_motion_px"]["theta"] if "theta_response_worst" in r else None,
                "largest motion of a true edge end for 0.01 deg [px]", MOTION_BANDS))
    Path(args.output).write_text(json.dumps({"machine": machine(), "settings": vars(args), "runs": rows}, indent=1))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
