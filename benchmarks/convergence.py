"""Convergence domain through images: random (start, goal) pairs in lockstep, each run classified.

    .venv/bin/python benchmarks/convergence.py [--pairs 200] [--seed 1] [--noise 0 8] [--workers 2]
        [--label before] [--check-nodes 3] [--ideal] [--indices K ...] [--tracker KEY=VALUE ...]
        [--servo KEY=VALUE ...]

Each pair: the goal is taught by showing (:func:`par4_bringup.pipeline.teach_goal`), the loop runs
in one process (:func:`par4_bringup.pipeline.run_pipeline`: the nodes' cores and defaults, the
servo's outcome monitor, the demo's stopping rules) for at most ``--duration`` s of simulated time
and ``--wall-timeout`` s of wall time. A pair is *reached* when the servo ends converged or
settled and the true pose is within the tolerance (0.1 mm / 0.01 deg noise-free, 0.5 mm / 0.05 deg
with noise). Every other run gets flags and one class (:func:`classify`, the first flag in this
order): goal not taught (leg 1 or 4 not found in the goal image: x_e cannot be measured there, the
goal is outside the domain; a goal without leg 2 or 3 is taught with the other legs), off target
(the servo said converged or settled but the pose is outside
the tolerance), wrong lock (refused as inconsistent with the joints, or a final edge more than 1 px
from the true one), lost legs, joint limit, singularity, stall, left the workspace (at some frame),
held, timeout.
``--ideal``: the same pairs with ideal features (:func:`par4_servo.ideal_loop.run_ideal_loop`, the
default servo configuration), the domain of ``benchmarks/servo.py``. ``--check-nodes N``: the
first N pairs also through ``par4 demo`` (four processes, lockstep), outcome and final pose error
beside the pipeline's.

Prints Markdown tables and merges its results into benchmarks/results/convergence.json (or
``--output``) under ``<label>/noise <sigma>`` (with the CPU model, load and the commit), rewritten
after every run (``"complete": false`` until the last). Each worker compiles or loads the kernels
before its first run starts its wall-clock limit.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "convergence.json"
ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = {0.0: (0.1, 0.01)}  # noise sigma -> (mm, deg); any other sigma: NOISY_TOLERANCE
NOISY_TOLERANCE = (0.5, 0.05)
WRONG_LOCK_PX = 1.0  # a valid edge farther than this from the true line (at its end points) is on something else
# A run's class: the first of its flags in this order (the outcome first, then the likeliest cause)
CLASSES = ("reached", "goal not taught", "off target", "wrong lock", "lost legs", "joint limit", "singularity",
           "stall", "left the workspace", "held", "timeout", "failed")


def tolerance(noise: float) -> tuple[float, float]:
    return TOLERANCE.get(float(noise), NOISY_TOLERANCE)


def _pose_deg(X: np.ndarray) -> list[float]:
    return [round(float(X[0]), 6), round(float(X[1]), 6), round(float(X[2]), 6), round(math.degrees(float(X[3])), 4)]


def edge_offsets_px(world, q: np.ndarray, X: np.ndarray, edges) -> np.ndarray:
    """(4, 2) largest distance [px] of each valid tracked edge's end points from the true edge (NaN: invalid)."""
    from par4_description.lines import model_edges

    me = model_edges(world, q, X)
    out = np.full((4, 2), np.nan)
    for i in range(4):
        for j in range(2):
            if not edges.valid[i, j]:
                continue
            p = me.n_p[i, j] / np.linalg.norm(me.n_p[i, j, :2])
            ends = np.asarray(edges.segments[i, j], dtype=float)  # (2, 2) [px]
            out[i, j] = float(np.max(np.abs(ends @ p[:2] + p[2])))
    return out


