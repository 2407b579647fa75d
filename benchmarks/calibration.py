"""Calibration from leg edges (issue 15): residuals, parameter errors, solve time, servoing after.

    .venv/bin/python benchmarks/calibration.py                 # 10 worlds, noise 0 and sigma 8
    .venv/bin/python benchmarks/calibration.py --worlds 2 --noise 0 --no-servo   # quicker

Worlds: ``draw_world`` around the packaged model, seeds 1..N, at the default magnitudes of
``par4 world`` (+-5 mm lengths and point coordinates, +-0.5 deg motor axes and encoder offsets,
camera +-1 deg / +-10 mm, k1 in +-0.05). Each world is first expressed in the calibration's gauge
(``par4_description.calibration.gauge_params``: F_b turned about z_b and moved, C4 moved, so that
the observed legs' motor-point centroid and mean azimuth and the nacelle-point centroid are the
model's; the same robot, the same images and readings): goals and errors are in that frame.

Per world and noise level: the 30 configurations of ``select_configurations`` (greedy D-optimal on
the nominal model, the same for every world) are rendered in the world and tracked by the vision on
the nominal model (``collect_in_process``); ``solve`` estimates camera pose, per-leg geometry,
encoder offsets and k1 from the nominal model. With ``--passes N`` the same configurations are
tracked again with the last solve's model and solved from it, N - 1 more times; in those passes the
sites within ``--part-clearance`` px (default ``PART_CLEARANCE``) of another part's outline as that
model predicts it are left out. Held out: 10 other configurations (uniform random),
collected the same way; their edge residuals under the nominal and the calibrated model: point RMS
(every tracked edge point to its predicted line) and line RMS (the line through an edge's points
against the predicted line, RMS over the segment). Parameter errors against the world in the
quantities the edges see (P_i1, b_i1: the observed legs' points; H_i is not observable).

Servoing (noise 0): the seed's general scenario as the goal, computed by the model (s* = edges of
the model at the goal pose) from the start pose, through rendered images and the vision
(``par4_bringup.pipeline``, as benchmarks/robustness.py (c)) with the nominal model (before) and the
calibrated one (after); and joint-space control q* = IGM_model(goal). Final pose error in the world.

Writes benchmarks/results/calibration.json and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # before numpy: see single_threaded_blas
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from robustness import joint_space, pose_error  # noqa: E402  (the robustness benchmark's measures)

from par4_bringup.calibration_collect import (  # noqa: E402
    PART_CLEARANCE,
    candidate_configurations,
    collect_in_process,
    select_configurations,
)
from par4_bringup.commands.calibrate import CONFIGURATIONS  # noqa: E402
from par4_bringup.doctor import machine_info, source_commit  # noqa: E402
from par4_bringup.pipeline import PipelineConfig, model_goal, run_pipeline  # noqa: E402
from par4_description import calibration as cal  # noqa: E402
from par4_description.params import Par4Params, load_params  # noqa: E402
from par4_description.world import draw_world  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "calibration.json"
TARGETS = {"residual_px_noise0": 0.05, "residual_px_sigma8": 0.1, "lengths_points_mm": 0.1,
           "camera_angle_deg": 0.01, "joint_offset_deg": 0.005, "servo_mm": 0.5, "servo_deg": 0.05,
           "joint_space_mm": 0.5, "solve_s": 60.0}


def servo(world: Par4Params, model: Par4Params, goal: np.ndarray, duration: float) -> dict:
    t0 = time.perf_counter()
    try:
        run = run_pipeline(model, model.start_pose, model_goal(model, goal), world=world,
                           config=PipelineConfig(camera_rate=250.0, duration=duration,
                                                 servo={"max_closure_error": 0.1}))
    except Exception as exc:  # a goal the servo refuses: recorded
        return {"outcome": f"failed: {type(exc).__name__}: {exc}"}
    mm, deg = pose_error(run.X_final, goal)
    return {"outcome": run.outcome, "error_mm": mm, "error_deg": deg, "time_s": float(run.t[-1]) if len(run.t) else 0.0,
            "wall_s": time.perf_counter() - t0}


def one_world(seed: int, model: Par4Params, q_sel: np.ndarray, q_held: np.ndarray, noises: list[float],
              do_servo: bool, duration: float, log, passes: int = 1, part_clearance: float = PART_CLEARANCE) -> dict:
    world = cal.gauge_params(draw_world(model, seed), model)
    vw, v0 = cal.vector_from_params(world), cal.vector_from_params(model)
    row: dict = {"world_seed": seed, "k1": world.camera.distortion[0], "noise": {}}
    cal0 = None
    for noise in noises:
        t0 = time.perf_counter()
        obs = collect_in_process(world, model, q_sel, noise=noise, seed=seed * 100)
        held = collect_in_process(world, model, q_held, noise=noise, seed=seed * 100 + 50)
        t_collect = time.perf_counter() - t0
        sol = cal.solve(obs, model, estimate_k1=True)
        readings = obs.q_read
        for _ in range(passes - 1):
            # the same configurations (the same readings) tracked again with the calibrated model's
            # prediction, solved from it (what `par4 calibrate collect --params calibrated.yaml
            # --configs-from obs.npz` and `solve --params` do)
            obs = collect_in_process(world, sol.params, sol.params.joints_from_encoders(readings), noise=noise,
                                     seed=seed * 100, part_clearance=part_clearance)
            sol = cal.solve(obs, sol.params, estimate_k1=True)
        # held-out edges the tracker took on the wrong bar (over 1 px under the calibrated model, the
        # solve's rule) are left out of before and after alike, and counted
        out = cal.outlier_edges(held, sol.params)
        sb, sa = cal.residual_stats(held, model, out), cal.residual_stats(held, sol.params, out)
        n_out = len(set(((held.config * 4 + held.leg) * 2 + held.edge)[out].tolist()))
        err_b = cal.error_summary(cal.effective_errors(v0, vw, v0))
        err_a_each = cal.effective_errors(sol.v, vw, v0)
        err_a = cal.error_summary(err_a_each)
        # sigma of each estimated parameter from the residual, worst per kind (file units)
        rep = sol.report()
        r = {
            "points": sol.num_points, "configurations": sol.num_configs,
            "solve_s": sol.seconds, "collect_s": t_collect, "iterations": sol.iterations,
            "fit_rms_before_px": sol.rms_before, "fit_rms_after_px": sol.rms_after,
            "held_point_rms_before_px": sb["point_rms_px"], "held_point_rms_after_px": sa["point_rms_px"],
            "held_line_rms_before_px": sb["line_rms_px"], "held_line_rms_after_px": sa["line_rms_px"],
            "held_edges_left_out": n_out, "rejected_edges": len(sol.rejected),
            "errors_before": err_b, "errors_after": err_a, "errors_after_each": err_a_each,
            "condition_number": sol.ident.condition, "unobservable": [u["fixed"] for u in sol.ident.unobservable],
            "std_max": {"mm": max(v for k, v in rep["std"].items() if cal.IDX[k] not in cal.ANGLES and k != "k1"),
                        "deg": max(v for k, v in rep["std"].items() if cal.IDX[k] in cal.ANGLES)},
        }
        row["noise"][str(noise)] = r
        log(f"world {seed} noise {noise:g}: held-out line RMS {sb['line_rms_px']:.3f} -> {sa['line_rms_px']:.4f} px, "
            f"point RMS {sb['point_rms_px']:.3f} -> {sa['point_rms_px']:.4f} px ({n_out} held-out edges left out, "
            f"{len(sol.rejected)} dropped in the solve); worst errors {err_a}; "
            f"solve {sol.seconds:.1f} s ({sol.iterations} it)")
        if noise == 0.0:
            cal0 = sol.params
    if do_servo and cal0 is not None:
        goal = model.scenarios["general"]
        row["servo"] = {
            "joint_space_before": joint_space(world, model, goal),
            "joint_space_after": joint_space(world, cal0, goal),
            "edges_before": servo(world, model, goal, duration),
            "edges_after": servo(world, cal0, goal, duration),
        }
        log(f"world {seed} servo: " + "; ".join(f"{k} {v.get('error_mm', math.nan):.3f} mm "
                                               f"{v.get('error_deg', math.nan):.4f} deg ({v['outcome']})"
                                               for k, v in row["servo"].items()))
    return row


def _stat(vals: list[float]) -> str:
    a = np.array([v for v in vals if v is not None and np.isfinite(v)])
    if not len(a):
        return "-"
    return f"{np.median(a):.3g} / {a.max():.3g}"


def tables(result: dict) -> str:
    rows = result["worlds"]
    out = []
    noises = sorted({n for r in rows for n in r["noise"]}, key=float)
    out.append("| noise sigma | held-out line RMS before [px] | after [px] | point RMS before | after | "
               "lengths/points [mm] | camera pos [mm] | camera [deg] | motor axes [deg] | joint offsets [deg] | "
               "k1 | solve [s] |")
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in noises:
        rs = [r["noise"][n] for r in rows if n in r["noise"]]
        e = [r["errors_after"] for r in rs]
        out.append(
            f"| {float(n):g} | {_stat([r['held_line_rms_before_px'] for r in rs])} "
            f"| {_stat([r['held_line_rms_after_px'] for r in rs])} "
            f"| {_stat([r['held_point_rms_before_px'] for r in rs])} "
            f"| {_stat([r['held_point_rms_after_px'] for r in rs])} "
            f"| {_stat([x['lengths_points_mm'] for x in e])} | {_stat([x['camera_position_mm'] for x in e])} "
            f"| {_stat([x['camera_angle_deg'] for x in e])} | {_stat([x['axis_angle_deg'] for x in e])} "
            f"| {_stat([x['joint_offset_deg'] for x in e])} | {_stat([x['k1'] for x in e])} "
            f"| {_stat([r['solve_s'] for r in rs])} |")
    out.append("")
    out.append("(median / worst over the worlds; parameter errors after calibration, against the world)")
    sv = [r["servo"] for r in rows if "servo" in r]
    if sv:
        out.append("")
        out.append("| general scenario, goal by the model | before: error [mm] | [deg] | after: error [mm] | [deg] |")
        out.append("|---|---|---|---|---|")
        for key, name in (("edges", "leg-edge servoing (images)"), ("joint_space", "joint-space control")):
            b = [s[f"{key}_before"] for s in sv]
            a = [s[f"{key}_after"] for s in sv]
            out.append(f"| {name} | {_stat([x.get('error_mm') for x in b])} | {_stat([x.get('error_deg') for x in b])} "
                       f"| {_stat([x.get('error_mm') for x in a])} | {_stat([x.get('error_deg') for x in a])} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=10, help="worlds drawn (seeds 1..N)")
    ap.add_argument("--noise", type=float, nargs="+", default=[0.0, 8.0], help="image noise sigmas")
    ap.add_argument("--configs", type=int, default=CONFIGURATIONS)
    ap.add_argument("--held-out", type=int, default=10)
    ap.add_argument("--no-servo", action="store_true")
    ap.add_argument("--passes", type=int, default=1,
                    help="collections: 2 tracks the configurations again with the first solve's model "
                         "and solves from it")
    ap.add_argument("--part-clearance", type=float, default=PART_CLEARANCE, metavar="PX",
                    help="in the passes after the first, leave out the edge sites within PX px of another "
                         "part's outline as the calibrated model predicts it (an arm, a crossbar, the twin "
                         f"leg, the nacelle); 0: every kept site (default {PART_CLEARANCE:g})")
    ap.add_argument("--duration", type=float, default=10.0, help="longest servo run [s simulated]")
    ap.add_argument("--output", type=Path, default=RESULTS)
    ap.add_argument("--table", type=Path, default=None, help="only print the tables of a results file")
    args = ap.parse_args(argv)
    if args.table:
        print(tables(json.loads(args.table.read_text())))
        return 0
    model = load_params()
    load0, t0 = os.getloadavg(), time.time()
    ts = time.perf_counter()
    q_sel = select_configurations(model, args.configs, 300, seed=0, estimate_k1=True)
    t_select = time.perf_counter() - ts
    q_held = candidate_configurations(model, args.held_out, seed=99)
    rows = []

    def log(m: str) -> None:
        print(m, flush=True)

    def result(complete: bool) -> dict:
        return {"benchmark": "calibration from leg edges (issue 15)", "complete": complete,
                "machine": machine_info(), "commit": source_commit(Path(__file__).parent),
                "load_avg_1_5_15_at_start": list(load0),
                "load_avg_1_5_15_now": list(os.getloadavg()), "wall_s": time.time() - t0,
                "config": {"worlds": args.worlds, "noise": args.noise, "configurations": args.configs,
                           "held_out": args.held_out, "passes": args.passes, "part_clearance": args.part_clearance,
                           "selection": "greedy D-optimal of 300 candidates, seed 0",
                           "select_s": t_select, "targets": TARGETS},
                "worlds": rows}

    args.output.parent.mkdir(parents=True, exist_ok=True)
    for seed in range(1, args.worlds + 1):
        rows.append(one_world(seed, model, q_sel, q_held, args.noise, not args.no_servo, args.duration, log,
                              args.passes, args.part_clearance))
        args.output.write_text(json.dumps(result(False), indent=1, default=float))
    args.output.write_text(json.dumps(result(True), indent=1, default=float))
    print(tables(result(True)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
