"""Robustness to calibration errors (issue 13): a world unlike the model, through images and the vision.

    .venv/bin/python benchmarks/robustness.py                       # 20 worlds x 3 goals, k1 +-0.05 and k1 = 0
    .venv/bin/python benchmarks/robustness.py --worlds 4 --goals 0  # quicker

Worlds: ``par4_description.world.draw_world`` around the packaged model with seeds 1..N at the
default magnitudes of ``par4 world`` (+-5 mm on every length and point coordinate, +-0.5 deg motor
axes and joint encoder offsets, camera +-1 deg / +-10 mm, k1 in +-0.05), and the same draws with
k1 = 0 (the nominal model has no lens, so the vision does not undistort: a world with k1 != 0
adds a lens error the model cannot represent). The vision and the servo use the nominal model
throughout. Goals: the seed's general scenario and ``--goals`` random poses of the workspace per
world (leg axes >= 10 R from the camera centre), all from the start pose. Final pose error in the
world, for each goal, of

(a) joint-space control: the encoders are driven to q* = IGM_model(goal) (the model's readings,
    q_read = q* - dq_model); the world robot then stands at FGM_world(q_read + dq_world): pure maths;
(b) leg-edge servoing to a goal taught in the world: the world robot placed at the goal pose, its
    image tracked by the vision (on the model) gives s* (``par4_bringup.pipeline.teach_goal``);
(c) leg-edge servoing to s* computed by the model at the goal pose (``model_goal``).

(b) and (c) run ``par4_bringup.pipeline`` (sim + renderer on the world, tracker + controller on the
model, the nodes' defaults, lockstep at 250 Hz) until the servo says converged for 0.5 s, or
||e|| has settled (median over 1 s within 5 % of the second before and below 5 % of the initial
||e||, as ``par4 demo``), or ``--duration`` s. The same with ideal features (the world's edges at
the true state, no image: the reference of model.md) is given beside them. The vision's checks of
the edges against the joints are those of ``par4 demo --world`` (``WORLD_CHECKS``: arm end 0.075 m,
closure 0.07 m, prediction gap and initial search 40 px; the defaults are for a calibrated model).
A taught goal's closure check allows the model's error at the goal
(:func:`par4_bringup.teach_checks.taught_closure_limit`: the larger of 30 mm and 3 x its RMS at
`par4 world`'s magnitudes, at most the hardware limit of 0.1 m), and it leaves out a leg 2 or 3
whose edge fit is far rougher than the others' (``goal_max_spread_ratio``), as the servo's
``~/capture_goal`` does under ``par4 demo --world``. The servo runs with its node defaults and
``WORLD_CHECKS["servo"]`` (``rough_edge_ratio``: rough edges weighed down in the law) but
``max_closure_error`` (``--max-closure-error``, 0.1 m; the demo's 0.07 m): its default 0.03 m
refuses the edges of some drawn worlds all the way (the leg directions seen by a camera 1 deg off
disagree with the model's joints by more than 30 mm) and the robot holds; the ideal-feature rows
"servo defaults" count how often. Two worker processes. The renderer draws each world's lens
(``camera.distortion``), so the k1 +-0.05 and k1 = 0 worlds give different images.

``--seeds`` and ``--cases`` run a part of the study (e.g. only (b) through images on some worlds).

Writes benchmarks/results/robustness.json (every run, the CPU, clock and load; rewritten after each
run with ``"complete": false`` until the end) and prints tables.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from par4_bringup.demo_nodes import WORLD_CHECKS
from par4_bringup.doctor import source_commit
from par4_bringup.pipeline import PipelineConfig, model_goal, run_pipeline, taught_edge_fits
from par4_bringup.teach_checks import taught_closure_limit
from par4_description.camera import CameraModel
from par4_description.geometry import FGMNotConvergedError, fgm, igm, random_poses, wrap_angle
from par4_description.lines import model_edges
from par4_description.params import Par4Params, load_params
from par4_description.world import WorldMagnitudes, draw_world
from par4_servo.control import Controller
from par4_servo.goal import goal_from_edges
from par4_servo.node_params import SCHEMA as SERVO_SCHEMA
from par4_servo.node_params import servo_config
from par4_servo.status import ServoState
from par4_sim.simulation import SimConfig, Simulation

RESULTS = Path(__file__).resolve().parent / "results" / "robustness.json"
TARGET_MM, TARGET_DEG = 0.1, 0.01  # case (b), every world
CAMERA_RATE = 250.0


class Settled:
    """Stop hook: ||e|| at its floor (the demo's rule), median over ``window`` s within 5 % of the
    ``window`` s before and below 5 % of the first servoing ||e||."""

    def __init__(self, window: float = 1.0) -> None:
        self.window = window
        self.hist: list[tuple[float, float]] = []
        self.e0: float | None = None

    def __call__(self, t: float, out) -> str | None:
        if out.state != ServoState.SERVOING:
            return None
        e = float(out.error_norm)
        self.e0 = e if self.e0 is None else self.e0
        self.hist.append((t, e))
        if t - self.hist[0][0] < 2.0 * self.window:
            return None
        recent = [v for s, v in self.hist if s >= t - self.window]
        before = [v for s, v in self.hist if t - 2.0 * self.window <= s < t - self.window]
        now, prev = float(np.median(recent)), float(np.median(before))
        if now < 0.05 * self.e0 and now > 0.95 * prev:
            return f"settled at ||e|| {now:.2e}"
        return None


def pose_error(X: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """(|C4 - C4*| [mm], |theta - theta*| [deg])."""
    return float(np.linalg.norm(X[:3] - goal[:3]) * 1e3), float(abs(math.degrees(wrap_angle(X[3] - goal[3]))))


def joint_space(world: Par4Params, model: Par4Params, goal: np.ndarray) -> dict:
    """(a): the encoders at the model's readings of IGM_model(goal); the world stands at its FGM."""
    q_read = model.encoders_from_joints(igm(model.robot, goal))
    try:
        X = fgm(world.robot, world.joints_from_encoders(q_read), goal)
    except FGMNotConvergedError as exc:
        return {"outcome": f"failed: {exc}"}
    mm, deg = pose_error(X, goal)
    return {"outcome": "exact", "error_mm": mm, "error_deg": deg}


def ideal_run(world: Par4Params, model: Par4Params, goal: np.ndarray, taught: bool, duration: float,
              servo: dict | None = None) -> dict:
    """(b) or (c) with ideal features: the world's image lines at the true state (pinhole, lens
    distortion removed exactly), read by the model's K; the robot is the sim's (limits, FGM)."""
    cam_w, cam_m = CameraModel(world.camera), CameraModel(model.camera)
    valid = np.ones((4, 2), dtype=bool)

    def features(q: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n_p = model_edges(world, q, X, camera=cam_w).n_p
        return cam_m.camera_line_from_pixel(n_p), n_p

    def model_q(q: np.ndarray) -> np.ndarray:
        return model.joints_from_encoders(world.encoders_from_joints(q))

    if taught:
        qg = igm(world.robot, goal)
        n_c, n_p = features(qg, goal)
        g = goal_from_edges(model, n_c, n_p, valid, q=model_q(qg), source="taught (ideal)",
                            max_closure=taught_closure_limit(model, goal).limit)
    else:
        g = model_goal(model, goal)
    values = {p.name: p.default for p in SERVO_SCHEMA}  # the node's defaults
    values.update(servo or {})
    ctl = Controller(model, servo_config(values, model))
    ctl.set_goal(g)
    sim = Simulation(world, model.start_pose, SimConfig(command_timeout=math.inf, max_step=0.01))
    stop, dt, outcome = Settled(), 1.0 / CAMERA_RATE, "timeout"
    held = 0
    converged_at = None
    for k in range(int(duration * CAMERA_RATE)):
        n_c, n_p = features(sim.q, sim.X)
        out = ctl.step(n_c, n_p, valid, model_q(sim.q))
        t = k * dt
        held += out.state == ServoState.HOLDING
        if out.state == ServoState.CONVERGED:
            converged_at = t if converged_at is None else converged_at
            if t - converged_at >= 0.5:
                outcome = "converged"
                break
        why = stop(t, out)
        if why:
            outcome = f"stopped: {why}"
            break
        sim.command(out.qdot, sim.t)
        sim.step(dt)
    mm, deg = pose_error(sim.X, goal)
    return {"outcome": outcome, "error_mm": mm, "error_deg": deg, "time_s": sim.t, "frames_holding": int(held),
            "reasons": [out.reason]}


# The vision's checks of the edges against the joints as `par4 demo --world` sets them: the defaults
# are for a calibrated model and refuse the true edges of some drawn worlds.
VISION_CHECKS = {k.removeprefix("tracker."): v for k, v in WORLD_CHECKS["vision"].items()}
# A taught goal's leg 2 or 3 with a rough edge fit is left out of s*, as the servo's capture_goal
# does under `par4 demo --world` (par4_servo.goal.rough_legs).
GOAL_SPREAD_RATIO = float(WORLD_CHECKS["servo"]["goal_max_spread_ratio"])  # type: ignore[arg-type]


def image_run(world: Par4Params, model: Par4Params, goal: np.ndarray, taught: bool, duration: float,
              servo: dict | None = None, tracker: dict | None = None) -> dict:
    """(b) or (c) through rendered images and the vision (par4_bringup.pipeline)."""
    t0 = time.perf_counter()
    tracker = dict(VISION_CHECKS if tracker is None else tracker)
    limit = None
    try:
        if taught:  # as the servo's capture_goal under `par4 demo --world`: its goal checks (goal_max_spread_ratio)
            t = taught_edge_fits(world, model, goal, tracker=tracker)
            limit = taught_closure_limit(model, goal)
            g = goal_from_edges(model, t.n_c, t.n_p, t.valid, q=t.q, source="taught in the world",
                                max_closure=limit.limit, residual=t.residual, num_samples=t.num_samples,
                                max_spread_ratio=GOAL_SPREAD_RATIO)
        else:
            g = model_goal(model, goal)
    except ValueError as exc:
        return {"outcome": f"failed: {exc}", **({"goal_check": limit.text()} if limit is not None else {})}
    cfg = PipelineConfig(camera_rate=CAMERA_RATE, duration=duration, servo=dict(servo or {}), tracker=tracker)
    run = run_pipeline(model, model.start_pose, g, world=world, config=cfg, stop=Settled())
    mm, deg = pose_error(run.X_final, goal)
    held = int(np.sum(run.state == int(ServoState.HOLDING)))
    left = {"left_out": g.left_out} if g.left_out else {}
    return {**left, "outcome": run.outcome, "error_mm": mm, "error_deg": deg,
            "time_s": float(run.t[-1]) if len(run.t) else 0.0,
            "frames": len(run.t), "frames_holding": held, "final_error_norm": float(run.error_norm[-1]),
            "reasons": run.reasons[-4:], "wall_s": time.perf_counter() - t0,
            **({"goal_check": limit.text()} if limit is not None else {})}


def run_servo(max_closure_error: float) -> dict:
    """The servo's settings for the runs: `par4 demo --world`'s (WORLD_CHECKS) but max_closure_error."""
    return {**WORLD_CHECKS["servo"], "max_closure_error": max_closure_error}


def task(args: tuple) -> dict:
    seed, k1, goal_index, goal, duration, servo, params_file, cases = args
    model = load_params(params_file)  # what the vision and the servo believe (--params)
    world = draw_world(load_params(), seed, WorldMagnitudes(k1=k1))  # drawn around the packaged model
    row = {"world_seed": seed, "k1_magnitude": k1, "k1": world.camera.distortion[0], "goal_index": goal_index,
           "goal": [float(goal[0]), float(goal[1]), float(goal[2]), math.degrees(float(goal[3]))]}
    runs = {
        "a_joint_space": lambda: joint_space(world, model, goal),
        "b_ideal_defaults": lambda: ideal_run(world, model, goal, True, duration),
        "c_ideal_defaults": lambda: ideal_run(world, model, goal, False, duration),
        "b_ideal": lambda: ideal_run(world, model, goal, True, duration, servo),
        "c_ideal": lambda: ideal_run(world, model, goal, False, duration, servo),
        "b_images": lambda: image_run(world, model, goal, True, duration, servo),
        "c_images": lambda: image_run(world, model, goal, False, duration, servo),
    }
    for key, run in runs.items():
        if key not in cases:
            continue
        try:
            row[key] = run()
        except Exception as exc:  # e.g. a goal the servo refuses (GoalError): recorded, the study goes on
            row[key] = {"outcome": f"failed: {type(exc).__name__}: {exc}"}
    return row


def goals_for(model: Par4Params, seed: int, n_random: int) -> list[np.ndarray]:
    rng = np.random.default_rng(1000 + seed)
    extra = random_poses(model, n_random, rng, min_axis_distance=10 * model.robot.leg_radius) if n_random else []
    return [np.asarray(model.scenarios["general"], dtype=float), *extra]


def _cpu() -> dict:
    out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    info = {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in out.splitlines())}
    mhz = [float(line.split(":")[1]) for line in Path("/proc/cpuinfo").read_text().splitlines()
           if line.startswith("cpu MHz")]
    return {"model": info.get("Model name"), "cpus": os.cpu_count(), "mhz": mhz,
            "python": platform.python_version(), "platform": platform.platform()}


def summarise(rows: list[dict], key: str) -> dict:
    rows = [r for r in rows if key in r]
    ok = [r[key] for r in rows if "error_mm" in r[key]]
    if not ok:
        return {"runs": len(rows), "measured": 0}
    mm = np.array([v["error_mm"] for v in ok])
    deg = np.array([v["error_deg"] for v in ok])
    return {"runs": len(rows), "measured": len(ok),
            "outcomes": {o: sum(1 for r in rows if r[key]["outcome"].split(":")[0] == o)
                         for o in sorted({r[key]["outcome"].split(":")[0] for r in rows})},
            "mm_median": float(np.median(mm)), "mm_max": float(mm.max()),
            "deg_median": float(np.median(deg)), "deg_max": float(deg.max()),
            "within_target": int(np.sum((mm <= TARGET_MM) & (deg <= TARGET_DEG)))}


CASES = (("a_joint_space", "(a) joint space, q* = IGM_model"),
         ("b_ideal_defaults", "(b) taught in the world, ideal features, servo defaults"),
         ("c_ideal_defaults", "(c) model goal, ideal features, servo defaults"),
         ("b_ideal", "(b) taught in the world, ideal features"),
         ("b_images", "(b) taught in the world, images + vision"), ("c_ideal", "(c) model goal, ideal features"),
         ("c_images", "(c) model goal, images + vision"))


def table(variants: dict) -> str:
    lines = ["| worlds | case | runs | outcomes | error median / max [mm] | median / max [deg] "
             "| within 0.1 mm, 0.01 deg |",
             "|---|---|---|---|---|---|---|"]
    for name, v in variants.items():
        for key, label in CASES:
            s = v["summary"][key]
            if not s["runs"]:
                continue
            if not s.get("measured"):
                lines.append(f"| {name} | {label} | {s['runs']} | none measured | | | |")
                continue
            outs = ", ".join(f"{k} {n}" for k, n in s["outcomes"].items())
            lines.append(f"| {name} | {label} | {s['runs']} | {outs} | {s['mm_median']:.4g} / {s['mm_max']:.4g} | "
                         f"{s['deg_median']:.4g} / {s['deg_max']:.4g} | {s['within_target']} of {s['measured']} |")
    return "\n".join(lines)


def _cell(run: dict | None) -> str:
    if run is None:
        return "-"
    if "error_mm" not in run:
        return run["outcome"][:120]
    held = f" (held {run['frames_holding']} frames)" if run.get("frames_holding") else ""
    tag = "" if run["outcome"].split(":")[0] in ("converged", "stopped", "exact") else f" ({run['outcome'][:40]})"
    return f"{run['error_mm']:.4g} / {run['error_deg']:.4g}{tag}{held}"


def world_table(variant: dict) -> str:
    """Per world and goal: each case's error [mm / deg] or why it has none."""
    keys = ("a_joint_space", "b_ideal", "b_images", "c_ideal", "c_images")
    lines = ["| world | goal | (a) joint space [mm / deg] | (b) ideal | (b) images | (c) ideal | (c) images |",
             "|---|---|---|---|---|---|---|"]
    for r in sorted(variant["rows"], key=lambda r: (r["world_seed"], r["goal_index"])):
        goal = "general" if r["goal_index"] == 0 else "random " + str([round(v, 3) for v in r["goal"]])
        lines.append(f"| {r['world_seed']} | {goal} | " + " | ".join(_cell(r.get(k)) for k in keys) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=20, help="worlds drawn (seeds 1..N)")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, metavar="N",
                    help="only these world seeds (instead of 1..--worlds)")
    ap.add_argument("--cases", nargs="+", default=[k for k, _ in CASES], choices=[k for k, _ in CASES],
                    metavar="CASE", help="only these cases (default: all; e.g. a_joint_space b_ideal b_images)")
    ap.add_argument("--goals", type=int, default=2, help="random goals per world, besides the general scenario")
    ap.add_argument("--k1", type=float, nargs="+", default=[0.05, 0.0], help="k1 magnitudes to run (one set each)")
    ap.add_argument("--duration", type=float, default=10.0, help="longest run [s of simulated time]")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-closure-error", type=float, default=0.1, metavar="M",
                    help="the servo's max_closure_error [m] for the runs (its default 0.03 refuses some drawn "
                         "worlds: the '... servo defaults' rows say how many)")
    ap.add_argument("--params", default=None, metavar="FILE",
                    help="the model the vision and the servo use (default: the packaged one; e.g. a file of "
                         "par4 calibrate solve); the worlds are drawn around the packaged model")
    ap.add_argument("--output", type=Path, default=RESULTS)
    ap.add_argument("--resume", action="store_true", help="keep the runs already in --output, do the others")
    ap.add_argument("--table", type=Path, default=None, metavar="JSON",
                    help="only print the tables of a results file (also a partial one)")
    args = ap.parse_args(argv)
    if args.table is not None:
        variants = json.loads(args.table.read_text())["variants"]
        print(table(variants))
        for name, v in variants.items():
            print(f"\n{name}:\n" + world_table(v))
        return 0
    model = load_params(args.params)
    seeds = list(args.seeds) if args.seeds else list(range(1, args.worlds + 1))
    load0, t0 = os.getloadavg(), time.time()
    variants: dict = {}

    def result(complete: bool) -> dict:
        return {
            "benchmark": "robustness to calibration errors (issue 13)",
            "complete": complete,
            "machine": _cpu(),
            "commit": source_commit(Path(__file__).parent),
            "load_avg_1_5_15_at_start": list(load0), "load_avg_1_5_15_now": list(os.getloadavg()),
            "wall_s": time.time() - t0,
            "config": {"worlds": args.worlds, "model": args.params or "packaged",
                       "seeds": seeds, "cases": list(args.cases),
                       "random_goals_per_world": args.goals, "duration_s": args.duration,
                       "servo_overrides": run_servo(args.max_closure_error),
                       "vision_overrides": VISION_CHECKS,
                       "camera_rate_hz": CAMERA_RATE, "workers": args.workers,
                       "magnitudes": {k: v for k, v in WorldMagnitudes().__dict__.items() if k != "k1"},
                       "target_b": {"mm": TARGET_MM, "deg": TARGET_DEG}},
            "variants": variants,
        }

    args.output.parent.mkdir(parents=True, exist_ok=True)
    done: dict = json.loads(args.output.read_text())["variants"] if args.resume and args.output.exists() else {}
    for k1 in args.k1:
        servo = run_servo(args.max_closure_error)
        goals = {seed: goals_for(model, seed, args.goals) for seed in seeds}
        # every world's general scenario first, then the random goals (a partial run still covers every world)
        tasks = [(seed, k1, gi, goals[seed][gi], args.duration, servo, args.params, tuple(args.cases))
                 for gi in range(args.goals + 1) for seed in seeds]
        started = time.time()
        name = f"k1 +-{k1:g}" if k1 else "k1 = 0"
        rows = list(done.get(name, {}).get("rows", []))
        have = {(r["world_seed"], r["goal_index"]) for r in rows}
        tasks = [t for t in tasks if (t[0], t[2]) not in have]
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            for row in pool.imap_unordered(task, tasks):
                rows.append(row)
                variants[name] = {"k1_magnitude": k1, "wall_s": time.time() - started, "rows": rows,
                                  "summary": {key: summarise(rows, key) for key, _ in CASES}}
                args.output.write_text(json.dumps(result(False), indent=1))  # partial results as they come
                a, b, c = (row.get(k, {}) for k in ("a_joint_space", "b_images", "c_images"))
                print(f"k1 +-{k1:g} world {row['world_seed']:2d} goal {row['goal_index']}: "
                      f"(a) {a.get('error_mm', float('nan')):.3f} mm  "
                      f"(b) {b.get('error_mm', float('nan')):.4f} mm {b.get('error_deg', float('nan')):.4f} deg "
                      f"{b.get('outcome', 'not run')[:60]}  (c) {c.get('error_mm', float('nan')):.2f} mm "
                      f"{c.get('error_deg', float('nan')):.3f} deg", flush=True)
        rows.sort(key=lambda r: (r["world_seed"], r["goal_index"]))
    res = result(True)
    args.output.write_text(json.dumps(res, indent=1))
    print()
    print(table(variants))
    print(f"\nCPU {res['machine']['model']}, load {load0[0]:.1f} -> {os.getloadavg()[0]:.1f}; wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