def classify(run, world, reached: bool, off_px: np.ndarray | None, goal_edges: int = 8) -> tuple[str, list[str]]:
    """(class, every flag that holds) of one pipeline run (see the module docstring); goal_edges: the
    edges s* has (a goal taught without a leg: that leg's edges are not missed)."""
    from par4_description.geometry import in_workspace
    from par4_sim.simulation import SimStatus

    if reached:
        return "reached", []
    flags: list[str] = []
    text = " ".join(run.reasons).lower() + " " + run.reason.lower()
    if any(not in_workspace(world, X) for X in run.X):
        flags.append("left the workspace")
    if (run.sim_status is not None and (run.sim_status == int(SimStatus.JOINT_LIMIT)).any()) or "joint limit" in text:
        flags.append("joint limit")
    if "at a singularity" in text or "fgm" in text:
        flags.append("singularity")
    last = run.t >= run.t[-1] - 1.0
    if (run.valid[last].sum(axis=1) < goal_edges).mean() > 0.5 or "rank < 4" in text or "not measured" in text:
        flags.append("lost legs")
    if (off_px is not None and np.nanmax(np.nan_to_num(off_px, nan=0.0)) > WRONG_LOCK_PX) \
            or "inconsistent with the joints" in run.reason.lower():
        flags.append("wrong lock")
    if run.outcome == "stalled":
        flags.append("stall")
    if run.outcome == "held":
        flags.append("held")
    if run.outcome == "timeout":
        flags.append("timeout")
    if run.outcome in ("converged", "settled"):
        flags.append("off target")
    if run.outcome.startswith("failed"):
        flags.append("failed")
    return primary(flags), flags


def primary(flags: list[str]) -> str:
    """The class of a run from its flags (the first in CLASSES)."""
    if not flags:
        return "reached"
    order = {c: k for k, c in enumerate(CLASSES)}
    return min(flags, key=lambda f: order.get(f, len(order)))


class _WallTimeoutError(Exception):
    pass


def _alarm(*_: Any) -> None:
    raise _WallTimeoutError


_WARM = [False]  # this worker has compiled or loaded the kernels


def _warm_up(params) -> None:
    """Compile or load the renderer's and the tracker's kernels once per worker, outside the
    wall-clock limit of a run (with an empty numba cache this takes minutes on a loaded machine)."""
    from par4_bringup.pipeline import make_tracker
    from par4_sim.render import Renderer, RenderOptions
    from par4_sim.simulation import SimConfig, Simulation

    sim = Simulation(params, params.start_pose, SimConfig())
    make_tracker(params).track(Renderer(params, RenderOptions()).render(sim.q, sim.X).image)
    _WARM[0] = True


def run_pair(task: dict[str, Any]) -> dict[str, Any]:
    """One pair through the pipeline (in a worker process)."""
    from par4_bringup.outcome_watch import REACHED
    from par4_bringup.pipeline import PipelineConfig, run_pipeline, teach_goal
    from par4_description.params import load_params

    params = load_params()
    if not _WARM[0]:
        _warm_up(params)
    X0, Xg = np.array(task["start"]), np.array(task["goal"])
    noise, (tol_mm, tol_deg) = task["noise"], tolerance(task["noise"])
    row: dict[str, Any] = {"index": task["index"], "start": _pose_deg(X0), "goal": _pose_deg(Xg), "noise": noise}
    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(int(task["wall_timeout"]))
    try:
        try:
            goal = teach_goal(params, params, Xg, noise, tracker=task.get("tracker"))
        except ValueError as exc:
            row.update(outcome="goal not taught", reason=str(exc)[:200], cls="goal not taught",
                       flags=["goal not taught"], position_error_mm=None, theta_error_deg=None)
            return row
        run = run_pipeline(params, X0, goal, config=PipelineConfig(noise=noise, duration=task["duration"],
                                                                   tracker=dict(task.get("tracker") or {}),
                                                                   servo=dict(task.get("servo") or {})))
    except _WallTimeoutError:
        row.update(outcome="timeout", reason=f"wall-clock limit {task['wall_timeout']} s", cls="timeout",
                   flags=["timeout"], position_error_mm=None, theta_error_deg=None,
                   wall_s=time.perf_counter() - t0)
        return row
    finally:
        signal.alarm(0)
    pos, th = run.pose_error(Xg)
    pos_mm, th_deg = pos * 1e3, math.degrees(th)
    reached = run.outcome in REACHED and pos_mm < tol_mm and th_deg < tol_deg
    off = None
    if run.edges_final is not None and run.q_final is not None:
        try:
            off = edge_offsets_px(params, run.q_final, run.X_final, run.edges_final)
        except ValueError:
            off = None
    cls, flags = classify(run, params, reached, off, int(np.asarray(goal.edges.valid).sum()))
    row.update(outcome=run.outcome, reason=run.reason[:300], cls=cls, flags=flags, position_error_mm=pos_mm,
               theta_error_deg=th_deg, within_tolerance=bool(pos_mm < tol_mm and th_deg < tol_deg),
               sim_time_s=float(run.t[-1]), frames=int(run.t.size), final_error_norm=float(run.error_norm[-1]),
               max_edge_offset_px=None if off is None else float(np.nanmax(np.nan_to_num(off, nan=0.0))),
               outcome_stats=run.outcome_stats, wall_s=time.perf_counter() - t0)
    return row


