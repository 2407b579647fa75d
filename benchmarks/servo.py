"""Benchmark of the servo core (par4_servo): step time, the seed's scenarios, the convergence domain.

    .venv/bin/python benchmarks/servo.py [--pairs 200] [--seed 1] [--skip-domain]

Prints Markdown tables and writes benchmarks/results/servo.json. Everything uses ideal features
(the model's edges at the true pose, no images) through :mod:`par4_servo.ideal_loop`: the joints
integrate the commands, the true pose comes from the FGM in that simulation only.

One file of about 400 lines on purpose: each study is one function over the same ideal-feature
loop and configurations, and ``main`` prints their tables in the order docs/results.md cites them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from par4_bringup.doctor import machine_info
from par4_description import load_params
from par4_description.geometry import arm_frames, leg_ends
from par4_description.interaction import (
    D_inv,
    edge_error,
    edge_interaction_camera,
    edge_interaction_camera_dinv,
    edge_interaction_pixel,
    edge_interaction_pixel_dinv,
    error_matrix_N,
    x_e_from_measurements,
)
from par4_description.lines import leg_direction_from_edges, model_edges
from par4_description.measured import arm_terms, measured_legs
from par4_servo.config import FEATURE_SPACES, INTERACTIONS, ServoConfig
from par4_servo.control import Controller, solve_twist
from par4_servo.features import check_edges, interaction, leg_geometry
from par4_servo.goal import goal_from_pose
from par4_servo.ideal_loop import decay, leg_coupling, pose_error, random_pairs, run_ideal_loop

RESULTS = Path(__file__).resolve().parent / "results" / "servo.json"
CONFIGS = [(s, i) for s in FEATURE_SPACES for i in INTERACTIONS]
DEFAULT = ServoConfig()


def _timeit(f, n: int) -> dict[str, float]:
    return _timeit_interleaved({"f": f}, n, rounds=1)["f"]


def _timeit_interleaved(fs: dict, n: int, rounds: int = 10) -> dict[str, dict[str, float]]:
    """Wall and thread CPU time of several functions in ``rounds`` alternating blocks (n samples each
    in all), so that load from other processes on the shared machine falls on all of them alike; the
    thread CPU time leaves out the time the thread waited for a core."""
    for f in fs.values():
        for _ in range(50):
            f()
    wall: dict[str, list[int]] = {k: [] for k in fs}
    cpu: dict[str, list[int]] = {k: [] for k in fs}
    per = max(1, n // rounds)
    for _ in range(rounds):
        for k, f in fs.items():
            for _ in range(per):
                c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
                f()
                wall[k].append(time.perf_counter_ns() - t0)
                cpu[k].append(time.thread_time_ns() - c0)
    return {k: {"median_us": float(np.median(v) / 1e3), "p90_us": float(np.percentile(v, 90) / 1e3),
                "min_us": float(np.min(v) / 1e3), "cpu_median_us": float(np.median(cpu[k]) / 1e3),
                "cpu_p90_us": float(np.percentile(cpu[k], 90) / 1e3)} for k, v in wall.items()}


def bench_step(params, n: int = 3000) -> tuple[dict, dict]:
    """Controller.step (8 edges, N 24 x 4, pseudo-inverse, D_inv, all checks) at the general scenario's start.

    Every cycle runs the same pipeline; a cycle with one edge dropped is timed too, and the parts
    (the stages' functions, and the plain model functions the batched ones stand for).
    """
    me = model_edges(params, None, params.start_pose)
    valid = np.ones((4, 2), dtype=bool)
    goal = goal_from_pose(params, params.scenarios["general"])
    steps = {}
    for space, inter in CONFIGS:
        c = Controller(params, DEFAULT.with_(feature_space=space, interaction=inter), goal)
        steps[f"{space}/{inter}"] = lambda c=c: c.step(me.n_c, me.n_p, valid, me.q)
    out = _timeit_interleaved(steps, n)
    c = Controller(params, DEFAULT, goal)
    dropped = valid.copy()
    dropped[1, 0] = False
    out["camera/mean, leg 2 edge 1 dropped (7 edges)"] = _timeit(lambda: c.step(me.n_c, me.n_p, dropped, me.q),
                                                                 n // 3)
    # The library calls a camera/current step makes, one by one, and the bare law (no checks, no safety).
    q, n_c, robot, cam = me.q, me.n_c, params.robot, params.camera
    u_c = leg_direction_from_edges(n_c)
    u_b = u_c @ cam.cRb
    x_e, C4, _ = x_e_from_measurements(robot, q, u_b)
    X = np.array([*C4, math.atan2(x_e[1], x_e[0])])
    A, _ = leg_ends(robot, q, X)
    A_c = A[:, 0] @ cam.cRb.T + cam.ctb
    cL = edge_interaction_camera(params, q, A_c, u_c, n_c, x_e)
    s_star = goal.s_star("camera")
    N = error_matrix_N(s_star, cL).reshape(24, 4)
    e = edge_error(n_c, s_star).reshape(24)

    def bare_law():
        u_c = leg_direction_from_edges(n_c)
        u_b = u_c @ cam.cRb
        x_e, C4, _ = x_e_from_measurements(robot, q, u_b)
        A, _ = leg_ends(robot, q, np.array([C4[0], C4[1], C4[2], math.atan2(x_e[1], x_e[0])]))
        cL = edge_interaction_camera(params, q, A[:, 0] @ cam.cRb.T + cam.ctb, u_c, n_c, x_e)
        V, _ = solve_twist(error_matrix_N(s_star, cL).reshape(24, 4), edge_error(n_c, s_star).reshape(24), 1.0)
        return D_inv(robot, q, u_b, x_e) @ V

    out["bare law camera/current (library calls only)"] = _timeit(bare_law, n)
    _, y_b, _ = arm_frames(robot, q)
    arms = arm_terms(params, q)
    geom, _, _ = leg_geometry(params, q, n_c, valid, arms)
    parts = {
        "stage check: check_edges": lambda: check_edges(params, me.n_c, me.n_p, valid),
        "stage check: arm_terms (batched)": lambda: arm_terms(params, q),
        "stage geometry: leg_geometry (measured_legs, batched)": lambda: leg_geometry(params, q, n_c, valid, arms),
        "measured_legs (batched u, x_e, closure)": lambda: measured_legs(params, arms, n_c),
        "stage L: interaction camera (cL and D_inv, batched)": lambda: interaction(params, geom, n_c, valid, "camera",
                                                                                  True),
        "stage L: interaction pixel (pL and D_inv, batched)": lambda: interaction(params, geom, n_c, valid, "pixel",
                                                                                 True),
        "edge_interaction_camera_dinv": lambda: edge_interaction_camera_dinv(params, q, A_c, u_c, n_c, x_e, y_b, u_b),
        "edge_interaction_pixel_dinv": lambda: edge_interaction_pixel_dinv(params, q, A_c, u_c, n_c, x_e, y_b, u_b),
        "leg_direction_from_edges": lambda: leg_direction_from_edges(n_c),
        "x_e_from_measurements": lambda: x_e_from_measurements(robot, q, u_b),
        "leg_ends (A_i1, B_i1)": lambda: leg_ends(robot, q, X),
        "edge_interaction_camera": lambda: edge_interaction_camera(params, q, A_c, u_c, n_c, x_e),
        "edge_interaction_pixel": lambda: edge_interaction_pixel(params, cL, n_c),
        "edge_error": lambda: edge_error(n_c, s_star),
        "error_matrix_N": lambda: error_matrix_N(s_star, cL),
        "solve_twist (N+ e, cond)": lambda: solve_twist(N, e, 1.0),
        "np.linalg.pinv(N) @ e": lambda: np.linalg.pinv(N) @ e,
        "D_inv": lambda: D_inv(robot, q, u_b, x_e),
    }
    return out, {k: _timeit(f, n // 3)["median_us"] for k, f in parts.items()}


def run_scenario(params, config: ServoConfig, scenario: str, dt: float, duration: float):
    goal_X = params.scenarios[scenario]
    c = Controller(params, config, goal_from_pose(params, goal_X))
    return run_ideal_loop(params, c, params.start_pose, dt, duration), goal_X


def bench_scenarios(params, dt: float) -> dict:
    """Both seed scenarios, every (space, interaction), constant default gain, default threshold."""
    res: dict = {}
    for space, inter in CONFIGS:
        cfg = DEFAULT.with_(feature_space=space, interaction=inter, adaptive=False)
        for scenario in ("rotation", "general"):
            r, goal_X = run_scenario(params, cfg, scenario, dt, 60.0)
            pe, te = pose_error(r.X_final, goal_X)
            d = decay(r)
            row = {
                "outcome": r.outcome[:120],
                "time_to_converge_s": float(r.t[-1]) if r.outcome == "converged" else None,
                "final_position_error_mm": pe * 1e3,
                "final_theta_error_deg": math.degrees(te),
                "peak_joint_velocity": float(np.abs(r.qdot).max()),
                "max_cond": float(r.cond.max()),
                "decay": None if d is None else {**asdict(d), "worst_relative_error": d.worst_relative_error(cfg.gain)},
            }
            if scenario == "rotation" and r.t.size > 1:
                row["legs34"] = asdict(leg_coupling(r))
            res.setdefault(f"{space}/{inter}", {})[scenario] = row
    return res


def bench_rotation_why(params) -> dict:
    """Why legs 3, 4 move under the seed's law in the pure rotation (measured, model only).

    (1) Along the *pure* rotation path theta: 0 -> 20 deg, the error vector e = s x s* turns (angle
    between e(theta) and e(0)); the law with N at the current features imposes edot = -lambda e, a
    straight line in feature space, which the pure rotation cannot follow. (2) At the start, the
    columns of N (edot per unit xdot, ydot, zdot, omega): legs 3, 4 barely see a translation of C4
    along the optical axis z, so the least-squares twist adds z motion to straighten legs 1, 2's errors.
    """
    from par4_description.interaction import edge_error as err
    from par4_description.interaction import error_matrix_N as nmat
    from par4_servo.features import interaction_matrices

    X0, Xg = params.start_pose, params.scenarios["rotation"]
    sg = model_edges(params, None, Xg)
    me0 = model_edges(params, None, X0)
    ones = np.ones((4, 2), dtype=bool)
    geom, _, _ = leg_geometry(params, me0.q, me0.n_c, ones)
    out: dict = {}
    for space in FEATURE_SPACES:
        s_star = sg.n_c if space == "camera" else sg.n_p
        e0 = err(me0.n_c if space == "camera" else me0.n_p, s_star).reshape(24)
        turn = {}
        for th in (5.0, 10.0, 15.0, 18.0):
            me = model_edges(params, None, np.array([*X0[:3], math.radians(th)]))
            e = err(me.n_c if space == "camera" else me.n_p, s_star).reshape(24)
            c = float(e @ e0 / np.linalg.norm(e) / np.linalg.norm(e0))
            turn[f"{th:g}"] = math.degrees(math.acos(min(1.0, c)))
        N = nmat(me0.n_c if space == "camera" else me0.n_p,
                 interaction_matrices(params, geom, me0.n_c, ones, space))
        n12 = np.linalg.norm(N[:2].reshape(-1, 4), axis=0)
        n34 = np.linalg.norm(N[2:].reshape(-1, 4), axis=0)
        out[space] = {"e_turn_deg_at_theta": turn, "N_column_norms_legs12": n12.tolist(),
                      "N_column_norms_legs34": n34.tolist(), "legs34_z_over_xy": float(n34[2] / n34[:2].mean())}
    return out


def bench_closure_noise(params, samples: int = 300) -> dict:
    """Closure error (the consistency check, max_closure_error) under noise on the edge normals.

    Each camera normal is perturbed by a Gaussian of sigma [rad] per component and renormalised
    (sigma 1e-4 rad is about 0.1 px at f = 1000 px); general-scenario goal pose, true joints.
    """
    rng = np.random.default_rng(0)
    me = model_edges(params, None, params.scenarios["general"])
    ones = np.ones((4, 2), dtype=bool)
    out = {}
    for sigma in (1e-5, 3e-5, 1e-4, 3e-4):
        errs = []
        for _ in range(samples):
            n = me.n_c + rng.normal(scale=sigma, size=me.n_c.shape)
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
            errs.append(leg_geometry(params, me.q, n, ones)[0].closure_error)
        errs = np.array(errs)
        out[f"{sigma:g}"] = {"median_mm": float(np.median(errs) * 1e3), "p99_mm": float(np.percentile(errs, 99) * 1e3),
                             "refused_share": float((errs > DEFAULT.max_closure_error).mean())}
    return out


def bench_threshold(params, dt: float) -> dict:
    """True pose error when ||e_c|| first drops below a few thresholds (camera/mean, both scenarios)."""
    out: dict = {}
    for scenario in ("rotation", "general"):
        cfg = DEFAULT.with_(convergence_threshold=1e-8)
        r, goal_X = run_scenario(params, cfg, scenario, dt, 60.0)
        for thr in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
            k = int(np.argmax(r.error_norm_camera < thr))
            pe, te = pose_error(r.X[k], goal_X)
            out.setdefault(scenario, {})[f"{thr:g}"] = {"position_mm": pe * 1e3, "theta_deg": math.degrees(te),
                                                         "t_s": float(r.t[k])}
    return out


def bench_gains(params, dt: float) -> dict:
    """Constant gains against ViSP's adaptive gain, default space and interaction."""
    out: dict = {}
    variants = {
        "constant 1": DEFAULT.with_(adaptive=False, gain=1.0),
        "constant 2": DEFAULT.with_(adaptive=False, gain=2.0),
        "adaptive 4->1 (slope 30)": DEFAULT.with_(adaptive=True, gain_zero=4.0, gain_inf=1.0, gain_slope=30.0),
    }
    for name, cfg in variants.items():
        for scenario in ("rotation", "general"):
            r, goal_X = run_scenario(params, cfg, scenario, dt, 60.0)
            pe, te = pose_error(r.X_final, goal_X)
            out.setdefault(name, {})[scenario] = {
                "outcome": r.outcome[:80], "time_to_converge_s": float(r.t[-1]),
                "peak_joint_velocity": float(np.abs(r.qdot).max()),
                "final_position_error_mm": pe * 1e3, "final_theta_error_deg": math.degrees(te),
            }
    return out


def bench_domain(params, pairs: int, seed: int, dt: float) -> dict:
    """Share of random (start, goal) pairs that converge, per (space, interaction).

    The six (space, interaction) runs: constant gain 1, singularity halts moved out of the way (cond
    thresholds 1e7/1e8) to measure the law itself; then the default configuration as shipped.
    Converged = declared by the servo and the true pose within 0.1 mm and 0.01 deg of the goal.
    """
    pp = random_pairs(params, pairs, seed)
    goals = [goal_from_pose(params, g) for _, g in pp]
    out: dict = {}
    runs = [(f"{s}/{i}", DEFAULT.with_(feature_space=s, interaction=i, adaptive=False, cond_slowdown=1e7,
                                       cond_halt=1e8)) for s, i in CONFIGS]
    runs.append(("default: camera/mean, adaptive gain, default safety", DEFAULT))
    for name, cfg in runs:
        t0 = time.perf_counter()
        ok, outcomes, max_cond = 0, Counter(), 0.0
        for (X0, Xg), goal in zip(pp, goals, strict=True):
            r = run_ideal_loop(params, Controller(params, cfg, goal), X0, dt, 60.0, stall_window=2.0)
            pe, te = pose_error(r.X_final, Xg)
            good = r.outcome == "converged" and pe < 1e-4 and te < math.radians(0.01)
            ok += good
            if good:
                max_cond = max(max_cond, float(r.cond.max()))
            key = r.outcome.split(" (")[0].split(": ")[0] if not good else "converged"
            if r.outcome.startswith("held"):
                key = "held: " + r.outcome.split(": ")[1][:40]
            outcomes[key] += 1
        out[name] = {"converged": ok, "pairs": pairs, "share": ok / pairs, "outcomes": dict(outcomes),
                     "max_cond_converged": max_cond, "seconds": time.perf_counter() - t0}
        print(f"  domain {name}: {ok}/{pairs} {dict(outcomes)}", file=sys.stderr, flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dt", type=float, default=0.004, help="control period of the scenarios [s] (250 Hz)")
    ap.add_argument("--domain-dt", type=float, default=0.01, help="control period of the domain study [s]")
    ap.add_argument("--skip-domain", action="store_true")
    args = ap.parse_args(argv)
    params = load_params()
    res: dict = {
        "machine": {**machine_info(), "numpy": np.__version__},
        "defaults": asdict(DEFAULT),
        "dt": args.dt,
    }
    print("## Control step (Controller.step: checks, 8 edges, N 24x4, N+ e, D_inv, safety)\n")
    load_before = os.getloadavg()
    step, parts = bench_step(params)
    res["step_time"], res["step_parts_us"] = step, parts
    res["step_load_average"] = {"before": list(load_before), "after": list(os.getloadavg())}
    m = res["machine"]
    print(f"{m['cpu_model']} at {m['cpu_mhz']} MHz, {m['cores']} cores; load average (1, 5, 15 min) before "
          f"{load_before[0]:.2f}, {load_before[1]:.2f}, {load_before[2]:.2f}; after "
          f"{res['step_load_average']['after'][0]:.2f}\n")
    print("| step | median [us] | p90 [us] | median thread CPU [us] | target [us] |\n|---|---|---|---|---|")
    for k, v in step.items():
        print(f"| {k} | {v['median_us']:.1f} | {v['p90_us']:.1f} | {v['cpu_median_us']:.1f} | 100 |")
    print("\n| part (camera/current: the stages' calls, then the plain model functions) | median [us] |\n|---|---|")
    for k, v in parts.items():
        print(f"| {k} | {v:.1f} |")

    print(f"\n## Seed scenarios, ideal features (constant gain {DEFAULT.gain}, dt {args.dt} s, threshold "
          f"{DEFAULT.convergence_threshold:g})\n")
    sc = bench_scenarios(params, args.dt)
    res["scenarios"] = sc
    print("| space/interaction | scenario | outcome | t conv [s] | decay rate [1/s] | worst rate err | "
          "pos err [mm] | theta err [deg] | peak qdot [rad/s] |\n|---|---|---|---|---|---|---|---|---|")
    for k, v in sc.items():
        for s, row in v.items():
            d = row["decay"]
            print(f"| {k} | {s} | {row['outcome'][:30]} | {row['time_to_converge_s'] or float('nan'):.2f} | "
                  f"{d['rate'] if d else float('nan'):.4f} | {d['worst_relative_error'] if d else float('nan'):.3f} | "
                  f"{row['final_position_error_mm']:.2e} | {row['final_theta_error_deg']:.2e} | "
                  f"{row['peak_joint_velocity']:.3f} |")
    print("\n### Pure rotation: legs 3 and 4 (seed Figs. 7, 9)\n")
    print("| space/interaction | peak e^T e legs 3,4 / legs 1,2 | peak qdot legs 3,4 / legs 1,2 | "
          "C4 max dz [mm] | C4 max dxy [mm] |\n|---|---|---|---|---|")
    for k, v in sc.items():
        c = v["rotation"].get("legs34")
        if c:
            print(f"| {k} | {c['error_ratio']:.2e} | {c['qdot_ratio']:.3f} | {c['c4_dz'] * 1e3:.2f} | "
                  f"{c['c4_dxy'] * 1e3:.2f} |")

    why = bench_rotation_why(params)
    res["rotation_why"] = why
    print("\n| space | angle e(theta) / e(0) along the pure rotation at 5, 10, 15, 18 deg | "
          "legs 3,4: |dN/dz| / |dN/dx,y| |\n|---|---|---|")
    for sp, v in why.items():
        turns = ", ".join(f"{a:.1f}" for a in v["e_turn_deg_at_theta"].values())
        print(f"| {sp} | {turns} deg | {v['legs34_z_over_xy']:.3f} |")

    print("\n## Pose error when ||e_c|| first drops below a threshold (camera/mean)\n")
    thr = bench_threshold(params, args.dt)
    res["threshold"] = thr
    print("| scenario | threshold | pos err [mm] | theta err [deg] | t [s] |\n|---|---|---|---|---|")
    for s, v in thr.items():
        for t_, row in v.items():
            print(f"| {s} | {t_} | {row['position_mm']:.2e} | {row['theta_deg']:.2e} | {row['t_s']:.2f} |")

    print(f"\n## Closure error under edge-normal noise (refused above {DEFAULT.max_closure_error * 1e3:g} mm)\n")
    clo = bench_closure_noise(params)
    res["closure_noise"] = clo
    print("| sigma [rad] | median [mm] | p99 [mm] | refused |\n|---|---|---|---|")
    for sig, row in clo.items():
        print(f"| {sig} | {row['median_mm']:.1f} | {row['p99_mm']:.1f} | {100 * row['refused_share']:.1f} % |")

    print("\n## Gains (camera/mean)\n")
    gains = bench_gains(params, args.dt)
    res["gains"] = gains
    print("| gain | scenario | t conv [s] | peak qdot [rad/s] | pos err [mm] | theta err [deg] |")
    print("|---|---|---|---|---|---|")
    for g, v in gains.items():
        for s, row in v.items():
            print(f"| {g} | {s} | {row['time_to_converge_s']:.2f} | {row['peak_joint_velocity']:.3f} | "
                  f"{row['final_position_error_mm']:.2e} | {row['final_theta_error_deg']:.2e} |")

    if not args.skip_domain:
        print(f"\n## Convergence domain ({args.pairs} random (start, goal) pairs in the workspace, seed {args.seed}, "
              f"dt {args.domain_dt} s)\n")
        dom = bench_domain(params, args.pairs, args.seed, args.domain_dt)
        res["domain"] = dom
        print("| configuration | converged | share | other outcomes |\n|---|---|---|---|")
        for k, v in dom.items():
            other = ", ".join(f"{o}: {n}" for o, n in v["outcomes"].items() if o != "converged")
            print(f"| {k} | {v['converged']}/{v['pairs']} | {100 * v['share']:.1f} % | {other} |")
    elif RESULTS.exists():
        old = json.loads(RESULTS.read_text())
        if "domain" in old:
            res["domain"] = old["domain"]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2) + "\n")
    print(f"\nwritten {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
