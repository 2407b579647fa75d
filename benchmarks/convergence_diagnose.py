"""Why a pair of the convergence benchmark misses its goal: one run through images, diagnosed.

    .venv/bin/python benchmarks/convergence_diagnose.py --index 13 57 [--pairs 200] [--seed 1]

Per pair (the pairs of ``benchmarks/convergence.py``, noise-free): the run through the pipeline
with every frame's edges; the tracked lines against the true lines of the rendered pose (the
largest end-point offset [px] per edge, at the goal when taught and at the end); the share of
frames each edge was valid; the ideal-feature loop (``par4_servo.ideal_loop``) on the same pair;
and the profile of ||e_c|| measured by a fresh tracker on the straight path from the final pose to
the goal (a ||e_c|| that does not fall along it: the image features have a local minimum there).
Prints one block per pair and a JSON line with the numbers.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from convergence import edge_offsets_px  # noqa: E402


def _true_nc(params, q: np.ndarray, X: np.ndarray) -> np.ndarray:
    from par4_description.lines import model_edges

    return model_edges(params, q, X).n_c


def _err(n_c: np.ndarray, s_star: np.ndarray) -> np.ndarray:
    """(4, 2) |s x s*| (seed eq. 43)."""
    return np.linalg.norm(np.cross(n_c, s_star), axis=-1)


def fresh_edges(params, X: np.ndarray, tracker: dict | None = None):
    """Edges a fresh tracker finds in the noise-free image of pose X (three passes, as teaching)."""
    from par4_bringup.pipeline import make_tracker
    from par4_sim.render import Renderer, RenderOptions
    from par4_sim.simulation import SimConfig, Simulation
    from par4_vision.prediction import PosePredictor

    sim = Simulation(params, X, SimConfig())
    image = Renderer(params, RenderOptions(noise_sigma=0.0)).render(sim.q, sim.X).image
    pred = PosePredictor(params).predict(params.joints_from_encoders(sim.measured_q()))
    trk = make_tracker(params, tracker)
    for _ in range(3):
        edges = trk.track(image, pred)
    return sim.q.copy(), edges


def diagnose(params, index: int, X0: np.ndarray, Xg: np.ndarray, probe: int = 11, tracker: dict | None = None,
             ideal: bool = True) -> dict:
    from par4_bringup.outcome_watch import OutcomeWatch
    from par4_bringup.pipeline import Pipeline, PipelineConfig, teach_goal
    from par4_servo.config import ServoConfig
    from par4_servo.control import Controller
    from par4_servo.goal import goal_from_pose
    from par4_servo.ideal_loop import pose_error, run_ideal_loop

    out: dict = {"index": index}
    try:
        goal = teach_goal(params, params, Xg, tracker=tracker)
    except ValueError as exc:
        out["taught"] = str(exc)
        qg, eg = fresh_edges(params, Xg, tracker)
        out["goal_status"] = eg.status.tolist()
        return out
    qg, eg = fresh_edges(params, Xg, tracker)
    out["goal_offset_px"] = np.round(edge_offsets_px(params, qg, Xg, eg), 4).tolist()
    s_star = goal.s_star("camera")
    c = PipelineConfig(tracker=dict(tracker or {}))
    p = Pipeline(params, X0, goal, config=c)
    watch = OutcomeWatch(c.settle, c.hold_limit)
    E, V, T, B = [], [], [], []
    outcome = "timeout"
    for _ in range(int(c.duration * c.camera_rate) + 1):
        t = p.k * p.period
        X, q = p.sim.X.copy(), p.sim.q.copy()
        _, edges, o = p.frame()
        E.append(_err(edges.normal_camera, s_star))
        V.append(edges.valid.copy())
        T.append(t)
        if p.k % 25 == 0:
            tn = _true_nc(params, q, X)
            B.append((t, _err(edges.normal_camera, tn) * edges.valid, pose_error(X, Xg)))
        d = watch.update(t + 1e-9, int(o.state), o.reason, o.reasons)
        if d is not None:
            outcome = d[0]
            break
        p.advance(o.qdot)
    Xf, qf = p.sim.X.copy(), p.sim.q.copy()
    pe, te = pose_error(Xf, Xg)
    E, V = np.array(E), np.array(V)
    out.update(outcome=outcome, mm=pe * 1e3, deg=math.degrees(te), t_end=T[-1],
               final_e=np.round(E[-1], 7).tolist(), valid_share=np.round(V.mean(axis=0), 3).tolist())
    out["final_offset_px"] = np.round(edge_offsets_px(params, qf, Xf, edges), 4).tolist()
    # the tracker's error against the truth (|s x s_true|) at the end and at the goal
    out["final_vs_true"] = np.round(_err(edges.normal_camera, _true_nc(params, qf, Xf)), 7).tolist()
    out["goal_vs_true"] = np.round(_err(s_star, _true_nc(params, qg, Xg)), 7).tolist()
    # e if the edges were the true ones (the part of e that is the pose's)
    out["true_e_final"] = float(np.linalg.norm(_err(_true_nc(params, qf, Xf), s_star)))
    # history: a fresh tracker on the final image
    _, ef = fresh_edges(params, Xf, tracker)
    out["history_final"] = float(np.abs(ef.normal_camera - edges.normal_camera).max())
    # ||e_c|| by a fresh tracker on the straight path final -> goal
    prof = []
    for a in np.linspace(0.0, 1.0, probe):
        Xa = Xf + a * (Xg - Xf)
        _, ea = fresh_edges(params, Xa, tracker)
        prof.append(float(np.linalg.norm(_err(ea.normal_camera, s_star) * ea.valid)))
    out["path_profile"] = [round(v, 7) for v in prof]
    out["bias_samples"] = [(round(t, 2), np.round(b, 6).tolist(), round(pe_ * 1e3, 4)) for t, b, (pe_, _) in B[-4:]]
    # ideal features from the same start
    if not ideal:
        return out
    r = run_ideal_loop(params, Controller(params, ServoConfig(), goal_from_pose(params, Xg)), X0, 1 / 250, 30.0,
                       stall_window=2.0)
    ipe, ite = pose_error(r.X_final, Xg)
    out["ideal"] = {"outcome": r.outcome[:60], "mm": ipe * 1e3, "deg": math.degrees(ite)}
    return out


def main(argv: list[str] | None = None) -> int:
    from par4_description.params import load_params
    from par4_servo.ideal_loop import random_pairs

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--index", type=int, nargs="+", required=True)
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--probe", type=int, default=11, help="points on the path final -> goal")
    ap.add_argument("--tracker", nargs="*", default=[], metavar="KEY=VALUE", help="tracker settings (no prefix)")
    ap.add_argument("--no-ideal", action="store_true")
    args = ap.parse_args(argv)
    params = load_params()
    pairs = random_pairs(params, args.pairs, args.seed)
    tracker = {}
    for kv in args.tracker:
        key, value = kv.split("=", 1)
        tracker[key] = json.loads(value)
    for k in args.index:
        X0, Xg = pairs[k]
        res = diagnose(params, k, X0, Xg, args.probe, tracker, not args.no_ideal)
        print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