def run_ideal(pairs: list[tuple[np.ndarray, np.ndarray]], dt: float) -> dict[str, Any]:
    """The same pairs with ideal features, the default servo (benchmarks/servo.py's domain rule)."""
    from par4_description.params import load_params
    from par4_servo.config import ServoConfig
    from par4_servo.control import Controller
    from par4_servo.goal import goal_from_pose
    from par4_servo.ideal_loop import pose_error, run_ideal_loop

    params = load_params()
    ok, outcomes = 0, Counter()
    t0 = time.perf_counter()
    for X0, Xg in pairs:
        r = run_ideal_loop(params, Controller(params, ServoConfig(), goal_from_pose(params, Xg)), X0, dt, 60.0,
                           stall_window=2.0)
        pe, te = pose_error(r.X_final, Xg)
        good = r.outcome == "converged" and pe < 1e-4 and te < math.radians(0.01)
        ok += good
        outcomes["reached" if good else r.outcome.split(" (")[0][:60]] += 1
    return {"reached": ok, "pairs": len(pairs), "share": ok / len(pairs), "outcomes": dict(outcomes), "dt": dt,
            "seconds": time.perf_counter() - t0}


def check_nodes(rows: list[dict[str, Any]], n: int, noise: float) -> list[dict[str, Any]]:
    """The first n pairs through `par4 demo` (lockstep, four processes) beside the pipeline's rows."""
    par4 = str(Path(sys.executable).with_name("par4"))
    out = []
    for row in rows[:n]:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [par4, "demo", "--start", *map(str, row["start"]), "--goal", *map(str, row["goal"]),
                   "--noise", str(noise), "--output", tmp, "--no-report", "--quiet", "--timeout", "240"]
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
            runs = list(Path(tmp).glob("*/run.json"))
            res = json.loads(runs[0].read_text()).get("result", {}) if runs else {}
        node = {"outcome": res.get("outcome"), "position_error_mm": res.get("position_error_mm"),
                "theta_error_deg": res.get("theta_error_deg"), "exit_code": done.returncode,
                "reason": (res.get("reason") or "")[:200], "wall_s": time.perf_counter() - t0}
        out.append({"index": row["index"], "start": row["start"], "goal": row["goal"], "nodes": node,
                    "pipeline": {k: row.get(k) for k in ("outcome", "position_error_mm", "theta_error_deg")}})
        print(f"  nodes vs pipeline, pair {row['index']}: {node['outcome']} {node['position_error_mm']} mm / "
              f"{row['outcome']} {row.get('position_error_mm')} mm", file=sys.stderr, flush=True)
    return out


def machine() -> dict[str, Any]:
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    model = next((ln.split(":", 1)[1].strip() for ln in lscpu.splitlines() if ln.startswith("Model name")), "?")
    mhz = next((ln.split(":", 1)[1].strip() for ln in lscpu.splitlines() if "MHz" in ln), None)
    if mhz is None:  # lscpu of a virtual machine may report no clock: the kernel's
        cpuinfo = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
        mhz = next((ln.split(":", 1)[1].strip() for ln in cpuinfo.splitlines() if ln.startswith("cpu MHz")), "?")
    from par4_bringup.doctor import source_commit

    commit = source_commit(ROOT)
    return {"cpu_model": model, "cpu_mhz": mhz, "cpus": os.cpu_count(), "load_average": list(os.getloadavg()),
            "commit": commit}


def summarise(rows: list[dict[str, Any]], noise: float) -> dict[str, Any]:
    n = len(rows)
    for r in rows:  # (the class from the flags, so that a results file can be summarised again)
        r["cls"] = primary(r["flags"])
    classes = Counter(r["cls"] for r in rows)
    reached = classes.get("reached", 0)
    servo_said = Counter(r["outcome"] for r in rows)
    # The servo's word against the truth: reached-said (converged / settled) vs within the tolerance.
    said = [r for r in rows if r["outcome"] in ("converged", "settled")]
    within = sum(1 for r in rows if r.get("within_tolerance"))
    taught = n - classes.get("goal not taught", 0)  # goals the servo can be given (legs 1 and 4 seen)
    return {"pairs": n, "reached": reached, "share": reached / n if n else 0.0, "tolerance": tolerance(noise),
            "taught": taught, "share_of_taught": reached / taught if taught else 0.0,
            "within_tolerance": within, "within_share": within / n if n else 0.0,
            "classes": dict(classes), "servo_outcomes": dict(servo_said),
            "said_reached_but_outside": sum(1 for r in said if not r.get("within_tolerance")),
            "within_but_not_said_reached": sum(1 for r in rows if r.get("within_tolerance")
                                               and r["outcome"] not in ("converged", "settled")),
            "wall_s_median": float(np.median([r.get("wall_s", 0.0) for r in rows])) if rows else 0.0}


def markdown(results: dict[str, Any]) -> str:
    """The results file as the tables of docs/results.md (one row per label and noise)."""
    lines = ["| run | image noise | pairs | reached (servo says so, pose within tolerance) | pose within tolerance | "
             "failures by class | servo said reached but outside | ideal features, same pairs | CPU, commit |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, entry in results.items():
        ideal = entry.get("ideal_features")
        m = entry.get("machine", {})
        for key, block in entry.items():
            if not key.startswith("noise "):
                continue
            s = summarise(block["runs"], float(key[6:]))  # classes from the flags
            tol = s["tolerance"]
            fails = ", ".join(f"{c} {s['classes'][c]}" for c in CLASSES if c != "reached" and s["classes"].get(c))
            ideal_txt = f"{ideal['reached']}/{ideal['pairs']} ({100 * ideal['share']:.1f} %)" if ideal else "-"
            lines.append(f"| {label} | {key[6:]} | {s['pairs']} | {s['reached']} ({100 * s['share']:.1f} %) within "
                         f"{tol[0]:g} mm / {tol[1]:g} deg | {s['within_tolerance']} ({100 * s['within_share']:.1f} %) "
                         f"| {fails or 'none'} | {s['said_reached_but_outside']} | {ideal_txt} | "
                         f"{m.get('cpu_model', '?')}, {m.get('commit', '?')} |")
    checks = [(label, key, c) for label, entry in results.items() for key, block in entry.items()
              if key.startswith("noise ") for c in block.get("nodes_vs_pipeline", [])]
    if checks:
        lines += ["", "| run | pair | par4 demo (nodes): outcome, mm, deg | pipeline: outcome, mm, deg |",
                  "|---|---|---|---|"]
        for label, key, c in checks:
            n, p = c["nodes"], c["pipeline"]
            lines.append(f"| {label}, {key} | {c['index']} | {n['outcome']}, {_num(n['position_error_mm'])}, "
                         f"{_num(n['theta_error_deg'])} | {p['outcome']}, {_num(p['position_error_mm'])}, "
                         f"{_num(p['theta_error_deg'])} |")
    return "\n".join(lines)


def add_pair_arguments(ap: argparse.ArgumentParser) -> None:
    """--pairs, --seed, --first, --indices: which of :func:`par4_servo.ideal_loop.random_pairs` to run
    (the benchmarks that go through the same pairs share them)."""
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--first", type=int, default=None, metavar="N",
                    help="run only the first N of the --pairs pairs (the same pairs as a full run)")
    ap.add_argument("--indices", type=int, nargs="+", default=None, metavar="K",
                    help="run only these pairs (indices among the --pairs pairs)")


def pair_indices(args: argparse.Namespace) -> list[int]:
    """The indices :func:`add_pair_arguments`'s options select."""
    n = min(args.first, args.pairs) if args.first is not None else args.pairs
    return list(range(n)) if args.indices is None else [k for k in args.indices if k < n]


def _setting(kv: str) -> tuple[str, Any]:
    """'key=value' -> (key, value as JSON: true, 3.5, ...; else the string)."""
    key, _, value = kv.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _num(v: Any) -> str:
    return "n/a" if v is None else f"{v:.4f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_pair_arguments(ap)
    ap.add_argument("--tracker", nargs="+", default=[], metavar="KEY=VALUE",
                    help="tracker settings for the vision (e.g. refine=true), the node's tracker.<KEY>")
    ap.add_argument("--servo", nargs="+", default=[], metavar="KEY=VALUE",
                    help="servo node parameters (e.g. edge_weighting=true)")
    ap.add_argument("--noise", type=float, nargs="+", default=[0.0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=30.0, help="longest run [s of simulated time]")
    ap.add_argument("--wall-timeout", type=float, default=300.0, help="longest run [s of wall time]")
    ap.add_argument("--label", default="run", help="key of these results in the json (e.g. before, after)")
    ap.add_argument("--check-nodes", type=int, default=0, metavar="N")
    ap.add_argument("--ideal", action="store_true", help="also the ideal-feature domain on the same pairs")
    ap.add_argument("--output", type=Path, default=RESULTS)
    ap.add_argument("--markdown", action="store_true", help="only print the tables of the results file")
    args = ap.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(args.output.read_text())))
        return 0

    from par4_description.params import load_params
    from par4_servo.ideal_loop import random_pairs

    params = load_params()
    pairs = random_pairs(params, args.pairs, args.seed)[: args.first]
    indices = pair_indices(args)
    tracker = dict(_setting(kv) for kv in args.tracker)
    servo = dict(_setting(kv) for kv in args.servo)
    results: dict[str, Any] = json.loads(args.output.read_text()) if args.output.exists() else {}
    entry = results.setdefault(args.label, {})
    entry["machine"] = machine()
    entry["settings"] = {"pairs": args.pairs, "first": args.first, "seed": args.seed, "duration_s": args.duration,
                         "wall_timeout_s": args.wall_timeout, "workers": args.workers, "camera_rate_hz": 250.0,
                         "wrong_lock_px": WRONG_LOCK_PX, "indices": args.indices, "tracker": tracker,
                         "servo": servo}
    print(f"# Convergence through images ({len(pairs)} of {args.pairs} pairs, seed {args.seed}, "
          f"{entry['machine']['cpu_model']}, commit {entry['machine']['commit']})\n")
    for noise in args.noise:
        tasks = [{"index": k, "start": s.tolist(), "goal": g.tolist(), "noise": noise, "duration": args.duration,
                  "wall_timeout": args.wall_timeout, "tracker": tracker, "servo": servo}
                 for k, (s, g) in enumerate(pairs) if k in indices]
        t0 = time.perf_counter()
        rows: list[dict[str, Any]] = []
        with mp.get_context("fork").Pool(args.workers, maxtasksperchild=20) as pool:
            for row in pool.imap_unordered(run_pair, tasks):
                rows.append(row)
                # the runs so far, so that an interrupted benchmark keeps them ("complete": false)
                entry[f"noise {noise:g}"] = {"complete": False, "settings": dict(entry["settings"]),
                                             "machine": dict(entry["machine"]),
                                             "runs": sorted(rows, key=lambda r: r["index"])}
                args.output.parent.mkdir(parents=True, exist_ok=True)
                args.output.write_text(json.dumps(results, indent=1) + "\n")
                if row["cls"] != "reached":
                    print(f"  pair {row['index']}: {row['cls']} ({row['outcome']}, "
                          f"{row.get('position_error_mm') or float('nan'):.3f} mm, "
                          f"{row.get('theta_error_deg') or float('nan'):.4f} deg) {row['reason'][:120]}",
                          file=sys.stderr, flush=True)
        rows.sort(key=lambda r: r["index"])
        summary = summarise(rows, noise)
        summary["wall_s"] = time.perf_counter() - t0
        summary["load_average_after"] = list(os.getloadavg())
        block: dict[str, Any] = {"complete": True, "summary": summary, "settings": dict(entry["settings"]),
                                 "machine": dict(entry["machine"]), "runs": rows}
        if args.check_nodes:
            block["nodes_vs_pipeline"] = check_nodes(rows, args.check_nodes, noise)
        entry[f"noise {noise:g}"] = block
        tol = tolerance(noise)
        print(f"## Noise sigma {noise:g}: {summary['reached']}/{summary['pairs']} ({100 * summary['share']:.1f} %) "
              f"reached (the servo says converged or settled, the pose within {tol[0]:g} mm / {tol[1]:g} deg); "
              f"pose within it: {summary['within_tolerance']} ({100 * summary['within_share']:.1f} %); "
              f"of the {summary['taught']} goals taught: {100 * summary['share_of_taught']:.1f} %\n")
        print("| class | runs |\n|---|---|")
        for c in CLASSES:
            if summary["classes"].get(c):
                print(f"| {c} | {summary['classes'][c]} |")
        print(f"\nservo's outcomes: {summary['servo_outcomes']}; said converged/settled but outside the tolerance: "
              f"{summary['said_reached_but_outside']}; within it but not said: {summary['within_but_not_said_reached']}"
              f"; {summary['wall_s']:.0f} s wall\n")
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(results, indent=1) + "\n")
    if args.ideal:
        ideal = run_ideal(pairs, 1.0 / 250.0)
        entry["ideal_features"] = ideal
        print(f"## Ideal features, same pairs: {ideal['reached']}/{ideal['pairs']} ({100 * ideal['share']:.1f} %) "
              f"{ideal['outcomes']}\n")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=1) + "\n")
    print(f"written {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
